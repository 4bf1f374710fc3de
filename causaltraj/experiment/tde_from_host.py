"""A TDE-wrapped config evaluated on its host's trained weights, instead of trained again.

``CausalWrapper(host, combine="tde")`` trains exactly as its host: the counterfactual enters only
at inference, Y = Y_f − α·(Y_c − Ȳ_c), with α chosen on validation, and the fit is the host's bit
for bit (same seed, same weights after every step; ``tests/eval/test_tde_from_host.py``).
Training it a second time would cost a second fit for the same weights. :data:`TDE_CALIBRATION`
(run by :func:`causaltraj.experiment.host_weights.evaluate_on_host_weights`) instead loads the
finished host run's tested checkpoint into the wrapper's host, calibrates α on the validation split
(the task's own calibration: every candidate of ``tde_alphas``, the lowest validation minADE),
stores that model as ``checkpoints/tde.ckpt`` and tests it — the total direct effect of Tang et
al. (CVPR 2020) exactly as they apply it, to a trained model at inference.

One difference from training the wrapped config: a wrapped fit may pick another epoch's checkpoint
when some α > 0 validates better at that epoch; here the checkpoint is the host's choice (α = 0),
so the pair of records measures what TDE changes on the same weights and nothing else.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from causaltraj.experiment.factory import Experiment
from causaltraj.experiment.host_weights import PostHoc

if TYPE_CHECKING:  # `causaltraj sweep --help` must not import torch
    from torch import Tensor

#: wrapper state a host checkpoint cannot hold: set by the calibration, or (the counterfactual's
#: running mean) unused by every counterfactual but ``mean_history``
_WRAPPER_STATE = ("model.reference_context", "model.tde_alpha_value", "model.counterfactual.running_history")


#: state only a wrapper with causal parts holds (every counterfactual registers its running mean,
#: whatever its strategy; the learned combination has weights of its own)
_CAUSAL_PARTS = ("model.counterfactual.", "model.backdoor.", "model.combiner.")


def host_state_for_wrapper(state: dict[str, Tensor], what: str) -> dict[str, Tensor]:
    """A host task's state dict with its model keys moved under the wrapper's ``host``
    (``model.x`` → ``model.host.x``); the loss's and metrics' keys stay.

    A wrapper without causal parts (no counterfactual, no backdoor: the native model's variant D,
    a :class:`causaltraj.CausalWrapper` whose output is its host's) is its host: its ``model.host.*``
    keys are kept where they are and its inert wrapper state is dropped, so the calibration sets
    the new wrapper's own. Raises ``ValueError`` when ``state`` holds a wrapper with causal parts:
    that is not a host's checkpoint."""
    if any(k.startswith("model.host.") for k in state):
        causal = sorted(k for k in state if k.startswith(_CAUSAL_PARTS))
        if causal:
            raise ValueError(
                f"{what} holds a wrapped model with causal parts (keys 'model.host.*' and {causal[0]!r}), "
                "not a host's weights"
            )
        return {k: v for k, v in state.items() if k not in _WRAPPER_STATE}
    return {("model.host." + k[len("model.") :] if k.startswith("model.") else k): v for k, v in state.items()}


def _calibrate(config: str) -> Callable[[Experiment, str], Callable[[], dict[str, Any]]]:
    """The post-hoc step of :data:`TDE_CALIBRATION`: checks that ``config`` is a TDE wrapper its task
    calibrates, loads the host's weights into the wrapper's host; α is chosen by the validation
    that follows (the task calibrates at each validation epoch's start)."""

    def step(exp: Experiment, checkpoint: str) -> Callable[[], dict[str, Any]]:
        from causaltraj.io import METRIC_STATE_PREFIXES, load_state_dict_from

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
        what = f"the host checkpoint {checkpoint}"
        state = host_state_for_wrapper(load_state_dict_from(checkpoint, what), what)
        missing, unexpected = task.load_state_dict(state, strict=False)
        bad = [k for k in missing if not k.startswith(METRIC_STATE_PREFIXES) and k not in _WRAPPER_STATE]
        if bad or unexpected:
            raise ValueError(
                f"{what} does not fit the host of {config}: missing {bad[:5]}, unexpected {unexpected[:5]}"
            )
        return lambda: {
            "tde_alpha": float(model.tde_alpha),
            "tde_scores": {f"{alpha:g}": float(score) for alpha, score in (task.tde_scores or {}).items()},
        }

    return step


#: ``causaltraj sweep --tde-from``: α calibrated on the host's weights, stored as ``tde.ckpt``; the
#: record's ``fit_seconds`` is the calibration's wall time, ``tde_alpha`` the chosen α and
#: ``tde_scores`` the calibration's score of every candidate
TDE_CALIBRATION = PostHoc("--tde-from", "tde.ckpt", _calibrate)
