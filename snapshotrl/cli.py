"""The ``snapshotrl`` command."""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from . import __version__


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="snapshotrl",
        description="Students that learn faster by starting episodes from exact snapshots of "
        "a teacher's states (SnapshotRL / S3RL).",
    )
    parser.add_argument("--version", action="version", version=f"snapshotrl {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")

    demo = commands.add_parser(
        "demo",
        help="collect a snapshot dataset with a scripted policy and check restores are exact",
        description="Collect snapshots of a scripted policy's episodes, save and reload them, "
        "replay the policy from every snapshot and check it retraces the dataset bit for bit.",
    )
    demo.add_argument("--env", default="Hopper-v4", help="env id (default: %(default)s)")
    demo.add_argument("--episodes", type=_positive, default=10, help="default: %(default)s")
    demo.add_argument("--every", type=_positive, default=10, help="steps between snapshots (default: %(default)s)")
    demo.add_argument("--seed", type=int, default=0, help="default: %(default)s")
    demo.add_argument("--out", default="snapshots.npz", help="dataset file to write (default: %(default)s)")

    inspect = commands.add_parser("inspect", help="print what a snapshot dataset file holds")
    inspect.add_argument("path", help="a dataset written by SnapshotDataset.save")
    return parser


def _inspect(path: str) -> None:
    import numpy as np

    from .dataset import SnapshotDataset

    ds = SnapshotDataset.load(path)
    meta, fp = ds.metadata, ds.fingerprint
    print(f"{path}: {ds!r}")
    print(f"  env: {fp.env_id} {ds.env_kwargs}  (time limit {fp.max_episode_steps})")
    print(f"  state: {fp.simulator} {fp.state_layout}, {fp.state_size} numbers + {fp.derived_size} "
          f"derived {list(fp.derived_fields)}")  # fmt: skip
    print(f"  recorded with: {meta.get('versions')} on {fp.machine}")
    print(f"  collection: {meta.get('collection')}")
    returns = ds.episode_returns
    print(f"  episodes: {len(returns)}, return {returns.mean():.1f} ± {returns.std():.1f}, "
          f"length {ds.episode_lengths.min()}-{ds.episode_lengths.max()}")  # fmt: skip
    if ds.values is not None:
        print(f"  values: {np.min(ds.values):.3g} .. {np.max(ds.values):.3g}")


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.command is None:
        _parser().print_help()
        return 0
    from .errors import SnapshotError

    warnings.filterwarnings("ignore", message=".*is out of date.*")  # -v4 ids are the paper's
    try:
        if args.command == "demo":
            from .demo import run_demo

            return 0 if run_demo(args.env, args.episodes, args.every, args.seed, args.out) else 1
        if args.command == "inspect":
            _inspect(args.path)
            return 0
    except (SnapshotError, FileNotFoundError, ValueError) as error:
        print(f"snapshotrl: error: {error}", file=sys.stderr)
        return 2
    except Exception as error:  # gymnasium's unknown-env errors and the like: one line, no trace
        if type(error).__module__.startswith("gymnasium"):
            print(f"snapshotrl: error: {error}", file=sys.stderr)
            return 2
        raise
    return 0


if __name__ == "__main__":
    sys.exit(main())
