"""What the report's bootstrap statistics cost, ours against the library calls they replace.

    python benchmarks/report_stats.py [--calls 300] [--runs 10 --tasks 6 --steps 61]

A report's intervals resample the runs thousands of times and call an aggregate on each
resample: the IQM (``scipy.stats.trim_mean``), P(improvement) (``rliable``'s metric, a
Mann-Whitney test per task) and the smoothed curves of the sample-efficiency ratio (a loop with
a mean per window). Ours give the same numbers bit for bit (``tests/test_report.py``); this
prints the time of one call of each, before and now, on random scores of the given shape, in
this process (CPU time).
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from snapshotrl.report import stats


def per_call(function, calls: int) -> float:
    function()  # imports and caches out of the timing
    start = time.process_time()
    for _ in range(calls):
        function()
    return (time.process_time() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--runs", type=int, default=10, help="seeds a side")
    parser.add_argument("--tasks", type=int, default=6, help="envs")
    parser.add_argument("--steps", type=int, default=61, help="evaluations of a curve")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=FutureWarning)
    from rliable import metrics
    from scipy.stats import trim_mean

    rng = np.random.default_rng(0)
    curves = rng.normal(size=(args.runs * args.tasks, args.steps))
    x, y = rng.normal(size=(args.runs, args.tasks)), rng.normal(size=(args.runs, args.tasks))
    curve = curves[0]
    rows = [
        (
            f"IQM of {args.runs * args.tasks} curves x {args.steps} steps",
            lambda: trim_mean(curves, 0.25, axis=0),
            lambda: stats.iqm(curves, axis=0),
        ),
        (
            f"P(improvement), {args.runs} runs a side x {args.tasks} envs",
            lambda: metrics.probability_of_improvement(x, y),
            lambda: stats._improvement(x, y),
        ),
        (
            f"smoothed curve of {args.steps} steps (window {stats.SMOOTH})",
            lambda: np.array(
                [curve[max(0, i - stats.SMOOTH + 1) : i + 1].mean() for i in range(len(curve))]
            ),
            lambda: stats.smooth(curve),
        ),
    ]
    print(f"{'statistic':<48} {'before':>10} {'ours':>10} {'speed-up':>9}")
    for name, theirs, ours in rows:
        a, b = per_call(theirs, args.calls), per_call(ours, args.calls)
        print(f"{name:<48} {a * 1e6:>8.0f}us {b * 1e6:>8.0f}us {a / b:>8.1f}x")


if __name__ == "__main__":
    main()
