"""The argument parser of the tool subcommands: no abbreviated options, and errors that put the
message first.

``argparse`` accepts any unambiguous prefix of an option (``--max-epoch`` for ``--max-epochs``)
and prints its usage block before the error; :class:`ToolParser` turns prefixes off and prints
``error: ...`` first, then one usage line and where the full help is. Plain Python, no torch.
"""

from __future__ import annotations

import argparse
import sys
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
