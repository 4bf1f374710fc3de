"""Crash-safe files: atomic writes, checked loads, and the Lightning pieces that use them.

Helpers for any module that writes a cache or an output:

* :func:`atomic_write` ``(path, write)`` — ``write(f)`` fills a temporary file in the same folder,
  which is flushed, fsync'ed and renamed over ``path`` with ``os.replace``: readers see the old file
  or the new one, never a half-written one (a crash leaves only a ``.tmp`` file, removed on error).
* :func:`atomic_write_bytes` ``(path, data)`` — the same for a bytes object.
* :func:`save_checked` / :func:`load_checked` — a cache format for anything ``torch.save`` accepts
  (tensors, numpy arrays, dicts of them): a header with a magic string, the payload length and its
  SHA-256, then the payload; :func:`load_checked` raises :class:`CorruptFileError` naming the file
  when it is truncated, padded or altered, so a damaged cache is rebuilt, never read as garbage.
* :func:`checked_read` ``(path, load, what)`` — runs any loader (``np.load``, ``pd.read_parquet``,
  ``torch.load``) and turns its failure on a damaged file into :class:`CorruptFileError` naming the
  file, its size and what it was expected to be.

Lightning:

* :class:`AtomicCheckpointIO` — ``Trainer(plugins=[AtomicCheckpointIO()])`` or in YAML
  ``trainer.plugins: [{class_path: causaltraj.io.AtomicCheckpointIO}]``: checkpoints are written
  with :func:`atomic_write` (Lightning's default goes through an fsspec transaction whose temporary
  file lives in the system temp dir, so the final move can be a non-atomic cross-device copy), and a
  truncated checkpoint fails to load with an error naming the file.
* :class:`RNGStateCheckpoint` — a callback that stores the torch / numpy / Python random states in
  every checkpoint and restores them right before the first training batch after a resume, so a
  run resumed mid-epoch draws the same dropout / diffusion noise as an uninterrupted run.
"""

from __future__ import annotations

import io
import os
import random
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO

from causaltraj.io_files import (  # noqa: F401 - re-exported: the file helpers' historical home
    CorruptFileError,
    atomic_write,
    atomic_write_bytes,
    checked_read,
    load_checked,
    save_checked,
)


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning checkpoint IO for local paths: atomic writes and loads that name a damaged file.

    A checkpoint is a ``torch.save`` zip archive, loadable by plain ``torch.load``; truncation
    destroys its central directory (at the end), which :meth:`load_checkpoint` reports as
    :class:`CorruptFileError` naming the file instead of PyTorch's bare "failed finding central
    directory".
    """

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | os.PathLike,
                        storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} does not support storage_options, got {storage_options!r}")
        buffer = io.BytesIO()
        torch.save(checkpoint, buffer)
        atomic_write_bytes(path, buffer.getvalue())

    def load_checkpoint(self, path: str | os.PathLike, map_location: Any | None = lambda storage, loc: storage,
                        weights_only: bool | None = None) -> dict[str, Any]:
        def load(p: Path) -> dict[str, Any]:
            return torch.load(p, map_location=map_location, weights_only=bool(weights_only))

        checkpoint = checked_read(path, load, "a Lightning checkpoint (torch.save zip archive)")
        if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
            raise CorruptFileError(f"{path}: loaded, but it is not a Lightning checkpoint (no 'state_dict'; "
                                   f"got {type(checkpoint).__name__})")
        return checkpoint


def _rng_state() -> dict[str, Any]:
    """Global random states as tensors and plain Python values, so that checkpoints stay loadable
    with ``torch.load(weights_only=True)`` (LightningCLI reads ``--ckpt_path`` that way)."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    version, py_state, py_gauss = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"kind": str(kind), "keys": torch.from_numpy(np.asarray(keys, dtype=np.int64)),
                      "pos": int(pos), "has_gauss": int(has_gauss), "gauss": float(gauss)},
            "python": {"version": int(version), "state": torch.tensor(py_state, dtype=torch.int64),
                       "gauss": py_gauss}}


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

    def on_train_batch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule, batch: Any,
                             batch_idx: int) -> None:
        if self._pending is not None:
            _set_rng_state(self._pending)
            self._pending = None
