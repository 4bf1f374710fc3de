"""Crash-safe files: atomic writes, checked loads, and the Lightning pieces that use them.

Helpers for any module that writes a cache or an output:

* :func:`atomic_write` ``(path, write)`` — ``write(f)`` fills a temporary file in the same folder,
  which is flushed, fsync'ed and renamed over ``path`` with ``os.replace``: readers see the old file
  or the new one, never a half-written one (a crash leaves only a ``.tmp`` file, removed on error).
* :func:`atomic_write_bytes` ``(path, data)`` — the same for a bytes object.
* :func:`save_checked` / :func:`load_checked` — a checksummed format for anything ``torch.save``
  accepts (tensors, numpy arrays, dicts of them; the testbed keeps each run's weights in it): a
  header with a magic string, the payload length and its SHA-256, then the payload;
  :func:`load_checked` raises :class:`CorruptFileError` naming the file when it is truncated,
  padded or altered, so a damaged cache is rebuilt, never read as garbage.
* :func:`checked_read` ``(path, load, what)`` — runs any loader (``np.load``, ``pd.read_parquet``,
  ``torch.load``) and turns its failure on a damaged file into :class:`CorruptFileError` naming the
  file, its size and what it was expected to be.

Checkpoints (every path that reads one — ``--ckpt_path``, ``init_weights``, ``export``, ``viz``,
``sweep``, ``eval efficiency --ckpts``, ``eval sensitivity`` — goes through :func:`load_checkpoint`;
the tools load weights into a task with :func:`load_task_weights`):

* :func:`load_checkpoint` ``(path)`` — verifies the file's integrity (:func:`verify_checkpoint`), then
  unpickles it with ``torch.load(weights_only=True)``: tensors, containers, plain values and the
  project's own allow-listed types (:func:`trusted_globals`) only. A file that names any other
  callable or class raises :class:`UnsafeCheckpointError` naming the file; nothing of it runs.
* :func:`verify_checkpoint` ``(path)`` — the SHA-256 of the whole file against its sidecar
  ``<path>.sha256`` (written by :class:`AtomicCheckpointIO` after every checkpoint, in ``sha256sum``
  format), or, for a checkpoint without one (written elsewhere, or copied without it), the CRC-32
  that ``torch.save`` stores for every entry of its zip archive. A mismatch raises
  :class:`CorruptFileError` naming the file and how to recover.

Caches (folders of ``.npy`` arrays written under a temporary name and renamed into place):

* :func:`file_checksum` / :func:`verify_file` — a ``{"bytes", "sha256"}`` record per array, kept in
  the cache's ``meta.json``; on opening, a wrong size (truncated) is reported at once, and the
  SHA-256 is compared on the first open of that file in the process (later opens of the unchanged
  file — same size, modification time and inode — trust that check).
* :func:`temporary_sibling` / :func:`remove_stale_temporaries` — temporary folders named after the
  host and process that made them, so that the next run deletes those of processes that died
  (``kill -9`` during preprocessing) and never those of a run still going.

Lightning:

* :class:`AtomicCheckpointIO` — ``Trainer(plugins=[AtomicCheckpointIO()])`` or in YAML
  ``trainer.plugins: [{class_path: causaltraj.io.AtomicCheckpointIO}]``: checkpoints are written
  with :func:`atomic_write` (Lightning's default goes through an fsspec transaction whose temporary
  file lives in the system temp dir, so the final move can be a non-atomic cross-device copy), each
  gets its SHA-256 sidecar, and loading goes through :func:`load_checkpoint` (``weights_only=True``
  whatever the caller asks: Lightning passes ``None``, which ``torch.load`` treats as ``False`` for
  its own calls).
* :class:`RNGStateCheckpoint` — a callback that stores the torch / numpy / Python random states in
  every checkpoint and restores them right before the first training batch after a resume, so a
  run resumed mid-epoch draws the same dropout / diffusion noise as an uninterrupted run.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
import random
import re
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from torch import Tensor


class UnsafeCheckpointError(RuntimeError):
    """A checkpoint holds a pickled object that loading it would have to *call* (a function or a class
    outside the allow-list): the load was refused before anything of it ran."""


from causaltraj.io_files import (  # noqa: F401, E402 - re-exported: the file helpers' historical home
    CorruptFileError,
    atomic_write,
    atomic_write_bytes,
    checked_read,
    load_checked,
    read_json_object,
    save_checked,
)

#: suffix of the SHA-256 sidecar written beside every checkpoint (``sha256sum -c`` reads it)
HASH_SUFFIX = ".sha256"
_HASH_CHUNK = 1 << 20  # bytes read at a time when hashing


def trusted_globals() -> list[type]:
    """The project's own types that may appear in a checkpoint, allow-listed for
    ``torch.load(weights_only=True)``.

    They appear in the hyperparameters of modules built in Python (a datamodule's
    ``train_transforms`` / ``eval_transforms``); checkpoints written by the CLI hold plain values only.
    Rebuilding one of these calls its ``__new__`` and fills its ``__dict__``, never user-named code.
    ``pathlib`` paths are allow-listed too (a common hyperparameter; rebuilding one builds a path).
    """
    import pathlib

    from causaltraj.data import transforms  # imported here: causaltraj.data imports this module

    found: list[type] = []
    pending = [transforms.BatchTransform]
    while pending:  # every subclass, including user subclasses defined before the first load
        cls = pending.pop()
        if cls not in found:
            found.append(cls)
            pending.extend(cls.__subclasses__())
    return [
        *found,
        pathlib.Path,
        pathlib.PosixPath,
        pathlib.WindowsPath,
        pathlib.PurePosixPath,
        pathlib.PureWindowsPath,
    ]


def _register_trusted_globals() -> None:
    # process-wide (not the context manager), so that LightningCLI's own weights_only load of the
    # ``--ckpt_path`` hyperparameters accepts the same types as ours
    torch.serialization.add_safe_globals(trusted_globals())


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of the file at ``path``, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_HASH_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def hash_sidecar(path: str | os.PathLike) -> Path:
    """The sidecar of ``path`` (symbolic links resolved: ``last.ckpt`` may link to a top-k file)."""
    real = Path(path).resolve()
    return real.with_name(real.name + HASH_SUFFIX)


def write_hash_sidecar(path: str | os.PathLike, data: bytes | None = None) -> Path:
    """Write ``<path>.sha256`` (``"<hex>  <name>\\n"``, the ``sha256sum`` format) atomically; ``data``
    is the file's content when the caller still has it (saves reading it back)."""
    path = Path(path)
    hexdigest = hashlib.sha256(data).hexdigest() if data is not None else file_sha256(path)
    return atomic_write_bytes(hash_sidecar(path), f"{hexdigest}  {path.name}\n".encode())


