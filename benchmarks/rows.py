"""One row of a benchmark's results (``benchmarks.__main__`` prints and stores them)."""

from __future__ import annotations

from typing import Any


def row(
    command: str, name: str, value: float, unit: str, budget: str | None = None
) -> dict[str, Any]:
    """A measured figure: ``budget`` is the bar the issue sets (as text), ``command`` how to
    measure it again."""
    r: dict[str, Any] = {"name": name, "value": float(value), "unit": unit}
    if budget is not None:
        r["budget"] = budget
    r["command"] = command
    return r
