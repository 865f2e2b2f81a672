#!/usr/bin/env python3
"""Summarise a criterion run as Markdown: the median of every benchmark and
its throughput, read from target/criterion/**/new/{benchmark,estimates}.json.

Run the benchmarks first (one run, same machine state), e.g.

    cargo bench -p magcal-core -p magcal-cli -- --warm-up-time 1 --measurement-time 3
    python3 scripts/bench-report.py > docs/bench-report.md

Standard library only.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Dict, List, Tuple


def fmt_time(s: float) -> str:
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s / 1e-9:.3g} ns"


def fmt_rate(per_s: float, unit: str) -> str:
    for prefix, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if per_s >= scale:
            return f"{per_s / scale:.3g} {prefix}{unit}/s"
    return f"{per_s:.3g} {unit}/s"


def main() -> int:
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("target/criterion")
    groups: Dict[str, List[Tuple[str, str, str, str]]] = {}
    for bench in sorted(root.glob("**/new/benchmark.json")):
        meta = json.loads(bench.read_text())
        est = json.loads((bench.parent / "estimates.json").read_text())
        med = est["median"]["point_estimate"] * 1e-9
        lo = est["median"]["confidence_interval"]["lower_bound"] * 1e-9
        hi = est["median"]["confidence_interval"]["upper_bound"] * 1e-9
        rate = ""
        tp = meta.get("throughput") or {}
        if tp.get("Elements", 0) > 1:
            rate = fmt_rate(tp["Elements"] / med, " samples").replace("  ", " ")
        elif "Bytes" in tp:
            rate = fmt_rate(tp["Bytes"] / med, "B")
        name = meta["function_id"] or ""
        if meta.get("value_str"):
            name = f"{name} {meta['value_str']}".strip()
        groups.setdefault(meta["group_id"], []).append(
            (name, fmt_time(med), f"{fmt_time(lo)} – {fmt_time(hi)}", rate)
        )
    print("| group | benchmark | median | 95 % CI of the median | throughput |")
    print("| --- | --- | --- | --- | --- |")
    for g in sorted(groups):
        for name, med, ci, rate in groups[g]:
            print(f"| {g} | {name} | {med} | {ci} | {rate} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