#: files verified in this process: (resolved path, size, mtime_ns, inode) — one checkpoint is read by
#: up to three loaders in one command (the CLI's check, LightningCLI's hyperparameters, the trainer)
_VERIFIED: set[tuple[str, int, int, int]] = set()


def clear_verified() -> None:
    """Forget which files this process has verified, so that the next load hashes them again (for
    benchmarks, and long-lived processes that want a fresh check)."""
    _VERIFIED.clear()


def verify_checkpoint(path: str | os.PathLike) -> None:
    """Check that the checkpoint at ``path`` is the file that was written (cost: one read of the file).

    With a sidecar ``<path>.sha256``: the SHA-256 of the whole file must match it. Without one (a
    checkpoint not written by :class:`AtomicCheckpointIO`, or copied without its sidecar): every
    entry of the ``torch.save`` zip archive must match the CRC-32 stored for it.

    Raises:
        FileNotFoundError: no file at ``path``.
        CorruptFileError: truncated, not a zip archive, or a hash mismatch; names the file and how
            to recover.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    st = path.stat()
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key in _VERIFIED:
        return
    recover = "restore it from a copy, or use another checkpoint of the run (last.ckpt / best.ckpt), or retrain"
    sidecar = hash_sidecar(path)
    if sidecar.is_file():
        fields = sidecar.read_text(errors="replace").split()
        expected = fields[0] if fields else ""
        actual = file_sha256(path)
        if actual != expected:
            raise CorruptFileError(
                f"{path}: damaged checkpoint: its SHA-256 {actual[:16]}… does not match {sidecar.name} "
                f"({expected[:16]}…, written with the checkpoint; {st.st_size} bytes on disk); {recover}. "
                f"If you replaced the file on purpose, delete {sidecar}."
            )
    else:
        try:
            with zipfile.ZipFile(path) as archive:
                bad = archive.testzip()  # reads every entry and compares it with its stored CRC-32
        except (zipfile.BadZipFile, OSError, EOFError) as err:
            raise CorruptFileError(
                f"{path}: cannot read it as a checkpoint (torch.save zip archive; "
                f"{st.st_size} bytes on disk; truncated or damaged?): {err}; {recover}"
            ) from err
        if bad is not None:
            raise CorruptFileError(
                f"{path}: damaged checkpoint: entry {bad!r} does not match its stored "
                f"CRC-32 ({st.st_size} bytes on disk); {recover}"
            )
    _VERIFIED.add(key)


def file_checksum(path: str | os.PathLike) -> dict[str, Any]:
    """``{"bytes": size, "sha256": hex}`` of the file at ``path`` (what :func:`verify_file` checks)."""
    return {"bytes": Path(path).stat().st_size, "sha256": file_sha256(path)}


def verify_file(path: str | os.PathLike, expected: dict[str, Any], what: str, rebuild: str) -> None:
    """Check the file at ``path`` against its :func:`file_checksum` record ``expected``.

    The size is checked every time (a truncated array is named before numpy's anonymous "mmap length
    is greater than file size"); the SHA-256 once per process for an unchanged file (the whole file is
    read: ~0.5–1 s per GB, see docs/scaling.md).

    Raises:
        FileNotFoundError: no file at ``path`` (the message says how to ``rebuild``).
        CorruptFileError: truncated, padded or altered; names the file and how to ``rebuild``.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing from {what}; {rebuild}")
    st = path.stat()
    if st.st_size != int(expected["bytes"]):
        state = "truncated" if st.st_size < int(expected["bytes"]) else "longer than written"
        raise CorruptFileError(
            f"{path}: {state}: {st.st_size} bytes on disk, {expected['bytes']} written ({what}); {rebuild}"
        )
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns, st.st_ino)
    if key in _VERIFIED:
        return
    if file_sha256(path) != expected["sha256"]:
        raise CorruptFileError(
            f"{path}: altered since it was written: its SHA-256 does not match the one "
            f"recorded for it ({what}); {rebuild}"
        )
    _VERIFIED.add(key)


