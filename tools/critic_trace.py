"""Print how a run's critic moved: its TensorBoard scalars, averaged over each tenth of the run.

A TD3 or SAC run whose critic diverges shows it here before its evaluations fall (its loss
rising tenfold and more, its Q values falling away), as Humanoid-v4's TD3 teacher did at a
learning rate of 3e-4 (results/teachers/README.md).

    python tools/critic_trace.py results/teachers/td3/Humanoid-v4-seed1-part3/tb --from 30000

needs the `train` extra (tensorboard).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

TAGS = ("losses/qf_loss", "losses/qf1_values")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tb", type=Path, help="a run's tb/ directory")
    parser.add_argument("--tag", nargs="+", default=list(TAGS), help=f"default: {' '.join(TAGS)}")
    parser.add_argument("--from", dest="start", type=int, default=0, help="first step (default 0)")
    parser.add_argument("--parts", type=int, default=10, help="how many parts (default 10)")
    args = parser.parse_args(argv)
    if not args.tb.is_dir():
        parser.error(f"{args.tb}: no such directory")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(args.tb), size_guidance={"scalars": 0})
    events.Reload()
    known = events.Tags()["scalars"]
    for tag in args.tag:
        if tag not in known:
            print(f"{tag}: not in {args.tb} (it has {', '.join(sorted(known)) or 'none'})")
            continue
        points = [e for e in events.Scalars(tag) if e.step >= args.start]
        if not points:
            print(f"{tag}: nothing logged from step {args.start:,}")
            continue
        values = [p.value for p in points]
        n, k = len(points), min(args.parts, len(points))  # every point in a part, none left over
        parts = [points[n * i // k : n * (i + 1) // k] for i in range(k)]
        means = " ".join(
            f"{part[0].step // 1000}k:{sum(p.value for p in part) / len(part):.0f}"
            for part in parts
        )
        print(
            f"{tag}: {len(values)} points from {points[0].step:,} to {points[-1].step:,}, "
            f"min {min(values):.0f}, max {max(values):.0f}; means from each part's first step: "
            f"{means}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
