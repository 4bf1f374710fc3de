"""A TDE-wrapped config evaluated on its host's trained weights, instead of trained again.

``CausalWrapper(host, combine="tde")`` trains exactly as its host: the counterfactual enters only
at inference, Y = Y_f − α·(Y_c − Ȳ_c), with α chosen on validation, and the fit is the host's bit
for bit (same seed, same weights after every step; ``tests/eval/test_tde_from_host.py``).
Training it a second time would cost a second fit for the same weights. :func:`tde_from_host`
instead loads the finished host run's tested checkpoint into the wrapper's host, calibrates α on
the validation split (the task's own calibration: every candidate of ``tde_alphas``, the lowest
validation minADE), stores that model as ``checkpoints/tde.ckpt`` and tests it — the total direct
effect of Tang et al. (CVPR 2020) exactly as they apply it, to a trained model at inference.

One difference from training the wrapped config: a wrapped fit may pick another epoch's checkpoint
when some α > 0 validates better at that epoch; here the checkpoint is the host's choice (α = 0),
so the pair of records measures what TDE changes on the same weights and nothing else.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from causaltraj.experiment.factory import build
from causaltraj.experiment.protocol import test_metrics
from causaltraj.experiment.record import RunRecord
from causaltraj.experiment.run_settings import keep_settings
from causaltraj.io_files import atomic_write_bytes
from causaltraj.runs import WEIGHTS_FROM_FILE

_QUIET = ["--trainer.enable_progress_bar", "false"]
#: wrapper state a host checkpoint cannot hold: set by the calibration, or (the counterfactual's
#: running mean) unused by every counterfactual but ``mean_history``
_WRAPPER_STATE = ("model.reference_context", "model.tde_alpha_value", "model.counterfactual.running_history")


def holds_weights(host: RunRecord) -> bool:
    """Whether this machine holds the host run's tested checkpoint (not so for a record restored
    without its weights, ``scripts/records.sh restore``)."""
    return host.best_checkpoint is not None and Path(host.best_checkpoint).is_file()


def host_weights_digest(host: RunRecord) -> str | None:
    """SHA-256 of the host run's tested checkpoint; ``None`` when this machine does not hold it
    (:func:`holds_weights`)."""
    if not holds_weights(host):
        return None
    from causaltraj.io import file_sha256

    return file_sha256(host.best_checkpoint)


def check_same_weights(folder: Path, host: RunRecord, digest: str | None) -> None:
    """A finished evaluation in ``folder`` is reused only for the weights it evaluated: a
    ``ValueError`` naming both when its record evaluated another host run, or when the host's tested
    checkpoint (``digest``, :func:`host_weights_digest`) is not the one it evaluated — the host was
    trained again, and the record would report weights that no longer exist. Records from before the
    digest was kept, and hosts restored without their checkpoint, are not checked."""
    result = folder / "result.json"
    if not result.is_file():
        return
    earlier = RunRecord.load(result)
    if earlier.weights_from and host.folder and Path(earlier.weights_from).parts[-3:] != Path(host.folder).parts[-3:]:
        raise ValueError(
            f"--tde-from: {result} evaluated the weights of {earlier.weights_from}, not of the host run "
            f"{host.folder}: remove it to evaluate this host"
        )
    if earlier.weights_digest is not None and digest is not None and earlier.weights_digest != digest:
        raise ValueError(
            f"--tde-from: the host run {host.folder} holds other weights than {result} evaluated (its "
            f"tested checkpoint {host.best_checkpoint} changed: trained again): remove {result} to "
            "evaluate the new weights"
        )


def host_state_for_wrapper(state: dict, what: str) -> dict:
    """A host task's state dict with its model keys moved under the wrapper's ``host``
    (``model.x`` → ``model.host.x``); the loss's and metrics' keys stay. Raises ``ValueError``
    when ``state`` already holds a wrapper (``model.host.``): that is not a host's checkpoint."""
    if any(k.startswith("model.host.") for k in state):
        raise ValueError(f"{what} holds a wrapped model (keys 'model.host.*'), not a host's weights")
    return {("model.host." + k[len("model.") :] if k.startswith("model.") else k): v for k, v in state.items()}


