"""Add how the phase's steps went to committed runs made before ``done.json`` recorded it.

    python tools/phase_split.py RUNS_FOLDER RESULTS_FOLDER

A finished run of a SnapshotReset method writes ``"phase"`` (snapshot and plain starts in its
phase, and the steps of each: ``SnapshotReset.phase_split``) in its ``done.json``. For runs
made before, the record is in the wrapper's state in the run's last ``checkpoint.pt``, which
results/ does not keep. For each finished run under RUNS_FOLDER (a worktree's runs, with their
checkpoints) whose run of the same name in RESULTS_FOLDER has the same evaluations and no
``"phase"`` yet, this reads the split from the checkpoint and adds it there. Prints what it
changed; runs without a checkpoint, or not the same run, are left as they are.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import torch  # noqa: E402

from snapshotrl.runs import RunDir, write_atomic  # noqa: E402
from snapshotrl.wrappers import EpisodeStart, phase_split  # noqa: E402


def split_of_checkpoint(run: RunDir) -> dict[str, int] | None:
    """The phase split from the wrapper state of ``run``'s checkpoint (None: no wrapper)."""
    state = torch.load(run.checkpoint, weights_only=True, map_location="cpu")
    wrapper = state["env"].get("wrapper")
    if wrapper is None:
        return None
    wrapper = json.loads(wrapper)
    if "starts" not in wrapper:  # JumpStart: no snapshot starts
        return None
    config = run.read_config() or {}
    starts = [EpisodeStart(*s) for s in wrapper["starts"]]
    return phase_split(starts, int(config["phase_steps"]), int(wrapper["total_steps"]))


def main(runs: Path, results: Path) -> int:
    changed = 0
    for source in sorted(p for p in runs.iterdir() if (p / "checkpoint.pt").exists()):
        run, kept = RunDir(source), RunDir(results / source.name)
        if not (run.finished() and kept.finished() and kept.done.exists()):
            continue
        done = json.loads(kept.done.read_text())
        if "phase" in done or run.evaluated_returns() != kept.evaluated_returns():
            continue
        split = split_of_checkpoint(run)
        if split is None:
            continue
        write_atomic(kept.done, json.dumps(done | {"phase": split}))
        print(f"{kept.root.name}: {split}")
        changed += 1
    print(f"{changed} runs given their phase split")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
