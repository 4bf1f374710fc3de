"""TrajectoryTask: the LightningModule that trains and evaluates any predictor on any datamodule.

torchgeo-style hooks: :meth:`configure_losses` and :meth:`configure_metrics` are the places that
per-dataset tasks override. Logged names are ``{stage}/{metric}``: ``train/loss_step`` (this
process's batch), ``train/loss_epoch`` (all processes), ``val/minADE_5``, ``test/MR_5`` …
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterable, Iterator, Sequence

import lightning.pytorch as pl
import torch
from lightning.pytorch.cli import LRSchedulerCallable, OptimizerCallable
from lightning.pytorch.utilities import rank_zero_info, rank_zero_warn
from torch import Tensor, nn
from torch.utils.data import DataLoader
from torchmetrics import Metric, MetricCollection

from causaltraj.data.batch import Prediction, SceneBatch
from causaltraj.metrics import MinADE, MinFDE, MissRate
from causaltraj.tasks.losses import TrajectoryLoss

#: the checkpoint entry that holds :attr:`TrajectoryTask.fit_seconds`
FIT_SECONDS_KEY = "causaltraj_fit_seconds"


def _built_by_cli() -> bool:
    try:  # private in Lightning 2.x; if it moves, fall back to the plain-Python behaviour
        from lightning.pytorch.core.mixins.hparams_mixin import _given_hyperparameters
    except ImportError:  # pragma: no cover
        return False
    return _given_hyperparameters.get() is not None


def default_optimizer(params) -> torch.optim.Optimizer:
    """AdamW, lr 1e-3, weight decay 1e-4: the optimizer of a task whose config names none."""
    return torch.optim.AdamW(params, lr=1e-3, weight_decay=1e-4)


_default_optimizer = default_optimizer  # the earlier name, which stored hyper-parameters may hold


class NonFiniteLossError(RuntimeError):
    """Training produced a NaN/inf loss; raised instead of letting a NaN checkpoint be written."""


class TrajectoryTask(pl.LightningModule):
    """Args:
    model: a predictor, ``forward(SceneBatch) -> Prediction``.
    loss: the objective (default: minADE L0 + NLL + maneuver CE, learnable weights).
    eval_modes: the k of minADE_k / minFDE_k / MR_k. Values above the model's ``num_modes`` K
        are not reported (a "minADE_10" of a 6-mode model would be its minADE_6 under a
        misleading name): a warning names them when the task is built.
    miss_threshold: miss-rate tolerance (m), 2 m as nuscenes-devkit.
    optimizer: optimizer factory (``class_path`` + ``init_args`` in configs).
    lr_scheduler: optional scheduler factory, stepped per epoch; a ``ReduceLROnPlateau`` steps on
        ``lr_monitor``.
    lr_monitor: the logged metric a ``ReduceLROnPlateau`` scheduler watches (lower is better
        unless the scheduler's ``mode`` says otherwise).
    group_objective: optional module ``(pred, batch) -> B weights`` that reweights the training
        loss per sample (:mod:`causaltraj.tasks.group_objectives`: group reweighting, group
        DRO); validation and test losses stay unweighted.
    init_weights: a checkpoint whose model weights initialise this task when a fit starts afresh
        (optimizer state and epoch are not taken over; ignored when resuming with ``ckpt_path``
        and outside ``fit``) — step 2 of the two-step strategy starts from step 1's weights.
    sensitivity_guard: on the first training batch of every fit, a model with a
        ``check_sensitivity(batch, map_features)`` method (:class:`causaltraj.CausalWrapper`)
        measures its response to each input group against its host's and warns about groups
        that vanished (one batch, no gradient, the random state untouched); at the end of the
        fit it measures the trained weights (the last epoch's) again on the same batch, held on the
        CPU meanwhile (``trained_sensitivity_report``), warns about the groups that are gone then
        (still, or newly) and says which of the warned ones training brought back. The start's
        check measures the weights the fit begins from: the untrained structure, unless the fit
        resumes or starts from ``init_weights``. ``False`` skips both.
    tde_calibration: for a ``CausalWrapper`` with ``combine="tde"`` and a counterfactual, choose α
        (and the reference Ȳ_c) on the validation data at the start of every validation epoch
        (:meth:`causaltraj.CausalWrapper.calibrate_tde`, α ∈ ``tde_alphas``, minADE over all modes;
        the random state is restored), so that the val metrics, the checkpoint selected on them and
        the α saved in it belong together; logged as ``val/tde_alpha``. Under DDP rank 0's choice
        (on its shard) is broadcast. ``False``: α stays as constructed.
    tde_alphas: the candidates.
    mode_score_refit_epochs, mode_score_refit_lr: > 0 marks a config whose mode-score head is refit
        on a trained host's frozen weights (:mod:`causaltraj.tasks.mode_score_refit`, run by
        ``causaltraj sweep --rescore-from HOST``): epochs and Adam learning rate of the refit. Such a
        config is not fitted itself (``fit`` raises); 0 (default): no refit.
    """

    def __init__(
        self,
        model: nn.Module,
        loss: TrajectoryLoss | None = None,
        eval_modes: Sequence[int] = (1, 5, 10),
        miss_threshold: float = 2.0,
        optimizer: OptimizerCallable = default_optimizer,
        lr_scheduler: LRSchedulerCallable | None = None,
        lr_monitor: str = "val/loss",
        init_weights: str | None = None,
        group_objective: nn.Module | None = None,
        sensitivity_guard: bool = True,
        tde_calibration: bool = True,
        tde_alphas: Sequence[float] = (0.0, 0.25, 0.5, 0.75, 1.0),
        mode_score_refit_epochs: int = 0,
        mode_score_refit_lr: float = 1e-3,
    ) -> None:
        super().__init__()
        # Under LightningCLI the hparams are the parsed config (class paths, plain values), which lets
        # `--ckpt_path` and load_from_checkpoint rebuild the whole model; built in Python, the nn.Module
        # and callable arguments are not hparams (their weights are in the state dict anyway).
        self.save_hyperparameters(
            ignore=[] if _built_by_cli() else ["model", "loss", "optimizer", "lr_scheduler", "group_objective"]
        )
        self.model = model
        self.eval_modes = list(eval_modes)
        self.miss_threshold = miss_threshold
        self.optimizer_factory = optimizer
        self.scheduler_factory, self.lr_monitor = lr_scheduler, lr_monitor
        self.loss_fn = loss if loss is not None else self.configure_losses()
        metrics = self.configure_metrics()
        self.val_metrics = metrics.clone(prefix="val/")
        self.test_metrics = metrics.clone(prefix="test/")
        self.init_weights = init_weights
        self.group_objective = group_objective
        self.sensitivity_guard = sensitivity_guard
        self.tde_calibration, self.tde_alphas = tde_calibration, [float(a) for a in tde_alphas]
        if mode_score_refit_epochs < 0 or mode_score_refit_lr <= 0:
            raise ValueError(
                "mode_score_refit_epochs must be >= 0 and mode_score_refit_lr > 0, got "
                f"{mode_score_refit_epochs} and {mode_score_refit_lr}"
            )
        self.mode_score_refit_epochs, self.mode_score_refit_lr = mode_score_refit_epochs, mode_score_refit_lr
        #: validation minADE of every α candidate at the last calibration, ``{α: m}``
        self.tde_scores: dict[float, float] | None = None
        self._guard_pending = False
        #: the guard's report at a fit's start, ``{group: {"host": m, "wrapped": m, "vanished": bool}}``
        self.sensitivity_report: dict[str, dict[str, float | bool]] | None = None
        #: the same measurement of the weights at the fit's end (the last epoch's, not the best)
        self.trained_sensitivity_report: dict[str, dict[str, float | bool]] | None = None
        self._guard_batch: SceneBatch | None = None
        # wall seconds of fitting before this process (restored from a resumed checkpoint) and the
        # clock of this process's fit: see fit_seconds
        self._fit_seconds_before, self._fit_clock = 0.0, None

    @property
    def fit_seconds(self) -> float:
        """Wall seconds spent fitting this model so far, over every process that trained it: a fit
        resumed from a checkpoint adds its own time to the time stored in that checkpoint (so a run
        interrupted and continued reports its whole training time, not the last part)."""
        running = 0.0 if self._fit_clock is None else time.perf_counter() - self._fit_clock
        return self._fit_seconds_before + running

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint[FIT_SECONDS_KEY] = self.fit_seconds

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        self._fit_seconds_before = float(checkpoint.get(FIT_SECONDS_KEY, 0.0))

    def on_fit_end(self) -> None:
        self._fit_seconds_before, self._fit_clock = self.fit_seconds, None

    def on_train_end(self) -> None:
        # here, not in on_fit_end: by then the strategy's teardown has moved the model off its device
        if self._guard_batch is not None:
            self._measure_trained_sensitivity()

    def _measure_trained_sensitivity(self) -> None:
        # the start's check measured the weights the fit began from; this one measures what training
        # made of the same groups, on the same batch, so the two reports are comparable row for row
        batch, self._guard_batch = self._guard_batch.to(self.device), None
        datamodule = getattr(self.trainer, "datamodule", None)
        map_features = getattr(datamodule, "map_features", None)
        with torch.random.fork_rng(devices=[self.device] if self.device.type == "cuda" else []):
            report = self.trained_sensitivity_report = self.model.check_sensitivity(batch, map_features, warn=False)
        start = self.sensitivity_report or {}
        gone = [name for name, r in report.items() if r["vanished"]]
        still = [name for name in gone if start.get(name, {}).get("vanished")]
        newly = [name for name in gone if name not in still]
        # brought back: warned about at the start, and the trained wrapped model moves by more than
        # the guard's 1 mm (a group the trained host stopped using as well is not "back")
        back = [name for name, r in start.items() if r["vanished"] and report[name]["wrapped"] > 1e-3]

        def describe(names: list[str]) -> str:
            return ", ".join(
                f"{name!r} (host {report[name]['host']:.3g} m, wrapped {report[name]['wrapped']:.3g} m)"
                for name in names
            )

        measured = "(mean displacement when the group is removed; the fit's last weights, the fit's first batch)"
        if gone:
            from causaltraj.plugins import VanishedInputWarning

            parts = [f"still does not respond to {describe(still)}"] if still else []
            parts += [f"no longer responds to {describe(newly)}"] if newly else []
            rank_zero_warn(
                f"after training, {type(self.model).__name__} "
                + "; it ".join(parts)
                + f", input groups its host uses {measured}",
                category=VanishedInputWarning,
            )
        if back:
            rank_zero_info(
                f"the input groups the guard warned about at the fit's start respond after training {measured}: "
                + describe(back)
            )

    def on_fit_start(self) -> None:
        if self.mode_score_refit_epochs:
            # the refit belongs to a trained host's weights; a fit here would train the host alone
            raise ValueError(
                f"this config refits the mode scores of a trained model (mode_score_refit_epochs="
                f"{self.mode_score_refit_epochs}): train its host config, then run `causaltraj sweep "
                "--rescore-from HOST` (or causaltraj.tasks.refit_mode_scores on the checkpoint)"
            )
        self._fit_clock = time.perf_counter()
        # only when a fit starts afresh: a resumed run (ckpt_path) already has its own weights, and
        # validate/test/predict never need the step-1 file
        if self.init_weights is not None and self.trainer.ckpt_path is None:
            self._load_weights(self.init_weights)
        self._guard_pending = self.sensitivity_guard and hasattr(self.model, "check_sensitivity")
        # a fit that raised never reached on_train_end: nothing of it carries over to this one
        self._guard_batch = self.sensitivity_report = self.trained_sensitivity_report = None

    def on_train_batch_start(self, batch: SceneBatch, batch_idx: int) -> None:
        # the guard runs on the batch the loader yields anyway: drawing one of its own would advance
        # the loader's random state and change the training run
        if not self._guard_pending:
            return
        self._guard_pending = False
        datamodule = getattr(self.trainer, "datamodule", None)
        map_features = getattr(datamodule, "map_features", None)
        with torch.random.fork_rng(devices=[batch.target_history.device] if batch.target_history.is_cuda else []):
            self.sensitivity_report = self.model.check_sensitivity(batch, map_features)
        self._guard_batch = batch.to("cpu")  # held until the fit's end: off the accelerator meanwhile

    def _load_weights(self, path: str) -> None:
        from causaltraj.io import load_task_weights

        # verified and weights-only: a shared step-1 checkpoint can never run code
        load_task_weights(self, path, "the init_weights checkpoint")

    # ---- hooks for per-dataset tasks
    def configure_losses(self) -> TrajectoryLoss:
        return TrajectoryLoss()

    def reported_modes(self) -> list[int]:
        """The ``eval_modes`` this task reports: those ≤ the model's ``num_modes`` (at least k = 1)."""
        k_max = getattr(self.model, "num_modes", None)
        return [k for k in self.eval_modes if k_max is None or k <= k_max] or [1]

    def configure_metrics(self) -> MetricCollection:
        ks = self.reported_modes()
        dropped = [k for k in self.eval_modes if k not in ks]
        if dropped:
            rank_zero_warn(
                f"eval_modes {dropped} exceed the model's num_modes={self.model.num_modes}: minADE, "
                f"minFDE and MR at k = {', '.join(map(str, dropped))} are not reported (reported: "
                f"k = {', '.join(map(str, ks))}); list only k ≤ {self.model.num_modes} in eval_modes to silence this."
            )
        metrics: dict[str, Metric] = {}
        for k in ks:
            metrics[f"minADE_{k}"] = MinADE(k=k)
            metrics[f"minFDE_{k}"] = MinFDE(k=k)
            metrics[f"MR_{k}"] = MissRate(k=k, threshold=self.miss_threshold)
        return MetricCollection(metrics, compute_groups=False)

    # ---- what is logged (checked by the CLI before training, so a wrong monitor fails at once)
    def logged_metric_names(self) -> set[str]:
        """Every ``val/…`` and ``test/…`` key this task logs at the end of an evaluation epoch."""
        names: set[str] = set()
        for stage, collection in (("val", self.val_metrics), ("test", self.test_metrics)):
            names.add(f"{stage}/loss")
            for key, metric in collection.items(keep_base=True):
                outputs = getattr(metric, "output_names", None)  # metrics that return a dict of values
                names.update(f"{stage}/{n}" for n in (outputs() if callable(outputs) else [key]))
        return names

    @property
    def default_monitor(self) -> tuple[str, str]:
        """(key, mode) a checkpoint monitors when a config sets no ``ModelCheckpoint``: minADE at the
        largest reported k (``val/minADE_6`` for a 6-mode model with eval_modes [1, 6])."""
        return f"val/minADE_{max(self.reported_modes())}", "min"

    def metric_notes(self) -> str:
        """Why an expected key may be missing (for the CLI's monitor error), or ``""``."""
        dropped = [k for k in self.eval_modes if k not in self.reported_modes()]
        if not dropped:
            return ""
        return (
            f" (the model has num_modes={self.model.num_modes}, so k = {', '.join(map(str, dropped))} of eval_modes "
            "is not reported)"
        )

    # ---- steps
    def forward(self, batch: SceneBatch) -> Prediction:
        return self.model(batch)

    def _metric_inputs(self, pred: Prediction, batch: SceneBatch) -> dict[str, Tensor]:
        return dict(
            traj=pred.trajectories,
            target=batch.future,
            mask=batch.future_mask,
            probs=pred.probs,
            agent_type=batch.agent_type,
        )

    def training_step(self, batch: SceneBatch, batch_idx: int) -> Tensor:
        pred = self(batch)
        weights = None if self.group_objective is None else self.group_objective(pred, batch)
        terms = self.loss_fn(pred, batch) if weights is None else self.loss_fn(pred, batch, sample_weights=weights)
        loss = terms["loss"]
        if not torch.isfinite(loss):
            raise NonFiniteLossError(
                f"non-finite training loss ({float(loss.detach())}) at global step {self.global_step}, epoch "
                f"{self.current_epoch}, batch {batch_idx}; components "
                f"{ {k: float(v.detach()) for k, v in terms.items()} }. Lower the learning rate or enable "
                "gradient clipping (trainer.gradient_clip_val)."
            )
        values = {k: (loss.detach() if k == "loss" else v) for k, v in terms.items()}
        # step values are this process's (a progress signal; syncing them would cost an all-reduce
        # per term and step); epoch values are batch-size-weighted means over all processes, synced
        # once at the end of the epoch (Lightning syncs `on_step=False` values only in `compute`)
        self.log_dict(
            {f"train/{k}_step": v for k, v in values.items() if k != "loss"},
            batch_size=batch.batch_size,
            on_step=True,
            on_epoch=False,
        )
        self.log(
            "train/loss_step", values["loss"], batch_size=batch.batch_size, on_step=True, on_epoch=False, prog_bar=True
        )
        self.log_dict(
            {f"train/{k}_epoch": v for k, v in values.items()},
            batch_size=batch.batch_size,
            on_step=False,
            on_epoch=True,
            sync_dist=True,
        )
        return loss

    def on_before_optimizer_step(self, optimizer: torch.optim.Optimizer) -> None:
        """Stop on a non-finite gradient before the optimizer turns it into NaN weights (the loss can
        be finite while a gradient overflows; clipping an infinite norm gives NaN), so that no later
        checkpoint holds NaN weights. One fused norm per step; parameter names only on failure."""
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        if not grads or bool(torch.isfinite(torch.nn.utils.get_total_norm(grads))):
            return
        bad = [n for n, p in self.named_parameters() if p.grad is not None and not bool(torch.isfinite(p.grad).all())]
        raise NonFiniteLossError(
            f"non-finite gradient at global step {self.global_step}, epoch {self.current_epoch} in "
            f"{len(bad)} parameter(s), e.g. {bad[:5]}; the optimizer step was not taken. Lower the learning "
            "rate or check the inputs of this batch."
        )

    def _eval_step(self, batch: SceneBatch, metrics: MetricCollection, stage: str) -> None:
        pred = self(batch)
        if batch.future is None:
            raise ValueError(f"{stage} batch has no ground-truth future; use `predict` for unlabelled data")
        metrics.update(**self._metric_inputs(pred, batch))
        self.log(f"{stage}/loss", self.loss_fn(pred, batch)["loss"], batch_size=batch.batch_size, sync_dist=True)

    def validation_step(self, batch: SceneBatch, batch_idx: int) -> None:
        self._eval_step(batch, self.val_metrics, "val")

    def test_step(self, batch: SceneBatch, batch_idx: int) -> None:
        self._eval_step(batch, self.test_metrics, "test")

    def _log_epoch(self, metrics: MetricCollection) -> None:
        values = metrics.compute()
        bad = [k for k, v in values.items() if not torch.isfinite(v).all()]
        if bad:
            raise RuntimeError(f"non-finite metric values {bad}: refusing to report them")
        self.log_dict(values, prog_bar=False)
        metrics.reset()

    def calibrates_tde(self) -> bool:
        """Whether validation calibrates α: calibration on, and the model a TDE wrapper with a
        counterfactual."""
        model = self.model
        return (
            self.tde_calibration
            and hasattr(model, "calibrate_tde")
            and getattr(model, "combine", None) == "tde"
            and getattr(model, "counterfactual", None) is not None
        )

    def on_validation_epoch_start(self) -> None:
        if self.trainer.sanity_checking or not self.calibrates_tde():
            return
        loaders = self.trainer.val_dataloaders
        loader = loaders[0] if isinstance(loaders, (list, tuple)) else loaders
        counts = self.trainer.num_val_batches  # what the loop will score (limit_val_batches, fast_dev_run)
        limit = counts[0] if isinstance(counts, (list, tuple)) and counts else None
        view = _OnDevice(
            _calibration_loader(loader), self.device, None if limit in (None, float("inf")) else int(limit)
        )
        scores = self.model.calibrate_tde(view, alphas=self.tde_alphas)
        if self.trainer.world_size > 1:  # every rank must predict with the same α and reference
            alpha, reference, scores = self.trainer.strategy.broadcast(
                (self.model.tde_alpha, self.model.reference_context.cpu(), scores), 0
            )
            self.model.tde_alpha, self.model.reference_context = alpha, reference.to(self.device)
        self.tde_scores = scores

    def on_validation_epoch_end(self) -> None:
        if self.tde_scores is not None and self.calibrates_tde():
            self.log("val/tde_alpha", float(self.model.tde_alpha), sync_dist=True)
        self._log_epoch(self.val_metrics)

    def on_test_epoch_end(self) -> None:
        self._log_epoch(self.test_metrics)

    def predict_step(self, batch: SceneBatch, batch_idx: int) -> dict[str, object]:
        pred = self(batch)
        return {
            "sample_ids": batch.sample_ids,
            "trajectories": pred.trajectories,
            "probs": pred.probs,
            "trajectories_global": batch.to_global(pred.trajectories),
        }

    def configure_optimizers(self):
        optimizer = self.optimizer_factory(self.parameters())
        if self.scheduler_factory is None:
            return optimizer
        scheduler = self.scheduler_factory(optimizer)
        config = {"scheduler": scheduler, "interval": "epoch"}
        if isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau):
            config["monitor"] = self.lr_monitor  # Lightning needs to know which logged value to pass
        return {"optimizer": optimizer, "lr_scheduler": config}


