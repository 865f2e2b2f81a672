#!/usr/bin/env python3
"""Times every method of ``magcal.calibrate`` on 10^6 samples from Python.

Issue 16 item 3, "arrays at the speed of logs": with the default options,
the default method on 10^6 samples within 0.3 s and every method within
1 s on a 2-core machine. The samples are ``magcal.simulate(seed=1,
samples_per_turn=333333)`` (the paper's three turns, with accelerometer,
gyro, time and turn labels); ``magcal.calibrate`` condenses them into block
means (``magcal_core::condense``, docs/performance.md) before the method
runs, and this script prints the block size it used.

For each method: one warm-up call, then ``--repeat`` (default 5) timed
calls; the median and the minimum of the process CPU time
(``time.process_time``: all threads, the figure to read on a loaded
machine) and of the wall time (``time.perf_counter``) go into a markdown
table on stdout, with the heading error against the simulation's truth
(level turn, degrees) so a faster method can be seen to be as right.

Run by hand (it is not a test), with this repository's package installed::

    VENV=$PWD/target/venv bash scripts/test-python.sh   # or: pip install .
    target/venv/bin/python scripts/bench_arrays.py [--samples N] [--repeat K] [METHOD ...]
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import platform
import statistics
import sys
import time

import magcal

METHODS = ["auto", "paper", "full", "mle", "accel", "sphere", "diag", "sym"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("methods", nargs="*", default=METHODS, help="methods to time (default: all)")
    ap.add_argument("--samples", type=int, default=1_000_000, help="samples in all (default 10^6)")
    ap.add_argument("--repeat", type=int, default=5, help="timed calls per method (default 5)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    per_turn = args.samples // 3
    sim = magcal.simulate(seed=args.seed, samples_per_turn=per_turn)
    truth = sim.truth
    kw = dict(accel=sim.accel, gyro=sim.gyro, time=sim.time, turns=sim.turns)

    print(
        f"magcal {magcal.__version__}, Python {platform.python_version()}, "
        f"{os.cpu_count()} CPUs, load average {', '.join(f'{v:.1f}' for v in os.getloadavg())}; "
        f"{len(sim)} samples (seed {args.seed}), median of {args.repeat} after one warm-up"
    )
    print()
    print("| method | ran as | samples per block | CPU median s | CPU min s | wall median s | wall min s | heading error vs truth, deg |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    worst = 0.0
    for m in args.methods:
        try:
            cal = magcal.calibrate(sim.mag, method=m, **kw)
        except magcal.MagcalError as e:  # a refusal is a row, not a crash
            print(f"| `{m}` | refused: {e} | | | | | | |")
            continue
        cpu, wall = [], []
        gc.disable()
        try:
            for _ in range(args.repeat):
                c0, w0 = time.process_time(), time.perf_counter()
                cal = magcal.calibrate(sim.mag, method=m, **kw)
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
        finally:
            gc.enable()
        doc = cal.to_json()
        block = ""
        red = json.loads(doc).get("reduction")
        if red:
            block = str(red.get("block", ""))
        try:
            err = f"{truth.heading_error_deg(cal.offset, cal.matrix):.4f}"
        except Exception:  # noqa: BLE001 - a figure, not the point
            err = "—"
        worst = max(worst, statistics.median(cpu))
        print(
            f"| `{m}` | `{cal.method}` | {block or '—'} | {statistics.median(cpu):.3f} | {min(cpu):.3f} "
            f"| {statistics.median(wall):.3f} | {min(wall):.3f} | {err} |"
        )
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
