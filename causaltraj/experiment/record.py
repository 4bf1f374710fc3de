"""One record per run and test condition: :class:`RunRecord`, stored as JSON.

Every tool that trains or tests reports its results as records — ``compare`` and ``ablation`` one
per test split, ``eval robustness`` one per perturbation, ``eval generalisation`` one per (train
domain, test domain), ``sweep`` one per (config, axis value, seed) — and stores each one as a JSON
file beside the run's checkpoints when it is finished (:func:`causaltraj.experiment.run_conditions`),
so a rerun of the same command skips it. A record with an ``error`` is a table row, never stored.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from causaltraj.io_files import read_json_object


def code_commit() -> str | None:
    """The short git commit of this package's checkout (``None`` outside a git checkout). Call it at
    import time of the module that records results: a long run then records the code it imported,
    not whatever the checkout holds when it finishes."""
    import subprocess

    try:
        return (
            subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"],
                cwd=Path(__file__).parent,
                text=True,
                capture_output=True,
                timeout=10,
                check=True,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        return None


@dataclass
class RunRecord:
    """A run of one config on one test condition.

    Identity: ``name`` (the run's name: the config's stem or a run spec's ``NAME``), ``config``
    (path), ``seed``, and the condition's coordinates that apply — ``split`` (the datamodule's test
    split), ``condition`` (a robustness perturbation spec such as ``noise:8``), ``train_domain`` /
    ``test_domain`` (domain generalisation), ``axis`` (the value of a sweep's data axis, ``""``
    without one).

    Results: ``metrics`` (test metrics without the ``test/`` prefix; metres for displacement
    errors, fractions for miss rates), ``params`` (all parameters of the predictor, frozen ones
    included), ``latency_ms`` (CPU, batch 1, median over scenes), ``fit_seconds`` (wall time of
    the fit in this process), ``epochs`` (trained), ``best_epoch`` and ``best_checkpoint`` (the
    checkpoint tested), ``val_monitor`` and ``val_score`` (the validation metric that chose that
    checkpoint and its value there: what a choice of learning rate or size may look at), ``folder``
    (the run's folder), ``resumed`` (the fit continued from
    ``last.ckpt``), ``commit`` (of the code that ran), ``error`` (one line, for a failed run),
    ``weights_from`` (the folder of the run whose trained weights this one reuses, e.g. a TDE
    wrapper evaluated on its host's checkpoint), ``tde_alpha`` (the α its calibration chose) and
    ``tde_scores`` (that calibration's score of every candidate: α written as text, e.g. ``"0.25"``
    → validation minADE over all modes in metres, of the weights the run tested), ``settings``
    (what the run was made with, :func:`causaltraj.experiment.run_settings.run_settings`: a later
    sweep reuses the record only for the same settings; ``None`` in records from before they were
    kept), ``weights_digest`` (SHA-256 of the tested checkpoint of the run in ``weights_from`` when
    this record was made: a later call tells from it that those weights were replaced since),
    ``rescore_epoch`` and ``rescore_scores`` (a mode-score refit on a host's weights, ``causaltraj
    sweep --rescore-from``: the refit epoch kept, 0 = the host's head, and the validation minADE_1
    in m after each refit epoch, index 0 before the first).
    """

    name: str
    config: str
    seed: int | None = None
    split: str | None = None
    condition: str | None = None
    train_domain: str | None = None
    test_domain: str | None = None
    axis: str = ""
    metrics: dict[str, float] = field(default_factory=dict)
    params: int | None = None
    latency_ms: float | None = None
    fit_seconds: float | None = None
    epochs: int | None = None
    best_epoch: int | None = None
    best_checkpoint: str | None = None
    val_monitor: str | None = None
    val_score: float | None = None
    folder: str | None = None
    resumed: bool = False
    commit: str | None = None
    error: str | None = None
    weights_from: str | None = None
    tde_alpha: float | None = None
    tde_scores: dict[str, float] | None = None
    settings: dict[str, Any] | None = None
    weights_digest: str | None = None
    rescore_epoch: int | None = None
    rescore_scores: list[float] | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready values (every field)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RunRecord:
        """The record of :meth:`to_dict`; also reads the ``result.json`` of earlier ``causaltraj
        sweep`` versions (no ``name``: the config's stem). Unknown keys are ignored."""
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values.setdefault("name", Path(str(data.get("config", ""))).stem)
        values.setdefault("config", "")
        for name in ("metrics", "tde_scores"):
            table = values.get(name)
            if table is not None and not isinstance(table, dict):
                raise ValueError(f"field {name!r}: expected an object of name → number, got {type(table).__name__}")
        values["metrics"] = {k: float(v) for k, v in (values.get("metrics") or {}).items()}
        if values.get("settings") is not None and not isinstance(values["settings"], dict):
            raise ValueError(f"field 'settings': expected an object, got {type(values['settings']).__name__}")
        curve = values.get("rescore_scores")
        if curve is not None:
            if not isinstance(curve, list):
                raise ValueError(f"field 'rescore_scores': expected a list of numbers, got {type(curve).__name__}")
            values["rescore_scores"] = [float(v) for v in curve]
            kept = values.get("rescore_epoch")
            if kept is not None and not (isinstance(kept, int) and 0 <= kept < len(curve)):
                raise ValueError(f"field 'rescore_epoch': {kept!r} is not an epoch of its {len(curve)}-point curve")
        if values.get("tde_scores") is not None:
            values["tde_scores"] = {str(k): float(v) for k, v in values["tde_scores"].items()}
        return cls(**values)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_json(cls, text: str) -> RunRecord:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | os.PathLike) -> Path:
        """Write the record to ``path`` atomically (fsynced temporary file + rename: the file marks
        the condition as done, so it is never half-written)."""
        from causaltraj.io_files import atomic_write_bytes

        return atomic_write_bytes(path, self.to_json().encode())

    @classmethod
    def load(cls, path: str | os.PathLike) -> RunRecord:
        """The record stored at ``path``; a damaged file (truncated, or JSON that is not an object
        of record fields) is a ``ValueError`` naming it."""
        data = read_json_object(path, "a run record")
        try:
            return cls.from_dict(data)
        except (TypeError, ValueError, AttributeError) as err:
            raise ValueError(f"{path}: not a run record: {err}") from err


def load_records(paths: Any) -> list[RunRecord]:
    """The records of the JSON files ``paths`` (any iterable of paths), in order."""
    return [RunRecord.load(p) for p in paths]
