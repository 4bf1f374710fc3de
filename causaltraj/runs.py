"""Run directories: every ``causaltraj fit|validate|test|predict`` writes into a folder of its own.

Layout, with ``BASE`` the config's ``trainer.default_root_dir`` (``runs/<dataset>/<model>`` in the
shipped configs; ``--trainer.default_root_dir DIR`` moves everything)::

    BASE/version_0/                       one run (or BASE/NAME with --run_name NAME)
        config.yaml                       the resolved config of that run
        logs/version_0/metrics.csv        CSV logs (logs/version_1/ after a resume into this run)
        checkpoints/best.ckpt, last.ckpt  its checkpoints
    BASE/version_1/                       the next run of the same config: never overwrites version_0
    BASE/best.ckpt -> version_1/checkpoints/best.ckpt   links to the checkpoints of the run that
    BASE/last.ckpt -> version_1/checkpoints/last.ckpt   wrote one most recently

A new version is claimed with an atomic ``mkdir``, so two runs started at the same moment get two
folders. Links are replaced atomically (a symlink made under a temporary name, then renamed); where
the file system refuses symlinks they are hard links, or copies as a last resort.

This module is plain Python (no torch, no Lightning): the console script's fast paths use it too.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

from causaltraj.errors import UserError

#: sub-folder of a run that holds its checkpoints
CHECKPOINT_DIR = "checkpoints"
#: file names (without ``.ckpt``) that get a stable link in ``BASE``
LINK_NAMES = ("best", "last")
#: the resolved config saved in every run folder
CONFIG_FILE = "config.yaml"
#: written into a sweep run's folder when that run evaluates another run's weights instead of
#: training (``causaltraj sweep --tde-from``); holds the other run's folder. Its ``result.json`` says
#: the same (``weights_from``) once finished; the marker tells tools so while it is still running.
WEIGHTS_FROM_FILE = "weights_from.txt"
_VERSION = re.compile(r"version_(\d+)")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


class RunDirectoryError(UserError, ValueError):
    """A run folder cannot be chosen as asked (bad or taken ``--run_name``, nothing to resume)."""


def check_run_name(name: str) -> str:
    """``name`` if it is one plain folder name (letters, digits, ``_ . -``; no path separators)."""
    if not _NAME.fullmatch(name) or name in (".", ".."):
        raise RunDirectoryError(f"--run_name {name!r}: use one folder name of letters, digits, '_', '.' and '-'")
    return name


def claim_run_dir(base: str | os.PathLike, run_name: str | None = None) -> Path:
    """Create and return a new run folder under ``base``: ``base/run_name``, or the next free
    ``base/version_N``. ``mkdir`` is atomic, so concurrent callers never get the same folder; a
    ``run_name`` that already exists is an error (its files are never touched)."""
    base = Path(base)
    base.mkdir(parents=True, exist_ok=True)
    if run_name is not None:
        path = base / check_run_name(run_name)
        try:
            path.mkdir()
        except FileExistsError:
            raise RunDirectoryError(
                f"run folder {path} already exists: choose another --run_name, or continue that run with "
                f"--run_name {run_name} --ckpt_path last"
            ) from None
        return path
    n = 1 + max((int(m.group(1)) for p in base.iterdir() if (m := _VERSION.fullmatch(p.name))), default=-1)
    while True:
        path = base / f"version_{n}"
        try:
            path.mkdir()
            return path
        except FileExistsError:  # another process claimed it between listing and mkdir
            n += 1


def checkpoint_path(run_dir: str | os.PathLike, name: str) -> Path:
    """``run_dir/checkpoints/<name>.ckpt``."""
    return Path(run_dir) / CHECKPOINT_DIR / f"{name}.ckpt"


def newest_run_with(base: str | os.PathLike, name: str) -> Path | None:
    """The run folder under ``base`` whose ``checkpoints/<name>.ckpt`` was written last, or ``None``."""
    base = Path(base)
    if not base.is_dir():
        return None
    found = [
        (checkpoint_path(p, name).stat().st_mtime_ns, p)
        for p in base.iterdir()
        if p.is_dir() and not p.is_symlink() and checkpoint_path(p, name).is_file()
    ]
    return max(found)[1] if found else None


def resume_run_dir(base: str | os.PathLike, run_name: str | None) -> Path:
    """The run that ``--ckpt_path last`` continues: ``base/run_name``, or else the run under ``base``
    whose ``last.ckpt`` is newest. Raises :class:`RunDirectoryError` when there is none."""
    if run_name is not None:
        run = Path(base) / check_run_name(run_name)
        if not checkpoint_path(run, "last").is_file():
            raise RunDirectoryError(
                f"--ckpt_path last --run_name {run_name}: no {checkpoint_path(run, 'last')} to resume"
            )
        return run
    run = newest_run_with(base, "last")
    if run is None:
        raise RunDirectoryError(
            f"--ckpt_path last: no run under {base} has a {CHECKPOINT_DIR}/last.ckpt to resume "
            "(start a new run without --ckpt_path, or name the checkpoint file)"
        )
    return run


def _replace_link(target: Path, link: Path) -> None:
    """Point ``link`` at ``target`` atomically: a relative symlink if the file system allows one,
    else a hard link, else a copy (each made under a temporary name and renamed over ``link``)."""
    tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.symlink(os.path.relpath(target, link.parent), tmp)
    except OSError:
        try:
            os.link(target, tmp)
        except OSError:
            shutil.copy2(target, tmp)
    os.replace(tmp, link)


def update_links(base: str | os.PathLike, run_dir: str | os.PathLike) -> None:
    """Point ``base/best.ckpt`` and ``base/last.ckpt`` at ``run_dir``'s checkpoints of those names,
    for each one that exists (a run that has written no checkpoint yet leaves the links alone)."""
    base = Path(base)
    for name in LINK_NAMES:
        target = checkpoint_path(run_dir, name)
        if target.is_file():
            _replace_link(target, base / f"{name}.ckpt")


def run_of_checkpoint(ckpt: str | os.PathLike) -> Path | None:
    """The run folder a checkpoint belongs to (links followed), found by its ``config.yaml``: the
    checkpoint's own folder or the one above it (``RUN/checkpoints/best.ckpt``). ``None`` if neither
    holds a config."""
    real = Path(os.path.realpath(ckpt))
    for folder in (real.parent, real.parent.parent):
        if (folder / CONFIG_FILE).is_file():
            return folder
    return None
