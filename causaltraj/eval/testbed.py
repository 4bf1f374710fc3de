"""``causaltraj testbed``: when does causal logic help? Regret against oracles, per group, and the
response of predictions to interventions, on domain pairs with a known causal truth.

``causaltraj testbed run --pair PAIR --seeds 0 1 2 3 4 --out DIR`` trains every method of
:data:`METHODS` on the pair's training domain (or, for the in-domain oracle, on its test domain) once
per seed and scores it on the pair's test domain; it skips runs whose ``result.json`` exists, so an
interrupted sweep continues where it stopped. ``causaltraj testbed report --out DIR`` writes the
tables (markdown + CSV) over every finished seed.

What a run measures on the test domain (:func:`evaluate`):

* minADE_k / minFDE_k overall and **per group** (planted attribute A on/off × target yielded or not,
  :func:`causaltraj.data.synthetic_datamodule.scene_groups`), and the worst group;
* **interventional-effect error**: the test scenes are re-simulated from the same random state with
  do(A = 1) and do(A = 0), and with do(C = 1) and do(C = 0) (C: a visible crossing pedestrian). The
  true effect is the difference of the simulated futures; the predicted effect is the difference of
  the model's expected trajectories (Σ_k p_k·Y_k) on the two intervened inputs. The error is their
  mean distance over the future steps, in scenes with a crosswalk (m). For the zebra attribute the
  true effect is exactly 0, so any predicted effect is the shortcut.

The report pairs every method with the plain host of the same seed (same data, same initial
weights where the architecture is the same), and gives **regret** = method − oracle per seed against
the in-domain oracle (same architecture trained on the test domain) and the cause oracle (same
architecture, the pedestrian never occluded in training or test).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from causaltraj.data.synthetic import DOMAIN_PAIRS, DOMAINS, Intervention, SyntheticConfig, generate_scenes
from causaltraj.data.synthetic.datamodule import (
    GROUP_NAMES,
    SyntheticDataModule,
    SyntheticTrajectoryDataset,
    scene_groups,
)
from causaltraj.experiment.record import code_commit

NUM_GROUPS = len(GROUP_NAMES)
#: the commit of the code this process imported, recorded with every run (taken now: a sweep that
#: outlives a merge still records the code it runs)
_COMMIT = code_commit()
#: the CSV's metric columns: minADE_k overall, in the worst group, per group; effect errors
CSV_COLUMNS: tuple[str, ...] = ("overall", "worst", *GROUP_NAMES, "do(A)", "do(C)")


@dataclass(frozen=True)
class Method:
    """One cell of the testbed table.

    * ``wrapper``: ``None`` (the plain host) or keyword arguments of a ``CausalWrapper`` around it
      (``backdoor`` given as DiffusionBackdoor keyword arguments).
    * ``objective``: ``None``, ``reweight`` (group reweighting) or ``group_dro``.
    * ``train_on``: ``train`` (the pair's training domain) or ``test`` (the in-domain oracle).
    * ``see_cause``: the crossing pedestrian is never occluded, in training and test (cause oracle).
    * ``augment``: train on scenes whose planted attribute is resampled independently of its cause.
    * ``map_blind``: the host never sees the map (every polyline removed from its input, in training
      and test): the control for strata drawn from pure noise, which replace the observed map.
    * ``two_step``: the paper's schedule — the first half of the epochs in ``stage="backdoor"`` (the
      host on its own map tokens, L_back trains the denoiser), the rest in ``stage="causal"`` (backdoor
      and map encoder frozen, strata in use), with a fresh optimizer and schedule for each step.

    A wrapper with ``combine="tde"`` has its α chosen on the validation split after training
    (:meth:`causaltraj.plugins.CausalWrapper.calibrate_tde`, minADE_k with k = the testbed's modes).
    """

    description: str
    wrapper: dict | None = None
    objective: str | None = None
    train_on: str = "train"
    see_cause: bool = False
    augment: bool = False
    two_step: bool = False
    map_blind: bool = False


#: the plug-in as configs/synthetic/gru_causal.yaml set it before CausalWrapper v2 (now gru_causal_v1.yaml) (zero
#: counterfactual, context subtraction, diffusion strata of strength 0.2, squared-error L_back): every
#: setting is pinned, so later changes of the defaults leave this method as it was
PLUGIN_V1 = dict(
    backdoor=dict(num_steps=100, sample_steps=2, strength=0.2, num_layers=1, loss="squared", clip_denoised=None),
    counterfactual="zeros",
    n_strata=3,
    combine="subtract",
)

METHODS: dict[str, Method] = {
    "erm": Method("plain host, empirical risk"),
    "plugin": Method("host + CausalWrapper as configs/synthetic/gru_causal_v1.yaml", wrapper=PLUGIN_V1),
    "reweight": Method("group reweighting by training-group frequencies", objective="reweight"),
    "group_dro": Method("online group DRO over the four groups", objective="group_dro"),
    "augment": Method("interventional augmentation: A resampled independently of C in training", augment=True),
    "oracle": Method("in-domain oracle: trained on the test domain", train_on="test"),
    "cause_oracle": Method("cause oracle: the crossing pedestrian always visible", see_cause=True),
}

# ---- CausalWrapper v2: one method per mechanism and option (added after the sweep of the methods
# above started; those keep their meaning). Every wrapper setting that matters is spelled out.
_JITTER = dict(num_steps=100, sample_steps=2, strength=0.2, num_layers=1)  # the regulariser (v1's strata)
_STRATA = dict(num_steps=100, sample_steps=20, strength=1.0, num_layers=1)  # draws from P(S): needs many steps
_ZEROS = dict(counterfactual="zeros")
_TDE_ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0)
METHODS.update(
    {
        "backdoor_only": Method(
            "backdoor alone: 3 diffusion strata of strength 0.2 (a regulariser), no counterfactual",
            wrapper=dict(backdoor=_JITTER, counterfactual=None, n_strata=3),
        ),
        "backdoor_strata": Method(
            "backdoor alone: 3 strata drawn from pure noise (strength 1.0, 20 DDIM steps), no counterfactual",
            wrapper=dict(backdoor=_STRATA, counterfactual=None, n_strata=3),
        ),
        "backdoor_gaussian": Method(
            "control of backdoor_only: each map token moved as far as the diffusion stratum "
            "would move it, in a random direction",
            wrapper=dict(backdoor={**_JITTER, "perturbation": "gaussian"}, counterfactual=None, n_strata=3),
        ),
        "strata_gaussian": Method(
            "control of backdoor_strata: Gaussian moves of the strata's size around the observed map",
            wrapper=dict(backdoor={**_STRATA, "perturbation": "gaussian"}, counterfactual=None, n_strata=3),
        ),
        "two_step_strata": Method(
            "backdoor_strata trained in the paper's two steps (epochs split in half)",
            wrapper=dict(backdoor=_STRATA, counterfactual=None, n_strata=3),
            two_step=True,
        ),
        "counterfactual_context": Method(
            "counterfactual alone: zero target token, decode(Ỹ − Ỹ_c)", wrapper=dict(**_ZEROS, combine="context")
        ),
        "counterfactual_learned": Method(
            "counterfactual alone: zero target token, decode(Ỹ − Ỹ_c + MLP([Ỹ, Ỹ_c]))",
            wrapper=dict(**_ZEROS, combine="learned"),
        ),
        "counterfactual_output": Method(
            "counterfactual alone: zero target token, decode(Ỹ) − decode(Ỹ_c) + decode(Ȳ_c), trained through",
            wrapper=dict(**_ZEROS, combine="output"),
        ),
        "counterfactual_hidden": Method(
            "counterfactual alone: zero target token, readout(h − h_c) on the decoder states (CausalHTP)",
            wrapper=dict(**_ZEROS, combine="hidden"),
        ),
        "tde": Method(
            "counterfactual alone as TDE: factual training, at test Y_f − α(Y_c − Y_ref), α on validation",
            wrapper=dict(**_ZEROS, combine="tde"),
        ),
        "tde_mean_history": Method(
            "tde with the running mean training history (an average agent) as X_c",
            wrapper=dict(counterfactual="mean_history", combine="tde"),
        ),
        "both_output": Method(
            "backdoor_only + counterfactual_output",
            wrapper=dict(backdoor=_JITTER, n_strata=3, **_ZEROS, combine="output"),
        ),
        "both_hidden": Method(
            "backdoor_only + counterfactual_hidden",
            wrapper=dict(backdoor=_JITTER, n_strata=3, **_ZEROS, combine="hidden"),
        ),
        "both_tde": Method("backdoor_only + tde", wrapper=dict(backdoor=_JITTER, n_strata=3, **_ZEROS, combine="tde")),
        "both_strata_output": Method(
            "backdoor_strata + counterfactual_output",
            wrapper=dict(backdoor=_STRATA, n_strata=3, **_ZEROS, combine="output"),
        ),
        "both_strata_tde": Method(
            "backdoor_strata + tde", wrapper=dict(backdoor=_STRATA, n_strata=3, **_ZEROS, combine="tde")
        ),
        "map_blind": Method("control of backdoor_strata: the plain host without any map input", map_blind=True),
    }
)


class MapBlind(nn.Module):
    """``host`` on its input with every map polyline removed
    (:func:`causaltraj.data.batch_interventions.remove_map`): the map cannot reach it."""

    def __init__(self, host: nn.Module) -> None:
        super().__init__()
        self.host = host

    def forward(self, batch):
        from causaltraj.data.batch_interventions import remove_map

        return self.host(remove_map(batch))


#: hosts the testbed can wrap (``--host``): ``gru`` (the default, the sweep's), ``cslstm`` (no map
#: tokens: backdoor methods do not apply), ``pgp`` (lane-graph traversals; 50 samples per scene),
#: ``causaltraj`` (the native model's host with its BEV raster, wrapped like any other host; the
#: intention loss of the full CausalTraj model is not used)
HOSTS: tuple[str, ...] = ("gru", "cslstm", "pgp", "causaltraj")


@dataclass(frozen=True)
class TestbedSize:
    """Scenes, model and schedule of every run (one size for every method, so runs pair)."""

    num_train: int = 4000
    num_val: int = 500
    num_test: int = 2000
    occlusion: float = 0.8
    hidden_dim: int = 32
    #: one mode: a multimodal predictor can hedge between "yield" and "drive on", so minADE_k hides a
    #: shortcut that lives in its mode probabilities; the point prediction cannot hide it
    num_modes: int = 1
    epochs: int = 8
    batch_size: int = 64
    lr: float = 3e-3
    dro_step_size: float = 0.01


def build_host(size: TestbedSize, host: str = "gru") -> nn.Module:
    """The plain host of ``--host``: ``size.num_modes`` modes (CS-LSTM: its 3 × 3 maneuver modes,
    scored by its most probable ones), width ``size.hidden_dim`` where the host has one."""
    if host == "gru":
        from causaltraj.baselines import GRUPredictor

        return GRUPredictor(future_steps=12, num_modes=size.num_modes, hidden_dim=size.hidden_dim)
    if host == "cslstm":
        from causaltraj.baselines import CSLSTM

        return CSLSTM(future_steps=12, num_lateral=3, num_longitudinal=3)
    if host == "pgp":
        from causaltraj.baselines.pgp import PGP

        return PGP(future_steps=12, num_modes=size.num_modes, num_samples=50, horizon=8, node_dim=size.hidden_dim)
    if host == "causaltraj":
        from causaltraj.models import CausalTrajHost

        return CausalTrajHost(
            future_steps=12, num_modes=size.num_modes, dim=size.hidden_dim, map_features=8, bev_channels=3
        )
    raise ValueError(f"unknown testbed host {host!r}; expected one of {HOSTS}")


def map_token_dim(host: nn.Module) -> int | None:
    """D of a host's map tokens (``None``: it has none, e.g. CS-LSTM)."""
    from causaltraj.baselines import CSLSTM
    from causaltraj.baselines.pgp import PGP

    if isinstance(host, CSLSTM):
        return None
    if isinstance(host, PGP):
        return host.encoder.node.gru.hidden_size
    return host.context_dim


def applicable(method: Method, host: str) -> bool:
    """False for a method about the map on a host that reads none (CS-LSTM): a backdoor (it
    stratifies map tokens) and ``map_blind`` (the plain host itself there)."""
    about_map = method.map_blind or (method.wrapper is not None and method.wrapper.get("backdoor") is not None)
    return not (about_map and host == "cslstm")


def build_model(method: Method, size: TestbedSize, host: str = "gru") -> nn.Module:
    plain = build_host(size, host)
    if method.map_blind:
        if method.wrapper is not None:
            raise ValueError("a map-blind testbed method wraps nothing")
        return MapBlind(plain)
    if method.wrapper is None:
        return plain
    from causaltraj.plugins import CausalWrapper, DiffusionBackdoor

    kwargs = dict(method.wrapper)
    bd = kwargs.pop("backdoor", None)
    backdoor = None
    if bd is not None:
        dim = map_token_dim(plain)
        if dim is None:
            raise ValueError(f"this testbed method needs map tokens to stratify, and host {host!r} has none")
        backdoor = DiffusionBackdoor(token_dim=dim, **bd)
    return CausalWrapper(plain, backdoor=backdoor, stage="backdoor" if method.two_step else "joint", **kwargs)


def datamodule(pair: str, method: Method, size: TestbedSize, seed: int, host: str = "gru") -> SyntheticDataModule:
    train_domain, test_domain = DOMAIN_PAIRS[pair]
    extra = {"with_bev": True} if host == "causaltraj" else {}  # the native host reads the BEV raster
    return SyntheticDataModule(
        num_train=size.num_train,
        num_val=size.num_val,
        num_test=size.num_test,
        seed=seed,
        train_domain=test_domain if method.train_on == "test" else train_domain,
        batch_size=size.batch_size,
        pedestrian_occlusion=0.0 if method.see_cause else size.occlusion,
        train_intervention="resample_spurious" if method.augment else "none",
        **extra,
    )


def group_frequencies(dataset: SyntheticTrajectoryDataset) -> list[float]:
    counts = np.bincount(scene_groups(dataset.scenes), minlength=NUM_GROUPS)
    return (counts / counts.sum()).tolist()


# ------------------------------------------------------------------------------------------------
# evaluation
# ------------------------------------------------------------------------------------------------


#: predictions of one or more model variants on some scenes: ``scenes -> [(trajectories, probs), …]``
#: (``S × K × T_f × 2`` and ``S × K`` each), one entry per variant
VariantPredictor = Callable[[Any], list[tuple[Tensor, Tensor]]]


@torch.no_grad()
def predict(model: nn.Module, scenes, seed: int, batch_size: int = 500) -> tuple[Tensor, Tensor]:
    """Trajectories ``S × K × T_f × 2`` and mode probabilities ``S × K`` of ``model`` on ``scenes``."""

    def one(batch) -> list[tuple[Tensor, Tensor]]:
        pred = model(batch)
        return [(pred.trajectories, pred.probs)]

    return predict_batched(one, model, scenes, seed, batch_size)[0]


@torch.no_grad()
def predict_tde_alphas(
    wrapper: nn.Module, scenes, seed: int, alphas: Sequence[float], batch_size: int = 500
) -> list[tuple[Tensor, Tensor]]:
    """A ``combine="tde"`` wrapper's predictions at every α, one factual and one counterfactual pass
    per batch (:meth:`causaltraj.CausalWrapper.tde_predictions`): one (trajectories, probs) per α."""
    a = torch.tensor([float(x) for x in alphas])

    def variants(batch) -> list:
        pred = wrapper.tde_predictions(batch, a)
        return list(zip(pred.trajectories.chunk(len(a)), pred.probs.chunk(len(a))))

    return predict_batched(variants, wrapper, scenes, seed, batch_size)


def predict_batched(
    forward: Callable[[Any], list[tuple[Tensor, Tensor]]], model: nn.Module, scenes, seed: int, batch_size: int
) -> list[tuple[Tensor, Tensor]]:
    """``forward(batch)`` → (trajectories, probs) per variant, over ``scenes`` in batches of
    ``batch_size``; concatenated per variant."""
    from causaltraj.data.batch import collate_samples

    dataset = SyntheticTrajectoryDataset(scenes, "testbed")
    model.eval()
    torch.manual_seed(seed)  # the wrapper's strata are random: the same draws for every evaluation
    parts: list[list[tuple[Tensor, Tensor]]] = []
    for start in range(0, len(dataset), batch_size):
        batch = collate_samples([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
        parts.append(forward(batch))
    return [(torch.cat([b[v][0] for b in parts]), torch.cat([b[v][1] for b in parts])) for v in range(len(parts[0]))]


def expected_trajectory(traj: Tensor, probs: Tensor) -> Tensor:
    """Σ_k p_k·Y_k: ``S × T_f × 2``."""
    return (traj * probs[..., None, None]).sum(1)


def displacement_errors(traj: Tensor, probs: Tensor, future: Tensor, k: int) -> dict[str, Tensor]:
    """Per-scene minADE_k, minFDE_k (over the k most likely modes) and ADE_1: each ``S``."""
    from causaltraj.metrics.functional import ade_per_mode, fde_per_mode, top_k_modes

    top = top_k_modes(traj, probs, k)
    top1 = top_k_modes(traj, probs, 1)
    return {
        f"minADE_{k}": ade_per_mode(top, future).amin(-1),
        f"minFDE_{k}": fde_per_mode(top, future).amin(-1),
        "ADE_1": ade_per_mode(top1, future)[:, 0],
    }


def effect_error(
    predict_variants: VariantPredictor,
    pair: str,
    seed: int,
    n: int,
    config: SyntheticConfig,
    on: Intervention,
    off: Intervention,
) -> list[dict[str, float]]:
    """Per variant: the mean over scenes with a crosswalk of the step-averaged distance between the
    predicted and the true effect of switching from ``off`` to ``on`` (m), and the mean size of each
    effect (m). The intervened scenes are simulated once for every variant."""
    test_domain = DOMAIN_PAIRS[pair][1]
    seed_test = SyntheticDataModule(seed=seed, train_domain=test_domain).split_seed(test_domain, "test")
    a = generate_scenes(n, test_domain, seed=seed_test, config=config, intervention=on)
    b = generate_scenes(n, test_domain, seed=seed_test, config=config, intervention=off)
    true = torch.from_numpy(a.future - b.future)
    keep = torch.from_numpy(a.truth["crosswalk"])
    truth = {"true": float(true.norm(dim=-1).mean(-1)[keep].mean()), "scenes": int(keep.sum())}
    out = []
    for pa, pb in zip(predict_variants(a), predict_variants(b)):
        pred = expected_trajectory(*pa) - expected_trajectory(*pb)
        err = (pred - true).norm(dim=-1).mean(-1)[keep]
        out.append(
            {
                "error": float(err.mean()),
                "true": truth["true"],
                "predicted": float(pred.norm(dim=-1).mean(-1)[keep].mean()),
                "scenes": truth["scenes"],
            }
        )
    return out


def evaluate(model: nn.Module, pair: str, method: Method, size: TestbedSize, seed: int, host: str = "gru") -> dict:
    """Everything a testbed run reports (see the module docstring)."""
    return evaluate_variants(model, lambda scenes: [predict(model, scenes, seed)], pair, method, size, seed, host)[0]


def evaluate_variants(
    model: nn.Module,
    predict_variants: VariantPredictor,
    pair: str,
    method: Method,
    size: TestbedSize,
    seed: int,
    host: str = "gru",
) -> list[dict]:
    """:func:`evaluate` for several variants of one model at once (e.g. a TDE wrapper at every α,
    :func:`predict_tde_alphas`): the test scenes and their intervened twins are simulated once."""
    dm = datamodule(pair, method, size, seed, host)
    test_domain = DOMAIN_PAIRS[pair][1]
    config = dm.config
    scenes = generate_scenes(size.num_test, test_domain, seed=dm.split_seed(test_domain, "test"), config=config)
    future = torch.from_numpy(scenes.future)
    groups = torch.from_numpy(scene_groups(scenes))
    effects = {
        "do(A)": (Intervention(spurious=True), Intervention(spurious=False)),
        "do(C)": (
            Intervention(crossing_pedestrian=True, pedestrian_visible=True),
            Intervention(crossing_pedestrian=False, pedestrian_visible=True),
        ),
    }
    if DOMAINS[test_domain].spurious is None:
        effects.pop("do(A)")
    effect_errors = {
        name: effect_error(predict_variants, pair, seed, size.num_test, config, on, off)
        for name, (on, off) in effects.items()
    }
    strata = strata_diagnostics(model, scenes, seed) if getattr(model, "backdoor", None) is not None else None
    records = []
    for v, (traj, probs) in enumerate(predict_variants(scenes)):
        errors = displacement_errors(traj, probs, future, size.num_modes)
        out: dict = {"overall": {k: float(e.mean()) for k, e in errors.items()}, "groups": {}}
        for g, name in enumerate(GROUP_NAMES):
            sel = groups == g
            if bool(sel.any()):
                out["groups"][name] = {"count": int(sel.sum()), **{k: float(e[sel].mean()) for k, e in errors.items()}}
        out["effects"] = {name: errs[v] for name, errs in effect_errors.items()}
        if strata is not None:
            out["strata"] = strata
        records.append(out)
    return records


#: test scenes the strata diagnostics use (the linear probes fit on half of them)
STRATA_PROBE_SCENES = 1000


def strata_diagnostics(wrapper: nn.Module, scenes, seed: int) -> dict[str, float]:
    """Are a wrapper's strata strata? :func:`causaltraj.plugins.strata.probe_strata` on the first
    :data:`STRATA_PROBE_SCENES` test scenes: |S_i − S|/|S|, cos(S_i, S), |S_i − S_j|/|S|, and linear
    probes for crosswalk presence (accuracy; majority rate beside it) and the speed limit (R²) from the
    pooled observed map tokens and from the pooled strata."""
    from causaltraj.data.batch import collate_samples
    from causaltraj.data.synthetic import MAP_FEATURES
    from causaltraj.plugins.strata import probe_strata

    dataset = SyntheticTrajectoryDataset(scenes, "testbed")
    batch = collate_samples([dataset[i] for i in range(min(len(dataset), STRATA_PROBE_SCENES))])
    return probe_strata(wrapper, batch, MAP_FEATURES, seed=seed)


# ------------------------------------------------------------------------------------------------
# training
# ------------------------------------------------------------------------------------------------


def train(pair: str, method_name: str, size: TestbedSize, seed: int, host: str = "gru") -> tuple[nn.Module, dict]:
    """Train one cell; returns the model and facts of the fit (seconds, epochs, parameters; for a
    ``tde`` wrapper the α chosen on validation and every candidate's val minADE_k)."""
    import lightning.pytorch as pl

    from causaltraj.tasks import TrajectoryLoss, TrajectoryTask
    from causaltraj.tasks.group_objectives import GroupDRO, GroupReweighting

    method = METHODS[method_name]
    pl.seed_everything(seed, workers=True, verbose=False)
    model = build_model(method, size, host)
    dm = datamodule(pair, method, size, seed, host)
    dm.setup("fit")
    objective = None
    if method.objective == "reweight":
        objective = GroupReweighting(group_frequencies(dm.datasets["train"]))
    elif method.objective == "group_dro":
        objective = GroupDRO(NUM_GROUPS, step_size=size.dro_step_size)
    # CS-LSTM is trained on its labelled maneuver's mode, as configs/synthetic/cslstm.yaml does
    loss = TrajectoryLoss(mode_selection="maneuver") if host == "cslstm" else None

    def fit(epochs: int):
        task = TrajectoryTask(
            model,
            loss=loss,
            eval_modes=[1, size.num_modes],
            group_objective=objective,
            # α is chosen once, after training (below), as in every run before the task learnt to
            # calibrate at each validation epoch
            tde_calibration=False,
            optimizer=lambda p: torch.optim.AdamW(p, lr=size.lr, weight_decay=1e-4),
            lr_scheduler=lambda o: torch.optim.lr_scheduler.CosineAnnealingLR(o, epochs),
        )
        trainer = pl.Trainer(
            max_epochs=epochs,
            accelerator="cpu",
            devices=1,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            gradient_clip_val=5.0,
            deterministic=False,
        )
        trainer.fit(task, datamodule=dm)
        return trainer

    start = time.perf_counter()
    extra: dict = {}
    if method.two_step:
        first = max(1, size.epochs // 2)
        fit(first)  # step 1: stage "backdoor"
        model.set_stage("causal")  # step 2: backdoor and map encoder frozen
        trainer = fit(max(1, size.epochs - first))
        extra["two_step_epochs"] = [first, max(1, size.epochs - first)]
    else:
        trainer = fit(size.epochs)
    if getattr(model, "combine", None) == "tde" and getattr(model, "counterfactual", None) is not None:
        scores = model.calibrate_tde(dm.val_dataloader(), alphas=_TDE_ALPHAS, k=size.num_modes, seed=seed)
        extra.update(tde_alpha=model.tde_alpha, tde_val_minADE={str(a): v for a, v in scores.items()})
    seconds = time.perf_counter() - start
    val = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    return model, {
        "fit_seconds": seconds,
        "epochs": int(trainer.current_epoch),
        "parameters": sum(p.numel() for p in model.parameters()),
        "val": val,
        **extra,
    }


def host_dir(out: Path, host: str = "gru") -> Path:
    """Where a host's runs live: ``out`` itself for the GRU (the layout of every earlier sweep),
    ``out/host_<name>`` for the others, so that ``report --out`` never mixes hosts."""
    return out if host == "gru" else out / f"host_{host}"


def run_cell(pair: str, method: str, seed: int, size: TestbedSize, out: Path, host: str = "gru") -> Path:
    """Train and evaluate one (pair, method, seed); skipped if its ``result.json`` exists."""
    path = host_dir(out, host) / pair / method / f"seed_{seed}" / "result.json"
    if path.exists():
        return path
    model, fit = train(pair, method, size, seed, host)
    from causaltraj.io import save_checked

    # the trained weights, checksummed (``causaltraj.io.load_checked``), so later diagnostics of a
    # run need no retraining; written before result.json, whose presence marks the run finished
    save_checked(model.state_dict(), path.with_name("model.pt"))
    record = {
        "pair": pair,
        "method": method,
        "seed": seed,
        "size": asdict(size),
        "fit": fit,
        "test": evaluate(model, pair, METHODS[method], size, seed, host),
        "host": platform.node(),
        "torch_threads": torch.get_num_threads(),
        "commit": _COMMIT,
    }
    if host != "gru":
        record["predictor"] = host
    from causaltraj.eval.tables import atomic_write_text

    # unique temporary name + rename (parallel sweeps over one folder never share a temporary file)
    atomic_write_text(path, json.dumps(record, indent=1))
    return path


# ------------------------------------------------------------------------------------------------
# report
# ------------------------------------------------------------------------------------------------


def load_results(out: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(out.glob("*/*/seed_*/result.json"))]


def _metric(record: dict, name: str, key: str) -> float | None:
    """A scalar of one run: metric ``key`` (``minADE_5``, ``ADE_1`` …) ``overall``, in the ``worst``
    group or in a named group; or an effect error (``do(A)``, ``do(C)``)."""
    t = record["test"]
    if name == "overall":
        return t["overall"][key]
    if name == "worst":
        return max(g[key] for g in t["groups"].values())
    if name in t["groups"]:
        return t["groups"][name][key]
    if name in t["effects"]:
        return t["effects"][name]["error"]
    return None


def _differences(
    by: dict, pair: str, seeds: Sequence[int], k: str, method: str, column: str, minus: str | None = None
) -> list[float]:
    """``column`` of ``method`` per seed (``k``: the metric key), minus ``minus``'s of the same seed
    when given; seeds where either run or value is missing are left out."""
    vals = []
    for s in seeds:
        a = by.get((pair, method, s))
        b = by.get((pair, minus, s)) if minus else None
        if a is None or (minus and b is None):
            continue
        va = _metric(a, column, k)
        vb = _metric(b, column, k) if b is not None else 0.0
        if va is not None and vb is not None:
            vals.append(va - vb)
    return vals


def _paired_cell(d: Sequence[float]) -> str:
    """Mean paired difference and in how many seeds it is negative (``–`` without pairs)."""
    return "–" if not d else f"{np.mean(d):+.3f} ({sum(x < 0 for x in d)}/{len(d)})"


def _mean_sd(values: Sequence[float]) -> str:
    if not values:
        return "–"
    m = float(np.mean(values))
    return f"{m:.3f}" if len(values) < 2 else f"{m:.3f} ± {float(np.std(values, ddof=1)):.3f}"


def report(out: Path, doc: Path | None = None, metrics: Sequence[str] = ("minADE_{k}", "minFDE_{k}")) -> str:
    """Markdown tables per pair and metric (and ``testbed.csv`` beside the results). ``metrics`` are
    keys of a run's displacement errors; ``{k}`` is replaced by the runs' number of modes."""
    from causaltraj.eval.sweep import sign_test_p
    from causaltraj.eval.tables import atomic_write_text, markdown_table, write_csv

    records = load_results(out)
    if not records:
        raise FileNotFoundError(f"no testbed results under {out} (run `causaltraj testbed run` first)")
    by = {(r["pair"], r["method"], r["seed"]): r for r in records}
    sections, csv_rows = [], []
    for pair, metric in [(p, m) for p in DOMAIN_PAIRS if any(r["pair"] == p for r in records) for m in metrics]:
        k = metric.format(k=next(r["size"]["num_modes"] for r in records if r["pair"] == pair))
        methods = [m for m in METHODS if any(key[:2] == (pair, m) for key in by)]
        seeds = sorted({key[2] for key in by if key[0] == pair})
        groups = [g for g in GROUP_NAMES if any(g in r["test"]["groups"] for r in records if r["pair"] == pair)]
        effects = [
            e for e in ("do(A)", "do(C)") if any(e in r["test"]["effects"] for r in records if r["pair"] == pair)
        ]
        columns = ["overall", "worst", *groups, *effects]

        def values(m: str, col: str, minus: str | None = None, pair=pair, seeds=seeds, k=k) -> list[float]:
            return _differences(by, pair, seeds, k, m, col, minus)

        head = [
            "method",
            "seeds",
            *[f"{k} {c}" if c in ("overall", "worst") or c in groups else f"{c} effect error" for c in columns],
        ]
        rows = [[m, len(values(m, "overall")), *[_mean_sd(values(m, c)) for c in columns]] for m in methods]
        regret_head = [
            "method",
            "regret vs oracle: overall",
            "worst group",
            "regret vs cause oracle: overall",
            "worst group",
        ]
        regret = [
            [m, *[_mean_sd(values(m, c, o)) for o in ("oracle", "cause_oracle") for c in ("overall", "worst")]]
            for m in methods
            if m not in ("oracle", "cause_oracle")
        ]
        paired_head = ["method − erm", "metric", "mean diff", "lower in", "sign test p"]
        paired = []
        for m in methods:
            if m == "erm" or m in ("oracle", "cause_oracle"):
                continue
            for c in ("overall", "worst", *(effects if metric == metrics[0] else ())):
                d = values(m, c, "erm")
                if not d:
                    continue
                wins, n = sum(x < 0 for x in d), sum(x != 0 for x in d)
                paired.append([m, c, f"{np.mean(d):+.3f}", f"{wins} / {len(d)}", f"{sign_test_p(wins, n):.3g}"])
        for m in methods:
            for s in seeds:
                if (pair, m, s) in by:
                    r = by[(pair, m, s)]
                    csv_rows.append(
                        [pair, k, m, s, *[_metric(r, c, k) for c in CSV_COLUMNS], round(r["fit"]["fit_seconds"], 1)]
                    )
        train_dom, test_dom = DOMAIN_PAIRS[pair]
        strata_rows = []
        for m in methods:
            diag = [
                by[(pair, m, s)]["test"]["strata"]
                for s in seeds
                if (pair, m, s) in by and "strata" in by[(pair, m, s)]["test"]
            ]
            if diag:
                strata_rows.append([m, len(diag), *[_mean_sd([d[c] for d in diag if c in d]) for c in STRATA_COLUMNS]])
        strata_part = (
            []
            if metric != metrics[0] or not strata_rows
            else [
                "Strata (1000 test scenes; probes fit on half the scenes, scored on the other half; a probe "
                "on strata that stratify scores near the majority rate / R² ≤ 0):",
                "",
                markdown_table(["method", "seeds", *STRATA_HEADERS], strata_rows),
                "",
            ]
        )
        sections.append(
            "\n".join(
                [
                    f"### {pair}, {k}: train `{train_dom}` → test `{test_dom}` (mean ± sd over seeds {seeds})",
                    "",
                    f"Test-domain {k} (m) overall, in the worst group and per group; interventional-effect "
                    "error (m, lower is better):",
                    "",
                    markdown_table(head, rows),
                    "",
                    "Regret (method − oracle of the same seed, m):",
                    "",
                    markdown_table(regret_head, regret),
                    "",
                    "Paired with the plain host (same seed), exact two-sided sign test:",
                    "",
                    markdown_table(paired_head, paired),
                    "",
                    *strata_part,
                ]
            )
        )
    sections.append(_summary(by, metrics[0]))
    sections.append(_compute_line(records))
    write_csv(out / "testbed.csv", ["pair", "metric", "method", "seed", *CSV_COLUMNS, "fit_seconds"], csv_rows)
    text = "\n".join(sections)
    atomic_write_text(out / "testbed.md", text)
    if doc is not None:
        atomic_write_text(doc, splice(doc.read_text() if doc.exists() else "", text))
    return text


def _compute_line(records: Sequence[dict]) -> str:
    """The training time the tables cost: runs, total and range of ``fit_seconds`` (training plus,
    for TDE, calibration; not the evaluation), and the commits the runs recorded."""
    seconds = [float(r["fit"]["fit_seconds"]) for r in records]
    total = int(round(sum(seconds)))
    commits = sorted({str(r["commit"])[:7] if r.get("commit") else "unrecorded" for r in records})
    return (
        f"Compute: {len(records)} runs, {total // 3600} h {total % 3600 // 60:02d} min of fit time in all "
        f"({min(seconds):.0f}–{max(seconds):.0f} s per run; `fit_seconds` of each run in testbed.csv); "
        f"commits {', '.join(commits)}.\n"
    )


#: (method, its control, what the paired difference asks): a difference near 0 says the part that
#: differs does not matter; the control is the run of the same seed
CONTROLS: tuple[tuple[str, str, str], ...] = (
    ("backdoor_only", "backdoor_gaussian", "strength-0.2 strata: does the diffusion model matter, or any jitter?"),
    ("backdoor_strata", "strata_gaussian", "strength-1.0 strata: draws from P(S) or Gaussian moves of their size?"),
    ("backdoor_strata", "map_blind", "strength-1.0 strata: more than deleting the map?"),
    ("two_step_strata", "backdoor_strata", "the paper's two-step schedule against joint training"),
    ("both_output", "counterfactual_output", "adding strength-0.2 strata to the output counterfactual"),
    ("both_strata_output", "counterfactual_output", "adding strength-1.0 strata to the output counterfactual"),
    ("both_strata_output", "backdoor_strata", "adding the output counterfactual to strength-1.0 strata"),
    ("counterfactual_output", "counterfactual_context", "output subtraction against context subtraction"),
    ("counterfactual_hidden", "counterfactual_context", "decoder-state subtraction against context subtraction"),
    ("tde_mean_history", "tde", "mean-history X_c against the zero token"),
)


def _summary(by: dict, metric: str) -> str:
    """Two wide tables over every pair: each method against the plain host, and each control pair
    (:data:`CONTROLS`); cells are mean paired differences (m) and the seeds in which they are < 0."""
    pairs = [p for p in DOMAIN_PAIRS if any(key[0] == p for key in by)]
    if not pairs:
        return ""
    ks = {p: metric.format(k=next(r["size"]["num_modes"] for key, r in by.items() if key[0] == p)) for p in pairs}
    seeds = {p: sorted({key[2] for key in by if key[0] == p}) for p in pairs}
    columns = ("overall", "worst", "do(A)", "do(C)")
    head = ["method", *[f"{p}: Δ {c}" for p in pairs for c in columns]]
    methods = [m for m in METHODS if m not in ("erm", "oracle", "cause_oracle") and any(key[1] == m for key in by)]

    def cells(m: str, minus: str) -> list[str]:
        return [_paired_cell(_differences(by, p, seeds[p], ks[p], m, c, minus)) for p in pairs for c in columns]

    against_host = [[m, *cells(m, "erm")] for m in methods]
    controls = [
        [f"{m} − {c}", question, *cells(m, c)]
        for m, c, question in CONTROLS
        if any(key[1] == m for key in by) and any(key[1] == c for key in by)
    ]
    from causaltraj.eval.tables import markdown_table

    metric_name = ", ".join(sorted(set(ks.values())))
    parts = [
        f"### Summary: every method − the plain host, both pairs ({metric_name}; interventional-effect errors)",
        "",
        "Mean paired difference over seeds (m; negative = lower than the plain host of the same seed) and "
        "in how many seeds it is lower:",
        "",
        markdown_table(head, against_host),
        "",
    ]
    if controls:
        parts += [
            "### Controls: which part of a mechanism matters",
            "",
            markdown_table(["difference", "question", *head[1:]], controls),
            "",
        ]
    return "\n".join(parts)


#: keys of a run's strata diagnostics (:func:`strata_diagnostics`) in the report, and their headers
STRATA_COLUMNS: tuple[str, ...] = (
    "relative_distance",
    "cosine",
    "between_strata",
    "crosswalk/observed",
    "crosswalk/strata",
    "crosswalk/majority",
    "speed_limit/observed",
    "speed_limit/strata",
)
STRATA_HEADERS: tuple[str, ...] = (
    "‖S_i − S‖/‖S‖",
    "cos(S_i, S)",
    "‖S_i − S_j‖/‖S‖",
    "crosswalk probe: observed",
    "crosswalk probe: strata",
    "majority rate",
    "speed-limit R²: observed",
    "speed-limit R²: strata",
)

BEGIN, END = "<!-- testbed report: begin -->", "<!-- testbed report: end -->"


def splice(document: str, tables: str) -> str:
    """``document`` with the text between the report markers replaced by ``tables`` (the markers are
    appended when missing), so a hand-written page keeps its prose around generated tables."""
    block = f"{BEGIN}\n{tables}\n{END}"
    if BEGIN in document and END in document:
        head, rest = document.split(BEGIN, 1)
        return head + block + rest.split(END, 1)[1]
    return (document.rstrip() + "\n\n" if document.strip() else "") + block + "\n"


# ------------------------------------------------------------------------------------------------
# TDE: what each α would have given on the test domain
# ------------------------------------------------------------------------------------------------


def tde_alpha_curves(
    out: Path, methods: Sequence[str] = ("tde",), alphas: Sequence[float] = _TDE_ALPHAS, host: str = "gru"
) -> str:
    """For every finished run of a ``tde`` method: its saved weights scored on the **test** domain at
    each α (overall, worst group, do(A) effect error), beside the α that validation chose. Validation
    is in the training domain, so this asks whether *any* α would have helped out of domain (an
    oracle choice no user can make), i.e. whether selection or the mechanism is what fails.

    Each run's curve is stored as ``tde_alpha.json`` beside its ``result.json`` (a rerun reads it);
    returns a markdown table per pair and writes it to ``OUT/tde_alpha.md``."""
    from causaltraj.eval.tables import atomic_write_text, markdown_table
    from causaltraj.io import file_checksum, load_checked

    root = host_dir(out, host)
    sections = []
    for pair in DOMAIN_PAIRS:
        rows = []
        for method in methods:
            curves = []
            for path in sorted((root / pair / method).glob("seed_*/result.json")):
                cache = path.with_name("tde_alpha.json")
                record = json.loads(path.read_text())
                weights = file_checksum(path.with_name("model.pt"))  # a rerun cell invalidates its curve
                if cache.exists():
                    stored = json.loads(cache.read_text())
                    # curves written before they recorded the weights: valid if newer than the weights
                    same = stored.get("weights") == weights or (
                        "weights" not in stored and cache.stat().st_mtime >= path.with_name("model.pt").stat().st_mtime
                    )
                    if stored.get("alphas") == [float(a) for a in alphas] and same:
                        curves.append(stored)
                        continue
                size = TestbedSize(**record["size"])
                model = build_model(METHODS[method], size, record.get("predictor", host))
                model.load_state_dict(load_checked(path.with_name("model.pt")))
                seed = record["seed"]
                tests = evaluate_variants(
                    model,
                    lambda scenes, model=model, seed=seed: predict_tde_alphas(model, scenes, seed, alphas),
                    pair,
                    METHODS[method],
                    size,
                    seed,
                    record.get("predictor", host),
                )
                scores = [{c: _metric({"test": t}, c, f"minADE_{size.num_modes}") for c in CSV_COLUMNS} for t in tests]
                curve = {
                    "weights": weights,
                    "alphas": [float(a) for a in alphas],
                    "chosen": record["fit"].get("tde_alpha"),
                    "at_chosen": {c: _metric(record, c, f"minADE_{size.num_modes}") for c in CSV_COLUMNS},
                    "scores": scores,
                }
                atomic_write_text(cache, json.dumps(curve, indent=1))
                curves.append(curve)
            if not curves:
                continue
            for column in ("overall", "worst", "do(A)"):
                per_alpha = [[c["scores"][j][column] for c in curves] for j in range(len(alphas))]
                chosen = [c["at_chosen"][column] for c in curves]  # the run's own test record
                best = [min(c["scores"][j][column] for j in range(len(alphas))) for c in curves]
                gain = [b - ch for b, ch in zip(best, chosen)]
                lower = sum(g < 0 for g in gain)
                rows.append(
                    [
                        method,
                        column,
                        len(curves),
                        ", ".join(f"{c['chosen']:g}" for c in curves),
                        *[_mean_sd(v) for v in per_alpha],
                        f"{np.mean(gain):+.3f} ({lower}/{len(gain)})",
                    ]
                )
        if rows:
            head = ["method", "test metric", "seeds", "α chosen on validation", *[f"α = {a:g}" for a in alphas]]
            sections.append(
                "\n".join(
                    [
                        f"### {pair}: test-domain minADE / effect error at each α (m)",
                        "",
                        "Last column: the metric at the best α per seed *on the test domain* minus the metric at "
                        "the α validation chose (what an oracle choice of α would gain; seeds where it gains).",
                        "",
                        markdown_table([*head, "at test-best α − at chosen α"], rows),
                        "",
                    ]
                )
            )
    if not sections:
        raise FileNotFoundError(f"no finished runs of {list(methods)} under {root}")
    text = "\n".join(sections)
    atomic_write_text(root / "tde_alpha.md", text)
    return text


# ------------------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="causaltraj testbed",
        allow_abbrev=False,
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = p.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train and score methods × seeds (resumable)", allow_abbrev=False)
    run.add_argument("--pair", choices=sorted(DOMAIN_PAIRS), required=True)
    run.add_argument("--methods", nargs="+", choices=list(METHODS), default=list(METHODS))
    run.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    run.add_argument("--out", type=Path, default=Path("runs/testbed"))
    run.add_argument(
        "--host",
        choices=HOSTS,
        default="gru",
        help="the predictor every method wraps (default gru; others write under OUT/host_<name>)",
    )
    for f, default in asdict(TestbedSize()).items():
        run.add_argument(f"--{f.replace('_', '-')}", type=type(default), default=default)
    rep = sub.add_parser("report", help="tables over the finished runs", allow_abbrev=False)
    rep.add_argument("--out", type=Path, default=Path("runs/testbed"))
    rep.add_argument("--doc", type=Path, default=None, help="also write the tables to this markdown file")
    rep.add_argument("--host", choices=HOSTS, default="gru", help="report the runs of this host (OUT/host_<name>)")
    alpha = sub.add_parser(
        "alpha", help="TDE runs' saved weights scored on the test domain at every α", allow_abbrev=False
    )
    alpha.add_argument("--out", type=Path, default=Path("runs/testbed"))
    tde_methods = [m for m, v in METHODS.items() if v.wrapper is not None and v.wrapper.get("combine") == "tde"]
    alpha.add_argument("--methods", nargs="+", choices=tde_methods, default=["tde"])
    alpha.add_argument("--host", choices=HOSTS, default="gru")
    return p


def main(argv: Sequence[str]) -> int:
    args = _parser().parse_args(list(argv))
    if args.command == "report":
        print(report(host_dir(args.out, args.host), args.doc))
        return 0
    if args.command == "alpha":
        print(tde_alpha_curves(args.out, args.methods, host=args.host))
        return 0
    size = TestbedSize(**{f: getattr(args, f) for f in asdict(TestbedSize())})
    methods = [m for m in args.methods if applicable(METHODS[m], args.host)]
    for m in sorted(set(args.methods) - set(methods), key=args.methods.index):
        print(f"{args.pair} {m}: skipped, host {args.host!r} reads no map", flush=True)
    for seed in args.seeds:  # seed-major: a partial sweep has complete pairs early
        for m in methods:
            start = time.perf_counter()
            path = run_cell(args.pair, m, seed, size, args.out, args.host)
            print(f"{args.pair} {m} seed {seed}: {path} ({time.perf_counter() - start:.0f} s)", flush=True)
    return 0
