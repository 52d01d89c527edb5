"""Run every benchmark (``benchmarks/bench_*.py``) and write BENCHMARKS.md.

Each module exposes ``run() -> list[Row]``; a Row is a dict with ``name``, ``value``, ``unit``,
optional ``budget`` (the figure the issue sets, as text) and ``command`` (how to reproduce).
``python -m benchmarks [NAME ...]`` runs the named modules only (and merges into the file).
"""

from __future__ import annotations

import datetime as _dt
import importlib
import json
import os
import platform
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
OUT = HERE.parent / "BENCHMARKS.md"
STORE = HERE / "results.json"


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = ""
    try:
        kb = int(Path("/proc/meminfo").read_text().split()[1])
        mem = f", {kb / 2**20:.0f} GiB"
    except (OSError, ValueError, IndexError):
        pass
    return f"{cpu}, {os.cpu_count()} cores{mem}, Python {platform.python_version()}"


def main(argv: list[str]) -> int:
    names = argv or sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    store: dict[str, Any] = json.loads(STORE.read_text()) if STORE.exists() else {}
    for name in names:
        mod = importlib.import_module(f"benchmarks.bench_{name}")
        print(f"== {name}", flush=True)
        rows = mod.run()
        for r in rows:
            print(f"   {r['name']}: {r['value']:.4g} {r['unit']}  (budget {r.get('budget', '-')})")
        store[name] = {
            "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "machine": machine(),
            "rows": rows,
        }
    STORE.write_text(json.dumps(store, indent=1))
    lines = ["# Benchmarks", "", "Written by `python -m benchmarks` (`make bench`).", ""]
    for name in sorted(store):
        entry = store[name]
        lines += [f"## {name}", "", f"{entry['date']} on {entry['machine']}", ""]
        lines += ["| measure | value | budget | command |", "|---|---|---|---|"]
        for r in entry["rows"]:
            lines.append(
                f"| {r['name']} | {r['value']:.4g} {r['unit']} | {r.get('budget', '')} "
                f"| `{r.get('command', f'python -m benchmarks {name}')}` |"
            )
        lines.append("")
    OUT.write_text("\n".join(lines))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
