"""The ``causaltraj`` console script.

``causaltraj fit|validate|test|predict --config FILE`` is Lightning's own ``LightningCLI`` (subclass
mode for model and data, so any task/predictor/datamodule is selected by ``class_path`` in YAML),
built in :mod:`causaltraj.trainer_cli`. Tool subcommands are entries of :data:`TOOLS`, dispatched
*before* anything heavy is imported, so adding one never touches the Lightning wiring: map a name to
``"module:function"``, where the function takes the remaining argv and returns an exit code, and
give it a line in :data:`TOOL_HELP`.

This module imports neither torch nor Lightning: ``causaltraj --help`` and every tool's ``--help``
start in a fraction of a second; Lightning is imported when a Lightning subcommand runs.

A config is code (every ``class_path`` is imported and run); ``--safe-config`` anywhere on the command
line restricts it to the project's own stack (:mod:`causaltraj.config_trust`).
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Sequence
from typing import Any

from causaltraj import runs
from causaltraj.errors import UserError

#: tool subcommands: name → "module:function(argv) -> int"
TOOLS: dict[str, str] = {
    "bench-data": "causaltraj.eval.data_throughput:main",
    "bench-startup": "causaltraj.eval.startup:main",
    "compare": "causaltraj.eval.compare:main",
    "curves": "causaltraj.eval.learning_curves:main",
    "bench": "causaltraj.eval.bench:main",
    "data": "causaltraj.data.check:main",
    "preprocess": "causaltraj.data.preprocess:main",
    "domain-stats": "causaltraj.eval.domain_statistics:main",
    "eval": "causaltraj.eval.runner:main",
    "viz": "causaltraj.viz_cli:main",
    "export": "causaltraj.eval.export:main",
    "memory": "causaltraj.eval.memory:main",
    "sweep": "causaltraj.eval.sweep:main",
    "testbed": "causaltraj.eval.testbed:main",
    "zoo": "causaltraj.eval.zoo_table:main",
}
#: one line per tool for ``causaltraj --help`` (kept here so that the help imports no tool module)
TOOL_HELP: dict[str, str] = {
    "bench": "latency, throughput and size of a config's model against the GRU baseline",
    "bench-data": "samples/s of scene generation, loading, collation and perturbations",
    "bench-startup": "start-up time of causaltraj --help and every tool's --help, against `python -c pass`",
    "compare": "train several configs with one seed and budget, test on splits, write compare.md/.csv",
    "curves": "validation learning curves of a sweep folder: best within k epochs, last-10 gain, runs at the cap",
    "data": "data check DATASET FOLDER: say what a dataset folder lacks (docs/data/<dataset>.md)",
    "domain-stats": "per-domain statistics of a dataset and KS tests between domains",
    "eval": "robustness | generalisation | ablation | efficiency: the paper's protocols",
    "export": "ONNX / TorchScript export of a checkpoint, checked against PyTorch",
    "memory": "peak memory of a training and an inference step",
    "preprocess": "turn a dataset's raw files into a cache (--dataset ngsim|highd|mocad|nuscenes)",
    "sweep": "train and test configs over seeds and one data axis, resumably; mean ± std tables",
    "testbed": "run | report: the causal testbed (planted shortcuts, per-group regret, interventions)",
    "viz": "plot scenes with a checkpoint's predicted modes",
    "zoo": "the model-zoo table of a sweep folder: metrics ± std, params, epochs, fit time, plug-in pairs",
}
#: Lightning's subcommands
LIGHTNING_SUBCOMMANDS = ("fit", "validate", "test", "predict")
#: ``--ckpt_path`` values that name no file
_SPECIAL_CKPT = ("last", "best", "hpc")
DESCRIPTION = "causaltraj: trajectory prediction with plug-in causal modules."


class CliError(UserError, ValueError):
    """A command line that cannot run (caught before anything is imported or generated)."""


def __getattr__(name: str) -> Any:
    # the Lightning classes live in causaltraj.trainer_cli; importable from here as before, lazily
    if name in ("CausalTrajCLI", "SaveConfigToRunDir", "CausalTrajArgumentParser"):
        return getattr(importlib.import_module("causaltraj.trainer_cli"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def help_text() -> str:
    """The top-level ``causaltraj --help``."""
    lines = [
        "usage: causaltraj SUBCOMMAND [options]     (causaltraj SUBCOMMAND --help: its options)",
        "",
        DESCRIPTION,
        "",
        "Lightning subcommands (each run writes into its own folder, runs/<dataset>/<model>/version_N):",
        "  fit        train:  causaltraj fit --config configs/synthetic/gru.yaml [--run_name NAME]",
        "  validate   evaluate on the validation split",
        "  test       evaluate on the test split: causaltraj test --ckpt_path runs/synthetic/gru/best.ckpt",
        "  predict    write predictions (submission writers in the config)",
        "",
        "Tools:",
    ]
    width = max(map(len, TOOLS))
    lines += [f"  {name:<{width}}  {TOOL_HELP.get(name, '')}" for name in sorted(TOOLS)]
    return "\n".join(lines)


def _option_value(args: Sequence[str], name: str) -> str | None:
    """The value of ``name VALUE`` or ``name=VALUE`` in ``args`` (the last one given), else ``None``."""
    value = None
    for i, arg in enumerate(args):
        if arg.startswith(name + "="):
            value = arg.split("=", 1)[1]
        elif arg == name and i + 1 < len(args):
            value = args[i + 1]
    return value


def _has_option(args: Sequence[str], *names: str) -> bool:
    """Whether one of the options ``names`` is given (``NAME VALUE`` or ``NAME=VALUE``)."""
    return any(a == n or a.startswith(n + "=") for a in args for n in names)


def _check_ckpt_path(args: Sequence[str]) -> None:
    """Report a missing ``--ckpt_path`` file now, before any data is generated or read, and name a
    truncated one before LightningCLI's own ``torch.load`` fails with PyTorch's anonymous "failed
    finding central directory" (a checkpoint is a zip archive)."""
    value = _option_value(args, "--ckpt_path")
    if value is None or value in _SPECIAL_CKPT or value.startswith("registry") or value == "null":
        return
    if not os.path.isfile(value):
        raise CliError(f"--ckpt_path {value}: no such checkpoint file")


