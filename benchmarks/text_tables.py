"""The one text-table formatter of the benchmarks: dict rows as right-aligned columns (named so as not to shadow
PyTables' `tables`, since the benchmarks import each other by bare module name)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any


def format_table(rows: Sequence[dict[str, Any]], title: str = "") -> str:
    """An aligned text table of dict rows (floats with 4 significant digits, NaN as '-'); the columns are the
    keys in the order they first appear, a missing cell is blank.

    >>> print(format_table([{"a": 1, "b": 0.123456}, {"a": 22, "b": float("nan")}]), end="")
     a       b
     1  0.1235
    22       -
    >>> print(format_table([], "Peers"), end="")
    Peers
      (none)
    """
    if not rows:
        return f"{title}\n  (none)\n" if title else ""
    keys = list(dict.fromkeys(k for r in rows for k in r))

    def cell(v: Any) -> str:
        if isinstance(v, float):
            return "-" if math.isnan(v) else f"{v:.4g}" if abs(v) < 1e5 else f"{v:.0f}"
        return str(v)

    cells = [[cell(r.get(k, "")) for k in keys] for r in rows]
    widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
    lines = [title] if title else []
    lines.append("  ".join(k.rjust(w) for k, w in zip(keys, widths)))
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in cells]
    return "\n".join(lines) + "\n"