def _calibration_loader(loader: Iterable[SceneBatch]) -> Iterable[SceneBatch]:
    """A loader of the same batches as ``loader`` (same dataset, batch sampler — under DDP this rank's
    shard — and collate function) that shares no iterator with it: the validation loop has already
    started iterating ``loader`` when its epoch-start hook runs, and with persistent workers a second
    ``iter(loader)`` would reset the loop's own iterator. In-process (no workers)."""
    if not isinstance(loader, DataLoader) or loader.batch_sampler is None:
        return loader
    return DataLoader(loader.dataset, batch_sampler=loader.batch_sampler, collate_fn=loader.collate_fn, num_workers=0)


class _OnDevice:
    """A re-iterable view of ``loader`` whose batches are moved to ``device`` (each pass a new
    iteration of the loader, so nothing is held in memory between passes), at most ``limit`` of them.
    Batches are moved with ``SceneBatch.to``: the task's ``on_before/after_batch_transfer`` hooks and a
    precision plugin's input conversion are not applied."""

    def __init__(self, loader: Iterable[SceneBatch], device: torch.device, limit: int | None = None) -> None:
        self.loader, self.device, self.limit = loader, device, limit

    def __iter__(self) -> Iterator[SceneBatch]:
        for batch in itertools.islice(self.loader, self.limit):
            yield batch.to(self.device)