def _host_tag() -> str:
    import socket

    return re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:32] or "host"


#: ``.<target name>.<tmp|old>-<host>-<pid>-<random>``: who made a temporary folder
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old)-(?P<host>[A-Za-z0-9]+)-(?P<pid>\d+)-[A-Za-z0-9_]+$")
#: names of earlier versions (``.<name>.tmp-<pid>``, ``.<name>.<random>.tmp``), owner unknown
_LEGACY_TEMPORARY = re.compile(r"^\.(.+)\.((tmp|old)-\d+|[A-Za-z0-9_]{8}\.(tmp|old))$")
#: a temporary folder of unknown owner is removed once it is this old (seconds)
LEGACY_TEMPORARY_AGE = 24 * 3600.0


def temporary_sibling(target: str | os.PathLike, kind: str = "tmp") -> Path:
    """Create and return an empty folder beside ``target`` for building it (``kind`` ``"tmp"``) or for
    moving an old copy aside (``"old"``), named so that :func:`remove_stale_temporaries` knows its owner."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.{kind}-{_host_tag()}-{os.getpid()}-"))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(parent: str | os.PathLike) -> list[Path]:
    """Delete the temporary folders in ``parent`` left by processes that died while building a cache
    (this host's processes that no longer exist; of unknown owner, older than
    :data:`LEGACY_TEMPORARY_AGE`). Those of live processes and of other hosts are kept. Returns the
    removed paths."""
    import shutil
    import time

    parent = Path(parent)
    if not parent.is_dir():
        return []
    removed = []
    host = _host_tag()
    for entry in parent.iterdir():
        if not entry.name.startswith(".") or not entry.is_dir():
            continue
        match = _TEMPORARY.match(entry.name)
        if match:
            stale = match["host"] == host and int(match["pid"]) != os.getpid() and not _alive(int(match["pid"]))
        elif _LEGACY_TEMPORARY.match(entry.name):
            try:
                stale = time.time() - entry.stat().st_mtime > LEGACY_TEMPORARY_AGE
            except OSError:
                continue
        else:
            continue
        if stale:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


def _refusal(path: Path, what: str, err: pickle.UnpicklingError) -> UnsafeCheckpointError:
    # torch's own message advises re-running with weights_only=False; replace it, keeping only the
    # name of the offending global
    found = re.search(r"Unsupported global: GLOBAL (\S+)", str(err)) or re.search(
        r"WeightsUnpickler error: ([^\n]+)", str(err)
    )
    detail = found.group(1) if found else type(err).__name__
    return UnsafeCheckpointError(
        f"{path}: refused to load {what}: it holds a pickled object that would have to call {detail}, which "
        "is not a tensor, a container, a plain value or an allow-listed causaltraj type. Nothing of it was "
        "run: causaltraj never executes code from a checkpoint. Use a checkpoint from a source you know, or "
        "retrain; a checkpoint saved by causaltraj's CLI never holds such objects."
    )


def load_checkpoint(path: str | os.PathLike, map_location: Any = "cpu", what: str = "a checkpoint") -> Any:
    """Verify (:func:`verify_checkpoint`) and load the ``torch.save`` file at ``path`` with
    ``weights_only=True``: tensors, containers, plain values and :func:`trusted_globals` only.

    Raises:
        FileNotFoundError: no file at ``path``.
        CorruptFileError: truncated or damaged (named, with how to recover).
        UnsafeCheckpointError: the file names a callable or class outside the allow-list (nothing ran).
    """
    path = Path(path)
    verify_checkpoint(path)
    _register_trusted_globals()
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        raise _refusal(path, what, err) from None
    except Exception as err:  # intact archive, unreadable content (e.g. a missing record)
        raise CorruptFileError(
            f"{path}: cannot read it as {what} ({path.stat().st_size} bytes on disk): {type(err).__name__}: {err}"
        ) from err


def load_state_dict_from(path: str | os.PathLike, what: str = "a Lightning checkpoint") -> dict[str, Tensor]:
    """The ``state_dict`` of the Lightning checkpoint at ``path`` (:func:`load_checkpoint`, CPU)."""
    checkpoint = load_checkpoint(path, what=what)
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CorruptFileError(
            f"{path}: loaded, but it is not a Lightning checkpoint (no 'state_dict'; got {type(checkpoint).__name__})"
        )
    return checkpoint["state_dict"]


#: state-dict prefixes a checkpoint may lack: metric states, not weights
METRIC_STATE_PREFIXES: tuple[str, ...] = ("val_metrics", "test_metrics")


def load_task_weights(task: torch.nn.Module, path: str | os.PathLike, what: str = "a Lightning checkpoint") -> None:
    """Load the weights of the Lightning checkpoint at ``path`` into ``task`` (a ``LightningModule``
    or any module whose ``state_dict`` the checkpoint holds), verified and weights-only
    (:func:`load_state_dict_from`: nothing of the file runs).

    Metric states (:data:`METRIC_STATE_PREFIXES`) may be absent; any other missing or unexpected
    key raises ``ValueError`` naming the file and the first keys (a checkpoint of another model).
    ``what`` names the file in errors (e.g. ``"the init_weights checkpoint"``).

    Raises:
        FileNotFoundError: no file at ``path``.
        CorruptFileError / UnsafeCheckpointError: see :func:`load_checkpoint`.
        ValueError: the checkpoint does not fit ``task``.
    """
    if not Path(path).is_file():
        raise FileNotFoundError(f"{what}: no checkpoint at {str(path)!r}")
    state = load_state_dict_from(path, what)
    missing, unexpected = task.load_state_dict(state, strict=False)
    bad = [k for k in missing if not k.startswith(METRIC_STATE_PREFIXES)]
    if bad or unexpected:
        raise ValueError(
            f"{what} {str(path)!r} does not fit this model ({type(task).__name__}): missing {bad[:5]}, "
            f"unexpected {unexpected[:5]}"
        )


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning checkpoint IO for local paths: atomic writes and loads that name a damaged file.

    A checkpoint is a ``torch.save`` zip archive, loadable by plain ``torch.load``; truncation
    destroys its central directory (at the end), which :meth:`load_checkpoint` reports as
    :class:`CorruptFileError` naming the file instead of PyTorch's bare "failed finding central
    directory".
    """

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any | None = None
    ) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} does not support storage_options, got {storage_options!r}")
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        data = buffer.getvalue()
        # the old sidecar goes first: a crash between the two writes leaves a checkpoint without a
        # sidecar (verified by its zip CRC-32s), never a new checkpoint beside the old one's hash
        Path(str(path) + HASH_SUFFIX).unlink(missing_ok=True)  # not resolved: ``path`` may be a link
        atomic_write_bytes(path, data)
        write_hash_sidecar(path, data)

    def remove_checkpoint(self, path: str | os.PathLike) -> None:
        super().remove_checkpoint(path)
        Path(str(path) + HASH_SUFFIX).unlink(missing_ok=True)

    def load_checkpoint(
        self,
        path: str | os.PathLike,
        map_location: Any | None = lambda storage, loc: storage,
        weights_only: bool | None = None,
    ) -> dict[str, Any]:
        # weights_only is always True here: a checkpoint never runs code (module docstring)
        checkpoint = load_checkpoint(path, map_location, "a Lightning checkpoint")
        if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
            raise CorruptFileError(
                f"{path}: loaded, but it is not a Lightning checkpoint (no 'state_dict'; "
                f"got {type(checkpoint).__name__})"
            )
        return checkpoint


