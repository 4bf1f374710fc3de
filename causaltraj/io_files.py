"""Crash-safe files without torch or Lightning at import: atomic writes and checked loads.

* :func:`atomic_write` ``(path, write)`` — ``write(f)`` fills a temporary file in the same folder,
  which is flushed, fsync'ed, given the usual file mode (0666 less the umask, e.g. 0644) and renamed
  over ``path`` with ``os.replace``: readers see the old file or the new one, never a half-written one.
* :func:`atomic_write_bytes` ``(path, data)`` — the same for a bytes object.
* :func:`save_checked` / :func:`load_checked` — a checksummed cache format for anything
  ``torch.save`` accepts (torch is imported when they are called).
* :func:`checked_read` ``(path, load, what)`` — any loader, with a damaged file reported by name.
* :func:`read_json_object` ``(path, what)`` — a JSON file that must hold one object (a record, a
  run's settings), with a damaged or wrong-shaped file reported by name.

:mod:`causaltraj.io` re-exports all of them next to the Lightning pieces; this module exists so that
the console script and the tools can write files before (or without) importing torch.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any, TypeVar

T = TypeVar("T")

_MAGIC = b"CAUSALTRAJ-CHECKED-1\n"
_HEADER = struct.Struct("<Q32s")  # payload length (bytes), SHA-256 of the payload


class CorruptFileError(RuntimeError):
    """A file exists but is truncated or damaged; the message names the file and what was expected."""


def _default_file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` atomically: ``write(f)`` fills a temporary binary file in the same folder,
    which is then fsync'ed and renamed onto ``path``. Creates missing parent folders. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _default_file_mode())  # mkstemp makes 0600 files; publish with the umask's mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    try:  # make the rename itself durable (POSIX; not possible on every filesystem)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """:func:`atomic_write` of a bytes object."""
    return atomic_write(path, lambda f: f.write(data))


def save_checked(obj: Any, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` into a checksummed file (see module docstring), written atomically."""
    import torch

    buffer = io.BytesIO()
    torch.save(obj, buffer)
    payload = buffer.getvalue()
    header = _MAGIC + _HEADER.pack(len(payload), hashlib.sha256(payload).digest())
    return atomic_write(path, lambda f: (f.write(header), f.write(payload)))


def load_checked(path: str | os.PathLike, weights_only: bool = True) -> Any:
    """Load a file written by :func:`save_checked`.

    Raises:
        FileNotFoundError: no file at ``path``.
        CorruptFileError: wrong magic (not such a file), truncated, padded or checksum mismatch.
    """
    import torch

    path = Path(path)
    data = path.read_bytes()
    head = len(_MAGIC) + _HEADER.size

    def bad(problem: str) -> CorruptFileError:
        return CorruptFileError(f"{path}: {problem} ({len(data)} bytes on disk); delete the file so that it is rebuilt")

    if not data.startswith(_MAGIC):
        raise bad(f"not a checked causaltraj file (expected the header {_MAGIC!r})")
    if len(data) < head:
        raise bad("truncated inside the header")
    length, digest = _HEADER.unpack_from(data, len(_MAGIC))
    payload = data[head:]
    if len(payload) != length:
        raise bad(
            f"{'truncated' if len(payload) < length else 'has trailing bytes'}: payload of "
            f"{len(payload)} bytes, the header says {length}"
        )
    if hashlib.sha256(payload).digest() != digest:
        raise bad("checksum mismatch: the payload was altered")
    return torch.load(io.BytesIO(payload), map_location="cpu", weights_only=weights_only)


def checked_read(path: str | os.PathLike, load: Callable[[Path], T], what: str) -> T:
    """``load(path)``, turning a failure on an existing file into :class:`CorruptFileError` that names
    the file, its size and ``what`` it should be (``FileNotFoundError`` passes through)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no file at {path}")
    try:
        return load(path)
    except FileNotFoundError:
        raise
    except Exception as err:  # zipfile.BadZipFile, UnpicklingError, EOFError, pyarrow errors, ...
        raise CorruptFileError(
            f"{path}: cannot read it as {what} ({path.stat().st_size} bytes on disk; "
            f"truncated or damaged?): {type(err).__name__}: {err}"
        ) from err


def read_json_object(path: str | os.PathLike, what: str) -> dict[str, Any]:
    """The JSON object stored at ``path``. A file that is not JSON (truncated, not UTF-8) or holds
    another JSON value is a ``ValueError`` that names it and ``what`` it should be (e.g. ``"a run
    record"``); a missing file is ``FileNotFoundError``."""
    try:
        data = json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not {what} (a JSON object): {err}") from err
    if not isinstance(data, dict):
        raise ValueError(f"{path}: not {what} (a JSON object): holds a {type(data).__name__}")
    return data
