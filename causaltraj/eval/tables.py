"""Result tables of the evaluation commands: markdown text and CSV files, written atomically.

Every writer goes through :func:`causaltraj.io.atomic_write_bytes` (an fsynced temporary file in the
target folder, then :func:`os.replace`), so a table on disk is either the previous one or the
complete new one, never half-written.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

from causaltraj.io_files import atomic_write_bytes


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` (parents created) through an fsynced temporary file and a rename."""
    return atomic_write_bytes(path, text.encode())


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    """A CSV with one header line; ``None`` cells are written empty."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(header)
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"{path}: row {list(row)} has {len(row)} cells, header has {len(header)}")
        writer.writerow(["" if v is None else v for v in row])
    return atomic_write_text(path, buffer.getvalue())


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A GitHub markdown table (no trailing newline); cells are converted with ``str``."""
    lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c).replace("|", "\\|") for c in row) + " |" for row in rows]
    return "\n".join(lines)


def fmt(value: float | None, digits: int = 3) -> str:
    """A number with ``digits`` decimals, or an em dash for a missing value."""
    return "—" if value is None else f"{value:.{digits}f}"