def _rng_state() -> dict[str, Any]:
    """Global random states as tensors and plain Python values, so that checkpoints stay loadable
    with ``torch.load(weights_only=True)`` (LightningCLI reads ``--ckpt_path`` that way)."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, py_state, py_gauss = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "numpy": {
            "kind": str(kind),
            "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "gauss": float(gauss),
        },
        "python": {"version": int(version), "state": torch.tensor(py_state, dtype=torch.int64), "gauss": py_gauss},
    }


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n = state["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = state["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["state"].tolist()), p["gauss"]))


class RNGStateCheckpoint(pl.Callback):
    """Saves the global random states (torch CPU, numpy, Python) of this process in every checkpoint
    and restores them at the first training batch after a resume.

    Restoring then, not when the checkpoint is loaded, matters: between loading and the first batch
    the resumed run creates a new DataLoader iterator, which draws from the global generator, while
    the uninterrupted run made that draw at its epoch start, before the state was captured. CUDA
    generators are not covered (GPU runs are not bitwise reproducible anyway).
    """

    def __init__(self) -> None:
        self._pending: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        return _rng_state()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._pending = state_dict

    def on_train_batch_start(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any, batch_idx: int
    ) -> None:
        if self._pending is not None:
            _set_rng_state(self._pending)
            self._pending = None
