"""The argument parser of the tool subcommands: no abbreviated options, and errors that put the
message first.

``argparse`` accepts any unambiguous prefix of an option (``--max-epoch`` for ``--max-epochs``)
and prints its usage block before the error; :class:`ToolParser` turns prefixes off and prints
``error: ...`` first, then one usage line and where the full help is. Plain Python, no torch.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, NoReturn


class ToolParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` with ``allow_abbrev=False`` and message-first errors."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        usage = " ".join(self.format_usage().split())  # one line, however many options
        if len(usage) > 160:
            usage = usage[:157] + "..."
        sys.stderr.write(f"error: {message}\n{usage}\n(all options: {self.prog} --help)\n")
        self.exit(2)


def checkpoint_tool_parser(prog: str, description: str | None, what: str = "column") -> ToolParser:
    """The parser of a tool that reads trained models: :func:`add_checkpoint_arguments` added, the
    module docstring (``description``) shown as written."""
    parser = ToolParser(prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_checkpoint_arguments(parser, what)
    return parser


def add_checkpoint_arguments(parser: argparse.ArgumentParser, what: str = "column") -> None:
    """``--config`` / ``--ckpt`` (repeated, one checkpoint per config, same order) and ``--name``
    (one per config; default the config's stem): the models a checkpoint-reading tool compares."""
    parser.add_argument("--config", action="append", required=True, help="a model's config (repeat per model)")
    parser.add_argument("--ckpt", action="append", required=True, help="its checkpoint (one per --config, same order)")
    parser.add_argument("--name", action="append", default=None, help=f"{what} names (default: config stems)")


def checkpoint_models(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list[tuple[str, str, str]]:
    """(name, config, checkpoint) of :func:`add_checkpoint_arguments`' options, checked: as many
    checkpoints and names as configs, and every checkpoint a file (else ``parser.error``)."""
    if len(args.ckpt) != len(args.config):
        parser.error(f"{len(args.config)} --config but {len(args.ckpt)} --ckpt: give one checkpoint per config")
    names = args.name or [Path(c).stem for c in args.config]
    if len(names) != len(args.config):
        parser.error("give one --name per --config")
    for ckpt in args.ckpt:
        if not Path(ckpt).is_file():
            parser.error(f"--ckpt {ckpt}: no such file")
    return list(zip(names, args.config, args.ckpt))