def _verify_ckpt_path(args: Sequence[str]) -> None:
    """Verify and load a ``--ckpt_path`` file weights-only before LightningCLI's own ``torch.load``
    of it: a damaged or code-carrying checkpoint is refused with an error naming it
    (:func:`causaltraj.io.load_checkpoint`), not with PyTorch's anonymous messages."""
    value = _option_value(args, "--ckpt_path")
    if value is None or not os.path.isfile(value):
        return
    from causaltraj.io import load_checkpoint

    load_checkpoint(value, what="the --ckpt_path checkpoint")


def _add_stored_config(args: list[str]) -> list[str]:
    """Without ``--config`` (nor ``--model``/``--data``), use the ``config.yaml`` of the run that
    ``--ckpt_path`` belongs to, inserted first so that every option on the command line still
    overrides it."""
    if _has_option(args[1:], "-c", "--config"):
        return args
    ckpt = _option_value(args, "--ckpt_path")
    if ckpt is None or ckpt in _SPECIAL_CKPT:
        if _has_option(args[1:], "--model") and _has_option(args[1:], "--data"):
            return args  # classes chosen on the command line alone
        raise CliError(
            f"{args[0]} needs --config FILE (for validate/test/predict, --ckpt_path of a run's "
            "checkpoint is enough: its run's config.yaml is used)"
        )
    run = runs.run_of_checkpoint(ckpt)
    if run is None:
        real = os.path.realpath(ckpt)
        raise CliError(
            f"no --config given, and no {runs.CONFIG_FILE} beside {ckpt} (looked in "
            f"{os.path.dirname(real)} and its parent): pass --config FILE"
        )
    return [args[0], "--config", str(run / runs.CONFIG_FILE), *args[1:]]


def _run_tool(name: str, argv: list[str]) -> int:
    module, func = TOOLS[name].split(":")
    return int(getattr(importlib.import_module(module), func)(argv) or 0)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if "--safe-config" in args:  # checked before anything a config names is imported (config_trust)
        from causaltraj.config_trust import run_safely

        return run_safely(main, args)
    # a user's own module (class_path: my_predictor.MyModel) in the directory causaltraj runs from is
    # importable, as under `python -m`; appended, so it never shadows an installed package
    if os.getcwd() not in sys.path:
        sys.path.append(os.getcwd())
    if not args or args[0] in ("-h", "--help"):
        print(help_text())
        return 0 if args else 2
    if args[0] not in TOOLS and args[0] not in LIGHTNING_SUBCOMMANDS and not args[0].startswith("-"):
        sys.stderr.write(
            f"error: unknown subcommand {args[0]!r}; one of {', '.join(LIGHTNING_SUBCOMMANDS)}, "
            f"{', '.join(sorted(TOOLS))}\nusage: causaltraj SUBCOMMAND [options]   (causaltraj --help)\n"
        )
        return 2
    try:
        if args[0] in TOOLS:
            return _run_tool(args[0], args[1:])
        if args[0] in LIGHTNING_SUBCOMMANDS and not _has_option(args[1:], "-h", "--help"):
            given = list(args)
            _check_ckpt_path(args)
            args = _add_stored_config(args)
            _verify_ckpt_path(args)
            if argv is None and args != given:
                # LightningCLI (and Lightning's DDP launcher, which re-runs sys.argv) read sys.argv
                sys.argv[1:] = args
        from causaltraj.trainer_cli import run

        return run(None if argv is None else args, DESCRIPTION)
    except UserError as err:
        sys.stderr.write(f"error: {err}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
