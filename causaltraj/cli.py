"""The ``causaltraj`` console script.

``causaltraj fit|validate|test|predict --config FILE`` is Lightning's own ``LightningCLI`` (subclass
mode for model and data, so any task/predictor/datamodule is selected by ``class_path`` in YAML).
Tool subcommands (``bench-data``, ``compare``, ``bench``, ``preprocess``, ``domain-stats``, ``eval``, ``viz``,
``export``, ``memory``, ``sweep``) are entries of :data:`TOOLS`, dispatched *before* LightningCLI is built, so
adding one never touches the Lightning wiring: map a name to ``"module:function"``, where the
function takes the remaining argv and returns an exit code.

A config is code (every ``class_path`` is imported and run); ``--safe-config`` anywhere on the command
line restricts it to the project's own stack (:mod:`causaltraj.config_trust`).
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
from collections.abc import Sequence
from typing import Any

from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch import LightningModule, Trainer
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.cli import LightningCLI, SaveConfigCallback
from lightning.pytorch.utilities import rank_zero_info

from causaltraj.data.datamodule import TrajectoryDataModule
from causaltraj.io import AtomicCheckpointIO, RNGStateCheckpoint
from causaltraj.tasks.trajectory import TrajectoryTask

#: tool subcommands: name → "module:function(argv) -> int"
TOOLS: dict[str, str] = {
    "bench-data": "causaltraj.eval.data_throughput:main",
    "compare": "causaltraj.eval.compare:main",
    "bench": "causaltraj.eval.bench:main",
    "preprocess": "causaltraj.data.preprocess:main",
    "domain-stats": "causaltraj.eval.domain_statistics:main",
    "eval": "causaltraj.eval.runner:main",
    "viz": "causaltraj.viz:main",
    "export": "causaltraj.eval.export:main",
    "memory": "causaltraj.eval.memory:main",
    "sweep": "causaltraj.eval.sweep:main",
    "testbed": "causaltraj.eval.testbed:main",
}


class SaveConfigBesideCheckpoints(SaveConfigCallback):
    """Saves the resolved config to the log dir (Lightning's behaviour) and beside every
    ``ModelCheckpoint``'s files, written to a temporary file and renamed so it is never half-written."""

    def save_config(self, trainer: Trainer, pl_module: LightningModule, stage: str) -> None:
        if not trainer.is_global_zero:
            return
        for cb in trainer.checkpoint_callbacks:
            if isinstance(cb, ModelCheckpoint) and cb.dirpath:
                os.makedirs(cb.dirpath, exist_ok=True)
                fd, tmp = tempfile.mkstemp(dir=cb.dirpath, suffix=".yaml.tmp")
                os.close(fd)
                self.parser.save(self.config, tmp, skip_none=False, overwrite=True, multifile=False)
                os.replace(tmp, os.path.join(cb.dirpath, self.config_filename))


class CausalTrajCLI(LightningCLI):
    """LightningCLI that makes every run resumable and safe to interrupt, and, after ``fit``,
    re-validates the best checkpoint and prints its metrics table.

    Every trainer gets :class:`~causaltraj.io.AtomicCheckpointIO` (unless a config sets its own
    checkpoint IO plugin: checkpoints are written to a temporary file and renamed, and a truncated
    one is reported by name) and :class:`~causaltraj.io.RNGStateCheckpoint` (the global random
    states travel in each checkpoint, so ``--ckpt_path last`` continues a killed run exactly).
    """

    def instantiate_trainer(self, **kwargs: Any) -> Trainer:
        trainer = super().instantiate_trainer(**kwargs)
        if type(trainer.strategy.checkpoint_io) is TorchCheckpointIO:
            trainer.strategy.checkpoint_io = AtomicCheckpointIO()
        if not any(isinstance(cb, RNGStateCheckpoint) for cb in trainer.callbacks):
            trainer.callbacks.insert(0, RNGStateCheckpoint())
        return trainer

    def after_fit(self) -> None:
        cb = self.trainer.checkpoint_callback
        if self.trainer.fast_dev_run or not isinstance(cb, ModelCheckpoint) or not cb.best_model_path:
            return
        if cb.dirpath and os.path.dirname(os.path.realpath(cb.best_model_path)) != os.path.realpath(cb.dirpath):
            # resumed from another folder's checkpoint without saving one here: Lightning kept that
            # run's best_model_path, which is not this run's result
            rank_zero_info(f"no final table: this run saved no best checkpoint in {cb.dirpath} (the best so far, "
                           f"{cb.best_model_path}, belongs to the run it resumed from)")
            return
        rank_zero_info(f"best checkpoint: {cb.best_model_path}")
        self.trainer.validate(self.model, datamodule=self.datamodule, ckpt_path=cb.best_model_path)


def _run_tool(name: str, argv: list[str]) -> int:
    module, func = TOOLS[name].split(":")
    return int(getattr(importlib.import_module(module), func)(argv) or 0)


def _check_ckpt_path(args: list[str]) -> None:
    """Verify and safely load a ``--ckpt_path`` file before LightningCLI's own ``torch.load`` of it, so
    that a damaged or code-carrying checkpoint is refused with an error naming it
    (:func:`causaltraj.io.load_checkpoint`), not with PyTorch's anonymous messages."""
    from causaltraj.io import load_checkpoint

    for i, arg in enumerate(args):
        value = arg.split("=", 1)[1] if arg.startswith("--ckpt_path=") else (
            args[i + 1] if arg == "--ckpt_path" and i + 1 < len(args) else None)
        if value and os.path.isfile(value):
            load_checkpoint(value, what="the --ckpt_path checkpoint")


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--safe-config" in args:  # checked before anything a config names is imported (config_trust)
        from causaltraj.config_trust import run_safely

        return run_safely(main, args)
    if args and args[0] in TOOLS:
        return _run_tool(args[0], args[1:])
    _check_ckpt_path(args)
    if argv is None:
        args = None  # let LightningCLI read sys.argv itself
    CausalTrajCLI(
        TrajectoryTask,
        TrajectoryDataModule,
        subclass_mode_model=True,
        subclass_mode_data=True,
        save_config_callback=SaveConfigBesideCheckpoints,
        save_config_kwargs={"overwrite": True},
        args=args,
        auto_configure_optimizers=False,
        parser_kwargs={"description": "causaltraj: trajectory prediction with plug-in causal modules. "
                                      f"Tool subcommands: {', '.join(sorted(TOOLS))}."},
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
