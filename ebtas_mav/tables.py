"""Plain-text tables: pure formatting shared by the command line and the library (reports, benchmarks).

Library code never imports the command line (DESIGN.md, "Conventions"), so the formatter lives here and
``ebtas_mav.cli.common`` re-exports it.
"""
from __future__ import annotations

import sys
from typing import Any, Sequence, TextIO


def format_cell(v: Any) -> str:
    """One cell: floats with two decimals (tiny non-zero values in ``%g``), everything else ``str``."""
    if isinstance(v, float):
        return f"{v:.6g}" if abs(v) < 1e-3 and v != 0 else f"{v:,.2f}".replace(",", "")
    return str(v)


def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain aligned text table, a dashed rule under the header; columns whose every value is a number are
    right-aligned, the others left-aligned; trailing blanks stripped."""
    cells = [[str(h) for h in headers]] + [[format_cell(v) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    numeric = [all(isinstance(row[i], (int, float)) for row in rows) if rows else False for i in range(len(headers))]
    lines = []
    for n, row in enumerate(cells):
        lines.append("  ".join(c.rjust(w) if numeric[i] else c.ljust(w)
                               for i, (c, w) in enumerate(zip(row, widths))).rstrip())
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"


def print_table(headers: Sequence[str], rows: Sequence[Sequence[Any]], out: TextIO | None = None) -> None:
    """Write :func:`format_table` to ``out`` (default stdout)."""
    (out or sys.stdout).write(format_table(headers, rows))