def tde_from_host(
    config: str,
    seed: int,
    folder: Path,
    overrides: list[str],
    test_overrides: list[str],
    host: RunRecord,
    axis: str = "",
    commit: str | None = None,
    settings: dict[str, Any] | None = None,
) -> RunRecord:
    """Evaluate ``config`` (a ``CausalWrapper`` with ``combine: tde``) on the weights of the
    finished ``host`` run; returns and stores the record as ``folder/result.json`` (returned as it
    is when that exists). ``epochs`` and ``best_epoch`` are the host's, ``fit_seconds`` the
    calibration's wall time, ``weights_from`` the host run's folder, ``tde_scores`` the
    calibration's score of every candidate α; ``val_score`` is the validation metric of the
    calibrated model; ``settings`` (what ``causaltraj sweep`` asked for) are kept in the folder's
    ``settings.json`` and in the record.

    Raises ``ValueError`` when ``config`` is not a TDE wrapper, when the host run has no tested
    checkpoint, or when its weights do not fit the wrapper's host (another architecture)."""
    from causaltraj.io import METRIC_STATE_PREFIXES, load_state_dict_from

    result_file = folder / "result.json"
    if result_file.is_file():
        check_same_weights(folder, host, host_weights_digest(host))
        return RunRecord.load(result_file)
    # an evaluation interrupted before its record: nothing of it is reused (the calibration runs
    # again), so its checkpoint goes and the folder takes this call's settings
    for leftover in ("tde.ckpt", "tde.ckpt.sha256"):
        (folder / "checkpoints" / leftover).unlink(missing_ok=True)
    if not holds_weights(host):
        raise ValueError(
            f"host run {host.folder}: no tested checkpoint ({host.best_checkpoint!r}); a record restored "
            f"without its weights (scripts/records.sh restore): remove {Path(host.folder) / 'result.json'} "
            "to train the host again"
        )
    folder.mkdir(parents=True, exist_ok=True)
    digest = host_weights_digest(host)
    # tools (causaltraj curves) tell this folder from a training run's before its record exists
    atomic_write_bytes(folder / WEIGHTS_FROM_FILE, f"{host.folder}\n".encode())
    if settings is not None:
        settings = keep_settings(folder, settings)
    here = Path.cwd()
    os.chdir(folder)
    try:
        exp = build(config, list(overrides) + _QUIET, seed, run_dir=folder)
        task, model = exp.task, exp.task.model
        if not (getattr(model, "combine", None) == "tde" and getattr(model, "counterfactual", None) is not None):
            raise ValueError(
                f"{config}: --tde-from needs a CausalWrapper with combine: tde and a counterfactual "
                f"(got combine={getattr(model, 'combine', None)!r}); train it instead"
            )
        if not task.calibrates_tde():
            raise ValueError(f"{config}: its task does not calibrate α (tde_calibration is off)")
        if model.counterfactual.strategy == "mean_history":
            # its X_c is a running mean the wrapped fit accumulates: a host's run does not hold it
            raise ValueError(f"{config}: the mean_history counterfactual is learned during training; train it instead")
        what = f"the host checkpoint {host.best_checkpoint}"
        state = host_state_for_wrapper(load_state_dict_from(host.best_checkpoint, what), what)
        missing, unexpected = task.load_state_dict(state, strict=False)
        bad = [k for k in missing if not k.startswith(METRIC_STATE_PREFIXES) and k not in _WRAPPER_STATE]
        if bad or unexpected:
            raise ValueError(
                f"{what} does not fit the host of {config}: missing {bad[:5]}, unexpected {unexpected[:5]}"
            )
        start = time.perf_counter()
        # validate() runs the task's calibration at its epoch start, then scores the calibrated model
        exp.trainer.validate(task, datamodule=exp.datamodule, verbose=False)
        seconds = time.perf_counter() - start
        monitor = getattr(exp.trainer.checkpoint_callback, "monitor", None)
        score = exp.trainer.callback_metrics.get(monitor) if monitor else None
        ckpt = folder / "checkpoints" / "tde.ckpt"
        exp.trainer.save_checkpoint(str(ckpt))
        tester = build(config, list(overrides) + list(test_overrides) + _QUIET, seed, run_dir=folder)
        record = RunRecord(
            Path(config).stem,
            config,
            seed,
            axis=axis,
            folder=str(folder),
            commit=commit,
            epochs=host.epochs,
            best_epoch=host.best_epoch,
            best_checkpoint=str(ckpt),
            fit_seconds=round(seconds, 1),
            val_monitor=monitor if score is not None else None,
            val_score=float(score) if score is not None else None,
            weights_from=host.folder,
            tde_alpha=float(model.tde_alpha),
            tde_scores={f"{alpha:g}": float(score) for alpha, score in (task.tde_scores or {}).items()},
            params=sum(p.numel() for p in model.parameters()),
            settings=settings,
            weights_digest=digest,
        )
        record.metrics = test_metrics(tester, str(ckpt), drop_loss=False, verbose=True)
    finally:
        os.chdir(here)
    record.save(result_file)
    return record
