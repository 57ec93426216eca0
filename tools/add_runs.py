"""Copy finished runs into a results folder, as they are committed: no bulk, no machine paths.

    python tools/add_runs.py RUNS_FOLDER RESULTS_FOLDER

For each finished run directory under RUNS_FOLDER (a sweep's ``out``, say, in a worktree at a
fixed commit), copies what results/ keeps (config.json, versions.json, evaluations.csv,
done.json, sources.json, snapshots.npz) into RESULTS_FOLDER/<run name>, and appends the run's
lines of RUNS_FOLDER/sweep_log.jsonl to RESULTS_FOLDER/sweep_log.jsonl. config.json files
written before snapshotrl stopped recording the output path lose their ``"out"`` entry (the
machine's path), sources.json files the absolute paths of the teacher's and dataset's files
(``SOURCE_FILE_KEYS``), and an evaluations.csv of older code gets the columns added since
(``RunDir.upgrade_evaluations``), and a sources.json's plain ``builtin`` teacher is named by
what it was (``RunDir.upgrade_sources``). A run already in RESULTS_FOLDER, by its name or by its
results under another name (a run renamed there since), is left alone. Prints what it copied.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from snapshotrl.runs import (  # noqa: E402
    CONFIG,
    DONE,
    EVALUATIONS,
    SNAPSHOTS,
    SOURCE_FILE_KEYS,
    SOURCES,
    VERSIONS,
    RunDir,
)

KEPT = (CONFIG, VERSIONS, EVALUATIONS, DONE, SOURCES, SNAPSHOTS)


def strip_machine_paths(run_dir: Path) -> None:
    """config.json's output path (older code recorded it), and sources.json's absolute paths of
    the files the run resolved its teacher and dataset to."""
    for name, keys in ((CONFIG, ["out"]), (SOURCES, list(SOURCE_FILE_KEYS.values()))):
        path = run_dir / name
        if not path.exists():
            continue
        record = json.loads(path.read_text())
        if any([record.pop(key, None) is not None for key in keys]):
            path.write_text(json.dumps(record, indent=2, default=str))


def same_results(run: RunDir) -> tuple:
    """What tells a run's results apart: its identity and every evaluation's returns (a run
    renamed in the results folder since it was made is still the same run)."""
    config = run.read_config() or {}
    rows = run.read_evaluations()
    identity = tuple(config.get(k) for k in ("algorithm", "env_id", "method", "seed"))
    return identity + tuple((row["step"], row["returns"]) for row in rows)


def main(source: Path, target: Path) -> int:
    target.mkdir(parents=True, exist_ok=True)
    log = source / "sweep_log.jsonl"
    lines = log.read_text().splitlines() if log.exists() else []
    kept = {same_results(RunDir(c.parent)) for c in target.glob(f"*/{CONFIG}")}
    copied = []
    for config in sorted(source.glob(f"*/{CONFIG}")):
        run = RunDir(config.parent)
        name = run.root.name
        if not run.finished() or (target / name).exists() or same_results(run) in kept:
            continue
        (target / name).mkdir()
        for file in KEPT:
            if (run.root / file).exists():
                shutil.copy2(run.root / file, target / name / file)
        strip_machine_paths(target / name)
        RunDir(target / name).upgrade_evaluations()  # columns added since the run's code
        RunDir(target / name).upgrade_sources()  # plain "builtin" named by what it was
        target_log = target / "sweep_log.jsonl"
        present = set(target_log.read_text().splitlines()) if target_log.exists() else set()
        # a line already there is an earlier run of that name's; no lines, no file
        new = [
            line for line in lines if json.loads(line).get("name") == name and line not in present
        ]
        if new:
            with target_log.open("a") as f:
                f.writelines(line + "\n" for line in new)
        copied.append(name)
    print("\n".join(copied) or "nothing new")
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
