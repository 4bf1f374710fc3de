"""The nuScenes preprocessing cache: every record of one split in one ``.npz`` file, built in parallel.

Layout of ``<cache_dir>/<version>/<split>-<options key>.npz`` (:func:`cache_path`): for each record
field of :mod:`causaltraj.data.nuscenes_extract`, the records' arrays concatenated along their first
axis, plus ``<field>__offsets`` (R + 1 int64) for the fields whose first axis varies per record
(agents, map segments, lane edges); fields of fixed shape are stacked (R × ...). A ``meta`` entry
holds the JSON of the extraction options, version and split. Loading is one ``np.load`` and slicing;
training never opens the nuScenes tables again.

:func:`build_cache` extracts with a ``multiprocessing`` pool (each worker opens the database once),
shows a tqdm progress bar, prints an estimate of the cache size from the first records before the
rest starts, writes to a temporary file in the target folder and renames it (atomic), and reports
samples/s.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from causaltraj.data.nuscenes_extract import ExtractionOptions, NuScenesExtractor

#: record fields whose first axis varies per record
RAGGED: tuple[str, ...] = ("agents_xy", "agents_yaw", "agents_mask", "agents_type", "map_points", "map_mask",
                           "map_lane", "lane_edges", "lane_tokens")


def cache_path(cache_dir: str | Path, version: str, split: str, options: ExtractionOptions) -> Path:
    return Path(cache_dir) / version / f"{split}-{options.key()}.npz"


def pack(records: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Concatenate records into the cache arrays (module docstring)."""
    if not records:
        raise ValueError("nuScenes cache: no record to pack")
    out: dict[str, np.ndarray] = {}
    for key in records[0]:
        arrays = [r[key] for r in records]
        if key in RAGGED:
            lengths = np.array([len(a) for a in arrays], dtype=np.int64)
            out[key] = np.concatenate(arrays)
            out[f"{key}__offsets"] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        else:
            out[key] = np.stack(arrays)
    return out


def record_nbytes(record: dict[str, np.ndarray]) -> int:
    return int(sum(a.nbytes for a in record.values()))


class CacheReader:
    """Random access to the records of one cache file (``len``, ``reader[i]`` → record dict)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"nuScenes cache {self.path} does not exist")
        with np.load(self.path, allow_pickle=False) as z:
            self.arrays = {k: z[k] for k in z.files}
        self.meta = json.loads(str(self.arrays.pop("meta")))
        self.tokens = [str(t) for t in self.arrays["token"]]
        self._fields = [k for k in self.arrays if not k.endswith("__offsets")]

    def __len__(self) -> int:
        return len(self.tokens)

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        rec = {}
        for key in self._fields:
            offsets = self.arrays.get(f"{key}__offsets")
            rec[key] = self.arrays[key][i] if offsets is None else self.arrays[key][offsets[i]:offsets[i + 1]]
        return rec

    def lane_graph(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Segment successor edges E × 2 and the lane token of each segment S (PGP's lane graph)."""
        rec = self[i]
        return rec["lane_edges"], rec["lane_tokens"]


# ---------------------------------------------------------------------------------------------- building
_WORKER: NuScenesExtractor | None = None


def _init_worker(dataroot: str, version: str, options: ExtractionOptions) -> None:
    global _WORKER
    _WORKER = NuScenesExtractor(dataroot, version, options)


def _extract(tok: str) -> dict[str, np.ndarray]:
    assert _WORKER is not None
    return _WORKER.extract(tok)


def build_cache(dataroot: str, version: str, split: str, tokens: Sequence[str], options: ExtractionOptions,
                output: str | Path, workers: int = 1, progress: bool = True,
                extractor: NuScenesExtractor | None = None, estimate_from: int = 16) -> dict[str, float]:
    """Extract ``tokens`` and write the cache file ``output`` atomically; returns timing figures
    (``samples``, ``seconds``, ``samples_per_s``, ``bytes``, ``estimated_bytes``)."""
    from tqdm import tqdm

    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    tokens = list(tokens)
    if not tokens:
        raise ValueError(f"nuScenes {split}: no token to extract")
    start = time.perf_counter()
    if workers > 1:
        ctx = mp.get_context("fork" if sys.platform.startswith("linux") else "spawn")
        pool = ctx.Pool(workers, initializer=_init_worker, initargs=(dataroot, version, options))
        results = pool.imap(_extract, tokens, chunksize=max(1, min(64, len(tokens) // (8 * workers))))
    else:
        ex = extractor or NuScenesExtractor(dataroot, version, options)
        pool, results = None, map(ex.extract, tokens)
    records: list[dict[str, np.ndarray]] = []
    estimate = 0.0
    try:
        bar = tqdm(total=len(tokens), desc=f"nuScenes {split}", unit="sample", disable=not progress,
                   file=sys.stderr)
        for rec in results:
            records.append(rec)
            bar.update(1)
            if len(records) == min(estimate_from, len(tokens)):
                estimate = float(np.mean([record_nbytes(r) for r in records]) * len(tokens))
                bar.write(f"nuScenes {split}: {len(tokens)} samples, estimated cache size "
                          f"{estimate / 2**20:.1f} MiB (from the first {len(records)}) -> {output}")
        bar.close()
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    arrays = pack(records)
    arrays["meta"] = np.array(json.dumps({"version": version, "split": split, "dataroot": str(dataroot),
                                          "options": options.__dict__}, default=list))
    fd, tmp = tempfile.mkstemp(dir=output.parent, suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, output)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    seconds = time.perf_counter() - start
    return {"samples": len(records), "seconds": seconds, "samples_per_s": len(records) / max(seconds, 1e-9),
            "bytes": float(output.stat().st_size), "estimated_bytes": estimate}
