"""Sweeps: the grid, and a tiny sweep on Ray that finishes, resumes and survives a failing run."""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
import pytest

from snapshotrl.cli import main
from snapshotrl.sweep import (
    Cell,
    conflicts,
    grid,
    load_sweep,
    preflight,
    run_cell,
    run_sweep,
    start_ray,
    status,
    variant_tag,
)

TINY = {
    "total_timesteps": 600,
    "learning_starts": 200,
    "eval_every": 300,
    "checkpoint_every": 300,
    "batch_size": 32,
    "phase_steps": 300,
    "truncate": 20,
    "eval_episodes": 1,
}


def test_the_grid_has_each_run_once_and_names_its_variants():
    cells = grid(
        {
            "env": ["Hopper-v4", "Walker2d-v4"],
            "method": ["baseline", "s3rl", "jsrl"],
            "seed": [1, 2],
            "clusters": [4, 6],
            "jsrl_horizon": [0, 200],
            "teacher": ["builtin", "other/teacher-b.pt"],
        }
    )
    names = [c.name for c in cells]
    assert len(names) == len(set(names))
    per_env_seed = {"baseline": 1, "s3rl": 2 * 2, "jsrl": 2 * 2}  # K x teacher; h x teacher
    assert len(cells) == 2 * 2 * sum(per_env_seed.values())
    assert "Hopper-v4__td3__s3rl__seed2__K4__teacher-teacher-b" in names
    assert "Walker2d-v4__td3__jsrl__seed1__h200" in names
    assert (
        len(grid({"env": "Hopper-v4", "teacher": ["a/model.pt", "b/model.pt"]})) == 2
    )  # a-model, b-model
    baseline = next(c for c in cells if c.settings["method"] == "baseline")
    assert baseline.teacher is None and baseline.settings["clusters"] == 6 and baseline.tag == ""
    assert all(c.settings["threads"] == 1 for c in cells)  # one torch thread per Ray core


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"method": "s3rl"}, "env"),
        ({"env": "Hopper-v4", "method": "s4rl"}, "unknown method"),
        ({"env": "Hopper-v4", "algo": "dqn"}, "unknown algo"),
        (
            {"env": "Hopper-v4", "learning_rat": 1e-3},
            r"no setting learning_rat \(did you mean learning_rate\?\); its settings",
        ),
        ({"envs": ["Hopper-v4"]}, "needs env .*'envs' is not a setting"),
        ({"env": "Hopper-v4", "clusters": "4"}, "clusters must be an integer, got '4'"),
        ({"env": "Hopper-v4", "clusters": [2, 0]}, "clusters must be a positive integer, got 0"),
        ({"env": "Hopper-v4", "eval_every": 2.5}, "eval_every must be an integer"),
        ({"env": "Hopper-v4", "learning_rate": "fast"}, "learning_rate must be a number"),
        ({"env": "Hopper-v4", "progress": "yes"}, "progress must be true or false"),
        ({"env": "Hopper-v4", "seed": []}, "empty"),
        ({"env": "Hopper-v4", "init_buffer": ["a.npz", "b.npz"]}, "init_buffer: a sweep runs"),
        ({"env": "Hopper-v4", "init_from": "m.pt"}, "init_from: a sweep runs students"),
    ],
)
def test_bad_sweeps_fail_before_anything_runs(spec, message):
    with pytest.raises(ValueError, match=message):
        grid(spec)


def test_sweep_files_are_toml(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('env = "Hopper-v4"\nmethod = ["baseline", "s3rl"]\nseed = [1, 2, 3]\n')
    assert len(grid(load_sweep(path))) == 6
    path.write_text("env = [Hopper")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_sweep(path)
    with pytest.raises(FileNotFoundError):
        load_sweep(tmp_path / "missing.toml")


REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", sorted(p.name for p in (REPO / "sweeps").glob("*.toml")))
def test_every_shipped_sweep_can_start_all_its_runs(name, monkeypatch):
    # The sweep files name teachers and snapshot files by paths from the repository's root; a
    # renamed or missing file must fail here, not when the sweep reaches that cell. Every
    # teacher they ask for (`builtin:td3` on all six envs included) has shipped.
    monkeypatch.chdir(REPO)
    cells = grid(load_sweep(Path("sweeps") / name))
    checked: dict = {}
    refused = {c.settings["env_id"] for c in cells if preflight(c, checked)}
    assert cells and not refused


def test_grid_tables_make_a_one_at_a_time_sweep_each_run_once(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(
        'env = "Hopper-v4"\nmethod = "s3rl"\nseed = [1, 2]\n'
        "[[grid]]\nclusters = [2, 6]\n[[grid]]\ntruncate = [50, 100]\n"
    )
    names = [c.name for c in grid(load_sweep(path))]
    # K=6 of the first grid and T=100 of the second are the same (default) run, done once.
    assert names == [
        f"Hopper-v4__td3__s3rl__seed{s}{tag}" for s in (1, 2) for tag in ("__K2", "", "__T50")
    ]
    for bad in ({"grid": {"clusters": [2]}}, {"grid": []}, {"grid": [{"out": "elsewhere"}]}):
        with pytest.raises(ValueError, match="grid"):
            grid({"env": "Hopper-v4", **bad})


def test_runs_that_cannot_start_are_refused_before_ray_starts(tmp_path, capsys):
    cells = grid(
        {
            "env": ["Pendulum-v1", "Hoper-v4"],
            "method": "s3rl",
            "teacher": ["builtin", str(tmp_path / "no.pt")],
        }
    )
    cells += grid({"env": "Hopper-v4", "method": "srl", "snapshots": str(tmp_path / "no.npz")})
    result = run_sweep(cells, tmp_path / "out", progress=False)
    errors = list(result.failed.values())
    assert len(errors) == 5 and not result.done and all(e.startswith("not started") for e in errors)
    assert "no built-in teacher for Pendulum-v1" in errors[0] and "no teacher file" in errors[1]
    assert "Did you mean: `Hopper`" in errors[2] and "no snapshot file" in errors[4]
    assert (
        main(
            [
                "sweep",
                "--env",
                "Pendulum-v1",
                "--method",
                "s3rl",
                "--out",
                str(tmp_path),
                "--dry-run",
            ]
        )
        == 1
    )
    listing = capsys.readouterr().out
    assert (
        "cannot start: teacher: no built-in teacher" in listing
        and "1 runs in" in listing
        and "1 of them refused" in listing
    )


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.fixture
def one_ray():
    """A local Ray for the whole test, started as a sweep starts it: every sweep in the test
    goes on it, as on a Ray a user started, and it stays up between them (starting Ray and its
    workers' imports would otherwise be most of the test's time)."""
    ray = pytest.importorskip("ray")
    start_ray(cpus=2)
    yield ray
    ray.shutdown()


def test_a_tiny_sweep_on_ray_finishes_resumes_and_reports_a_failing_run(
    tmp_path, monkeypatch, capsys, one_ray
):
    from snapshotrl.algos import evaluation

    out = tmp_path / "runs"
    # A dataset that passes every check the sweep makes before it starts (a readable file, for
    # this env), but whose observations were altered: its run fails at its first snapshot start.
    import gymnasium as gym

    import snapshotrl
    from snapshotrl.demo import LinearPolicy

    env = gym.make("Hopper-v4")
    good = snapshotrl.collect(
        env, LinearPolicy(env, seed=0), episodes=1, every=20, value_fn=lambda o: float(o[0])
    )
    good.save(tmp_path / "good.npz")
    broken = tmp_path / "broken.npz"
    with np.load(tmp_path / "good.npz", allow_pickle=False) as archive:
        contents = {name: archive[name] for name in archive.files}
    contents["observations"] = contents["observations"] + 0.5
    np.savez_compressed(broken, **contents)
    spec = {
        "env": "Hopper-v4",
        "method": ["baseline", "s3rl"],
        "snapshots": [None, str(broken)],
        **TINY,
    }
    cells = grid(spec)
    small = (
        "batch_size32__learning_starts200"  # the hyper-parameters off their defaults name the runs
    )
    assert [c.name for c in cells] == [
        f"Hopper-v4__td3__baseline__seed1__{small}",
        f"Hopper-v4__td3__s3rl__seed1__{small}__phase300__T20",
        f"Hopper-v4__td3__s3rl__seed1__{small}__phase300__T20__snapshots-broken",
    ]
    baseline = cells[0]

    # A run killed after its checkpoint at step 300 (here, in this process) ...
    real_evaluate = evaluation.evaluate

    def killed_at_600(policy, env, episodes, seed):
        if seed == 1 + 10_000 + 600:
            raise KeyboardInterrupt("killed")
        return real_evaluate(policy, env, episodes, seed)

    monkeypatch.setattr(evaluation, "evaluate", killed_at_600)
    with pytest.raises(KeyboardInterrupt):
        run_cell(baseline, str(out))
    monkeypatch.setattr(evaluation, "evaluate", real_evaluate)
    assert status(baseline, out) == "started"
    before = rows(out / baseline.name / "evaluations.csv")
    assert [r["step"] for r in before] == ["0", "300"]

    # ... is resumed by the sweep, the new run is started, and the failing one is reported.
    result = run_sweep(cells, out, cpus=2, progress=False)
    assert one_ray.is_initialized()  # the sweep went on the Ray that was running, and left it up
    assert sorted(result.done) == sorted(c.name for c in cells[:2])
    assert (
        list(result.failed) == [cells[2].name]
        and "does not hold together" in result.failed[cells[2].name]
    )
    after = rows(out / baseline.name / "evaluations.csv")
    assert [r["step"] for r in after] == ["0", "300", "600"]
    assert after[:2] == before  # the rows before the checkpoint are the killed run's, untouched
    assert all(status(c, out) == "done" for c in cells[:2])
    log = [json.loads(line) for line in (out / "sweep_log.jsonl").read_text().splitlines()]
    assert {entry["status"] for entry in log} == {"done", "failed"}

    # Running it again: the finished runs are skipped; the command exits 1 for the failing one.
    capsys.readouterr()
    argv = (
        [
            "sweep",
            "--env",
            "Hopper-v4",
            "--method",
            "baseline",
            "s3rl",
            "--set",
            f'snapshots=[null, "{broken}"]',
            "--out",
            str(out),
            "--cpus",
            "1",
        ]
        + sum((["--set", f"{k}={v}"] for k, v in TINY.items() if k != "truncate"), [])
        + ["--truncate", "20"]
    )
    assert main(argv + ["--dry-run"]) == 0
    listing = capsys.readouterr().out
    assert f"done     Hopper-v4__td3__baseline__seed1__{small}\n" in listing
    assert (
        # it got as far as its first snapshot start: a run on disk, to resume once its data is fixed
        f"started  Hopper-v4__td3__s3rl__seed1__{small}__phase300__T20__snapshots-broken" in listing
    )
    assert main(argv) == 1
    printed = capsys.readouterr().out
    assert (
        "2 finished already" in printed
        and f"FAILED Hopper-v4__td3__s3rl__seed1__{small}__phase300__T20__snapshots-broken"
        in printed
    )

    # Another protocol for runs on disk is refused, not mixed in; more steps extend a finished run.
    other = grid({**spec, "eval_every": 200})
    assert status(other[0], out) == "conflict" and conflicts(other[0], out) == ["eval_every"]
    refused = run_sweep(other[:1], out, cpus=1, progress=False)
    assert "other settings (eval_every)" in refused.failed[other[0].name]
    assert json.loads((out / "sweep_log.jsonl").read_text().splitlines()[-1])["status"] == "refused"
    longer = grid({**spec, "total_timesteps": 900})
    assert status(longer[0], out) == "started" and status(cells[0], out) == "done"
    shorter = grid(
        {**spec, "total_timesteps": 300}
    )  # its record is past 300 steps already: refused
    assert status(shorter[0], out) == "conflict" and conflicts(shorter[0], out) == [
        "total_timesteps"
    ]
    outcome = run_cell(shorter[0], str(out))
    assert outcome["status"] == "failed" and "cannot shorten" in outcome["error"]
    assert (
        status(cells[0], out) == "done" and rows(out / baseline.name / "evaluations.csv") == after
    )


def test_a_cell_is_exactly_a_train_run(tmp_path):
    cell = Cell(
        "td3", {"env_id": "Hopper-v4", "method": "baseline", "seed": 3, **TINY, "progress": False}
    )
    assert run_cell(cell, str(tmp_path))["status"] == "done"
    config = json.loads((tmp_path / "Hopper-v4__td3__baseline__seed3" / "config.json").read_text())
    assert (
        config["seed"] == 3 and config["total_timesteps"] == 600 and config["method"] == "baseline"
    )


def test_a_finished_run_without_its_model_files_is_still_done(tmp_path):
    """What a clone of a results folder holds (CSVs and configs; *.pt files are not committed):
    the sweep skips it rather than starting it again over its record."""
    cell = Cell(
        "td3", {"env_id": "Hopper-v4", "method": "baseline", "seed": 3, **TINY, "progress": False}
    )
    run_cell(cell, str(tmp_path))
    run_dir = tmp_path / cell.name
    for name in ("model.pt", "best_model.pt", "checkpoint.pt", "done.json"):
        (run_dir / name).unlink()
    assert status(cell, tmp_path) == "done"
    rows_ = rows(run_dir / "evaluations.csv")
    (run_dir / "evaluations.csv").write_text(  # killed before its last evaluation: not done
        ",".join(rows_[0]) + "\n" + "".join(",".join(r.values()) + "\n" for r in rows_[:-1])
    )
    assert status(cell, tmp_path) == "started"


def _fake_run_on_disk(cell, out, sources):
    from snapshotrl.sweep import defaults_of

    run_dir = out / cell.name
    run_dir.mkdir(parents=True)
    config = {"algorithm": cell.algo, **defaults_of(cell.algo), **cell.settings}
    (run_dir / "config.json").write_text(json.dumps(config))
    (run_dir / "sources.json").write_text(json.dumps(sources))


def test_a_run_from_another_teacher_or_dataset_is_a_conflict_not_done(tmp_path, monkeypatch):
    """Directory names show a teacher by its file name only: two model.pt files in folders of
    the same name give the same name, and sources.json tells them apart."""
    monkeypatch.chdir(tmp_path)
    (cell,) = grid({"env": "Hopper-v4", "method": "s3rl", "teacher": "a/weak/model.pt"})
    _fake_run_on_disk(
        cell, tmp_path / "runs", {"requested_teacher": "b/weak/model.pt", "snapshots": None}
    )
    assert (
        cell.name.endswith("__teacher-weak-model") and status(cell, tmp_path / "runs") == "conflict"
    )
    assert conflicts(cell, tmp_path / "runs") == ["teacher"]
    (same,) = grid(
        {"env": "Hopper-v4", "method": "s3rl", "teacher": str(tmp_path / "b/weak/model.pt")}
    )
    assert conflicts(same, tmp_path / "runs") == []  # the same file, spelled another way

    (srl,) = grid({"env": "Hopper-v4", "method": "srl", "snapshots": "mine/snapshots.npz"})
    _fake_run_on_disk(
        srl, tmp_path / "runs", {"requested_teacher": None, "snapshots": "theirs/snapshots.npz"}
    )
    assert conflicts(srl, tmp_path / "runs") == ["snapshots"]


def test_a_dataset_needs_no_built_in_teacher(tmp_path):
    """With snapshots given, the teacher is the dataset's business: an env without a built-in
    teacher can be swept (unless a teacher is asked for)."""
    import gymnasium as gym

    import snapshotrl

    dataset = tmp_path / "pendulum.npz"
    snapshotrl.collect(
        gym.make("Pendulum-v1"), lambda o: np.zeros(1), episodes=1, every=50, value_fn=lambda o: 0.0
    ).save(dataset)
    (cell,) = grid({"env": "Pendulum-v1", "method": "s3rl", "snapshots": str(dataset)})
    assert cell.teacher is None and preflight(cell) is None
    (asked,) = grid(
        {"env": "Pendulum-v1", "method": "s3rl", "snapshots": str(dataset), "teacher": "builtin"}
    )
    assert "no built-in teacher for Pendulum-v1" in preflight(asked)
    (jsrl,) = grid({"env": "Pendulum-v1", "method": "jsrl", "snapshots": str(dataset)})
    assert jsrl.teacher == "builtin" and "no built-in teacher" in preflight(
        jsrl
    )  # jsrl's teacher plays


def test_values_are_checked_before_anything_runs():
    (cell,) = grid(
        {"env": "Hopper-v4", "phase_steps": 5e4, "total_timesteps": 3e5}
    )  # TOML floats, whole numbers
    assert cell.tag == "phase50000" and cell.settings["total_timesteps"] == 300_000
    assert isinstance(cell.settings["total_timesteps"], int)
    (too_long,) = grid({"env": "Hopper-v4", "method": "jsrl", "jsrl_horizon": 1000})
    assert "leaves the student no steps of Hopper-v4's 1000-step episodes" in preflight(too_long)
    assert preflight(grid({"env": "Hopper-v4", "method": "jsrl", "jsrl_horizon": 999})[0]) is None
    cells = grid(
        {"env": "Hopper-v4", "method": "jsrl", "jsrl_horizon": [0, 500, 200]}
    )  # 500: Hopper's default
    assert [c.name for c in cells] == [
        "Hopper-v4__td3__jsrl__seed1",
        "Hopper-v4__td3__jsrl__seed1__h200",
    ]
    # and so is a run on disk made with `train --jsrl-horizon 500`, for the report
    assert variant_tag("td3", {"env_id": "Hopper-v4", "method": "jsrl", "jsrl_horizon": 500}) == ""


def test_a_run_started_from_a_dataset_resumes_whatever_teacher_is_named(tmp_path):
    """Runs an older sweep made with a dataset recorded the built-in teacher as well; the
    dataset is what they learn from, so neither the sweep nor the resume asks for it."""
    dataset = tmp_path / "snapshots.npz"
    import snapshotrl

    snapshotrl.collect(
        "Hopper-v4", lambda o: np.zeros(3), episodes=1, every=5, value_fn=lambda o: 0.0
    ).save(dataset)
    (cell,) = grid(
        {
            "env": "Hopper-v4",
            "method": "srl",
            "snapshots": str(dataset),
            **TINY,
            "total_timesteps": 300,
        }
    )
    assert run_cell(cell, str(tmp_path / "runs"))["status"] == "done"
    sources_path = tmp_path / "runs" / cell.name / "sources.json"
    sources = json.loads(sources_path.read_text())
    assert sources["snapshots_file"] == str(dataset.resolve())
    sources_path.write_text(
        json.dumps({**sources, "requested_teacher": "builtin"})
    )  # as an older sweep wrote
    (longer,) = grid({"env": "Hopper-v4", "method": "srl", "snapshots": str(dataset), **TINY})
    assert status(longer, tmp_path / "runs") == "started"
    assert run_cell(longer, str(tmp_path / "runs"))["status"] == "done"
    assert (
        json.loads(sources_path.read_text())["requested_teacher"] == "builtin"
    )  # a resume keeps the record


def timed_run(
    folder, seconds, cpu=None, steps=1000, total=1000, resumed_on=None, env="Pendulum-v1"
):
    """A TD3 run's files as a finished (or, with steps < total, killed) run leaves them: its
    wall time at its last evaluation, on this processor unless ``cpu`` says otherwise."""
    from snapshotrl.runs import cpu_model

    folder.mkdir(parents=True)
    config = {"algorithm": "td3", "env_id": env, "total_timesteps": total}
    (folder / "config.json").write_text(json.dumps({**config, "method": "baseline", "seed": 9}))
    versions = {"cpu": cpu or cpu_model()}
    if resumed_on:
        versions["resumed_with"] = [{"cpu": resumed_on}]
    (folder / "versions.json").write_text(json.dumps(versions))
    (folder / "evaluations.csv").write_text(
        "step,return_mean,return_std,episode_lengths,returns,wall_time,in_phase,teacher_steps\n"
        f"0,-1,0,200,-1,0.0,0,0\n{steps},-1,0,200,-1,{seconds},0,0\n"
    )


def test_a_sweep_says_how_long_its_runs_will_take_from_the_runs_done_here(tmp_path):
    from snapshotrl.runs import RunDir
    from snapshotrl.sweep import estimate_line, time_estimate

    def run(name, seconds, **kwargs):
        timed_run(tmp_path / name, seconds, **kwargs)

    run("a", 100.0)
    run("b", 300.0)
    run("c", 1100.0)  # 0.1, 0.3 and 1.1 s a step: the median, 0.3 (the mean would be 0.5)
    run("d", 5000.0, cpu="another processor")  # not this one's speed: left out
    run("e", 9000.0, resumed_on="another processor")  # partly elsewhere: left out too
    assert RunDir(tmp_path / "e").timing() == ("several", 9000.0, 1000)
    cells = grid({"env": ["Pendulum-v1", "Hopper-v4"], "method": "baseline", "seed": [1, 2]})
    settings = {"total_timesteps": 3000, "checkpoint_every": 500}
    cells = [Cell(c.algo, {**c.settings, **settings}, None, tag=c.tag) for c in cells]
    killed_run(tmp_path, cells[0], at=1000)  # killed at 1000 of 3000: 2000 to go
    times, runs, missing, _ = time_estimate(cells, tmp_path)
    assert times == pytest.approx([2000 * 0.3, 3000 * 0.3]) and runs == 3
    assert missing == ["td3 Hopper-v4"]
    line = estimate_line(cells, tmp_path, cpus=2)
    assert line.startswith("time: about 25 min of one core, 15 min at 2 at a time (from 3 finished")
    assert line.endswith("no finished run here on this processor to go by for td3 Hopper-v4")
    # One run left: it takes as long at 2 cores as at one.
    assert "15 min of one core, 15 min at 1 at a time" in estimate_line(
        cells[1:2], tmp_path, cpus=2
    )
    assert estimate_line([], tmp_path, cpus=2) == ""  # nothing to run: nothing to say
    (tmp_path / "b" / "evaluations.csv").write_text("step,return_mean\n0,x\n5")  # broken
    assert time_estimate(cells, tmp_path)[1] == 2  # a run it cannot read is left out


def test_runs_name_their_processor_by_kind_not_by_its_name_alone(monkeypatch, tmp_path):
    import platform

    from snapshotrl.runs import RunDir, cpu_model, cpu_name

    def cpuinfo(family, model):  # two cores of one kind, as /proc/cpuinfo lists them
        core = f"vendor_id\t: AuthenticAMD\ncpu family\t: {family}\nmodel\t\t: {model}\n"
        return "".join(f"processor\t: {n}\n{core}model name\t: AMD EPYC\n\n" for n in (0, 1))

    # One name, two kinds a factor of two apart in speed: told apart, and the name recoverable.
    assert cpu_model(cpuinfo(23, 1)) == "AMD EPYC (family 23, model 1)"
    assert cpu_model(cpuinfo(25, 1)) == "AMD EPYC (family 25, model 1)"
    assert cpu_name(cpu_model(cpuinfo(23, 1))) == "AMD EPYC" == cpu_name("AMD EPYC")
    assert cpu_name("Intel(R) Xeon(R) (R) CPU") == "Intel(R) Xeon(R) (R) CPU"  # its own brackets
    assert cpu_model("model name\t: Apple M2\n") == "Apple M2"  # no kind given: the name
    monkeypatch.setattr(platform, "processor", lambda: "")
    monkeypatch.setattr(platform, "machine", lambda: "aarch64")
    arm = "processor\t: 0\nBogoMIPS\t: 50.00\nCPU implementer\t: 0x41\nCPU part\t: 0xd0c\n\n"
    assert cpu_model(arm) == "aarch64 (implementer 0x41, part 0xd0c)"  # no name: the machine's
    assert cpu_name(cpu_model(arm)) == "aarch64"
    assert cpu_model("") == "aarch64"
    # A run started before the kind was recorded and resumed after it ran on that name, as far
    # as anyone knows; one resumed on another kind ran on several.
    timed_run(tmp_path / "across", 10.0, cpu="AMD EPYC", resumed_on="AMD EPYC (family 23, model 1)")
    assert RunDir(tmp_path / "across").timing()[0] == "AMD EPYC"
    timed_run(
        tmp_path / "two-kinds",
        10.0,
        cpu="AMD EPYC (family 25, model 1)",
        resumed_on="AMD EPYC (family 23, model 1)",
    )
    assert RunDir(tmp_path / "two-kinds").timing()[0] == "several"


def test_estimates_go_by_runs_of_this_kind_of_processor_else_of_its_name(tmp_path, monkeypatch):
    import snapshotrl.sweep as sweep

    monkeypatch.setattr(sweep, "cpu_model", lambda: "Chip (family 1, model 2)")
    (cell,) = grid({"env": "Pendulum-v1", "method": "baseline", "seed": 1, "total_timesteps": 1000})
    timed_run(tmp_path / "other-kind", 900.0, cpu="Chip (family 9, model 9)")  # never this one
    assert sweep.time_estimate([cell], tmp_path)[1:] == (0, ["td3 Pendulum-v1"], [])
    # A run that recorded the name only (made before the kind was recorded) stands in...
    timed_run(tmp_path / "name-only", 100.0, cpu="Chip")
    assert sweep.time_estimate([cell], tmp_path) == ([100.0], 1, [], ["td3 Pendulum-v1"])
    assert sweep.estimate_line([cell], tmp_path, cpus=1).endswith(
        "; for td3 Pendulum-v1 from runs that recorded only this processor's name (Chip), not "
        "its kind: their pace may not be this machine's"
    )
    # ...until a run of this very kind has finished: then the kind's runs alone.
    timed_run(tmp_path / "this-kind", 300.0, cpu="Chip (family 1, model 2)")
    assert sweep.time_estimate([cell], tmp_path) == ([300.0], 1, [], [])
    assert sweep.estimate_line([cell], tmp_path, cpus=1).endswith("on this processor)")


def killed_run(out, cell, at, checkpoint=True):
    """The cell's own run, killed after its evaluation at step ``at`` (0.1 s a step so far),
    with its checkpoint file unless not."""
    from snapshotrl.algos.config import config_type, record

    folder = out / cell.name
    timed_run(folder, 0.1 * at, steps=at, total=cell.settings["total_timesteps"])
    config = record(config_type(cell.algo)(**cell.settings), cell.algo)
    (folder / "config.json").write_text(json.dumps(config))
    if checkpoint:
        (folder / "checkpoint.pt").write_bytes(b"")
    assert status(cell, out) == "started"


def test_until_reads_a_duration_a_clock_time_or_a_date(capsys):
    from datetime import datetime

    from snapshotrl.sweep import parse_until

    start = datetime(2026, 12, 20, 9, 30).timestamp()
    assert parse_until("+3h", start) - start == 3 * 3600
    assert parse_until("+90m", start) - start == 90 * 60
    assert datetime.fromtimestamp(parse_until("12:15", start)) == datetime(2026, 12, 20, 12, 15)
    assert datetime.fromtimestamp(parse_until("9:30", start)) == datetime(2026, 12, 21, 9, 30)
    assert datetime.fromtimestamp(parse_until("2026-12-22 18:00", start)).day == 22
    for bad in ("soon", "+", "+3", "25:00", "12:75", "3h"):
        with pytest.raises(ValueError, match="give \\+3h, \\+90m"):
            parse_until(bad, start)
    for past in ("2026-12-20 09:00", "2026-12-20", "+0m"):
        with pytest.raises(ValueError, match="already past"):
            parse_until(past, start)
    with pytest.raises(SystemExit):  # the command line says it in one line, before anything runs
        main(["sweep", "--env", "Pendulum-v1", "--until", "soon", "--dry-run"])
    assert "argument --until: give +3h, +90m" in capsys.readouterr().err


def test_the_lines_on_runs_under_way_say_their_pace_and_when_they_are_through(tmp_path):
    import os
    from datetime import datetime

    from snapshotrl.sweep import clock_text, where_line

    (cell,) = grid(
        {"env": "Pendulum-v1", "method": "baseline", "seed": 1, "total_timesteps": 300_000}
    )
    folder = tmp_path / cell.name
    # Fast while it acts at random (500 steps/s to TD3's learning_starts, 25k), then 25 steps/s
    # once it learns: the pace is today's, read over the last evaluations since learning
    # began, not the run's mean (48 steps/s) nor the warm-up's.
    walls = [0, 10, 20, 30, 40, 50, 250, 450, 650, 850, 1050]
    timed_run(folder, 0.0, total=300_000)
    header = (
        "step,return_mean,return_std,episode_lengths,returns,wall_time,in_phase,teacher_steps\n"
    )

    def evaluations(upto, last_wall=None):  # the rows to step 5000 * upto
        walls_now = walls[: upto + 1] if last_wall is None else [*walls[:upto], last_wall]
        rows = "".join(f"{5000 * i},-1,0,200,-1,{wall},0,0\n" for i, wall in enumerate(walls_now))
        (folder / "evaluations.csv").write_text(header + rows)
        os.utime(folder / "evaluations.csv", (written, written))

    written = datetime(2026, 12, 22, 9, 0).timestamp()  # its last evaluation's clock time
    evaluations(10)  # to 50k steps
    through = written + 250_000 / 25  # 10,000 s to go at 25 steps/s: 11:46
    line = where_line([cell], tmp_path, now=written)
    assert line == (
        f"sweep: {cell.name} at 50,000 of 300,000 steps (25 steps/s, done about "
        f"{clock_text(through, written)})"
    )
    assert where_line([cell], tmp_path, until=through + 60, now=written) == line  # in time
    # Under a deadline it cannot meet: said as soon as there is a pace, with where it will stop.
    line = where_line([cell], tmp_path, until=written + 3600, now=written)
    assert line.endswith(
        f"(25 steps/s: not through by {clock_text(written + 3600, written)}, stops near step 140,000)"
    )
    # A run not going now (killed, waiting for a core): its last evaluation is old, so from now.
    later = written + 86_400
    assert where_line([cell], tmp_path, now=later).endswith(
        f"(25 steps/s, done about {clock_text(later + 250_000 / 25, later)})"
    )
    # In its warm-up, or at its first evaluation after it, there is no pace to tell yet.
    for upto in (3, 5):
        evaluations(upto)
        assert where_line([cell], tmp_path, now=written).endswith(
            f"{5000 * upto:,} of 300,000 steps"
        )
    evaluations(6)  # 25k and 30k: 5,000 steps in 200 s
    assert "(25 steps/s, done about" in where_line([cell], tmp_path, now=written)
    # Files no run writes (an endless or missing wall time) neither crash the sweep nor tell a pace.
    for bad in ("inf", "nan", "1e300", ""):
        evaluations(10, last_wall=bad)
        assert where_line([cell], tmp_path, now=written).startswith(f"sweep: {cell.name}")
    (folder / "evaluations.csv").write_text(header + "0,-1,0,200,-1,0.0,0,0\n5000,x\n1,2\n")
    assert where_line([cell], tmp_path) == f"sweep: {cell.name} (its evaluations cannot be read)"
    (folder / "evaluations.csv").unlink()
    assert where_line([cell], tmp_path) == f"sweep: {cell.name} at 0 of 300,000 steps"


def until_cells(tmp_path, seeds=(1, 2, 3, 4), **settings):
    """Cells of 1000 steps whose estimate, from one finished run of 500 s, is 500 s each."""
    timed_run(tmp_path / "finished", 500.0)
    spec = {"env": "Pendulum-v1", "method": "baseline", "seed": list(seeds)}
    return grid({**spec, "total_timesteps": 1000, **settings})


def test_until_starts_a_run_only_where_it_would_end_in_time(tmp_path):
    from snapshotrl.sweep import UNTIL_MARGIN, WAITS, plan_until

    cells = until_cells(tmp_path) + grid({"env": "Hopper-v4", "method": "baseline", "seed": 1})
    now = 1_000_000.0
    # Two at a time, 1100 s: two start now, the next two at 500 s would end at 500 + 1.1 * 500.
    plan = plan_until(cells, tmp_path, slots=2, until=now + 1100, now=now)
    assert [start for _, start, _ in plan[:4]] == [now, now, now + 500, now + 500]
    assert [why for _, _, why in plan[:4]] == [None] * 4
    # Nothing to go by: it starts when a slot frees (the deadline stops it if need be), and
    # holds that slot to the end, since nobody knows when it would free it.
    assert plan[4][1] == now + 1000 and "no finished td3 Hopper-v4 run" in plan[4][2]
    plan = plan_until(cells[4:] + cells[:3], tmp_path, slots=2, until=now + 1100, now=now)
    assert [start for _, start, _ in plan] == [now, now, now + 500, None]
    # ... and one that finds every slot held so waits: the sweep starts it if a core frees
    plan = plan_until(cells[4:] * 2 + cells[:1], tmp_path, slots=2, until=now + 1100, now=now)
    assert [start is None for _, start, _ in plan] == [False, False, True] and plan[2][2] == WAITS
    # 1000 s: the last two would end at 500 + 550 = 1050: left for later, and say by how much.
    plan = plan_until(cells[:4], tmp_path, slots=2, until=now + 1000, now=now)
    assert [start is not None for _, start, _ in plan] == [True, True, False, False]
    assert plan[2][2].startswith("needs about 9 min (its estimate + 10%), 8 min left before")
    # A killed run goes on from its checkpoint (at a multiple of checkpoint_every, here 300):
    # only its steps from there count. Without a checkpoint it starts again from step 0.
    cells = until_cells(tmp_path / "killed", seeds=(1, 2), checkpoint_every=300)
    killed_run(tmp_path / "killed", cells[1], at=950)  # checkpoint at 900: 100 steps to go
    until = now + 500 + 100 * 0.5 * UNTIL_MARGIN  # 500 s, then 50 s with its margin
    plan = plan_until(cells, tmp_path / "killed", slots=1, until=until, now=now)
    assert [start for _, start, _ in plan] == [now, now + 500]
    plan = plan_until(cells, tmp_path / "killed", slots=1, until=until - 1, now=now)
    assert plan[1][2].startswith("needs about 1 min (its estimate + 10%), ")
    (tmp_path / "killed" / cells[1].name / "checkpoint.pt").unlink()
    plan = plan_until(cells, tmp_path / "killed", slots=2, until=now + 500 * UNTIL_MARGIN, now=now)
    assert [why for _, _, why in plan] == [None, None]  # both whole runs now, side by side


class FakeRay:
    """Ray's calls as run_sweep makes them, with a fake clock: each run takes 500 s (``seconds``)
    from the moment it is handed over, and ``wait`` returns the first to end. Records which runs were
    started, and when."""

    def __init__(self, clock, cluster_cpus=0):
        self.clock, self.started, self.ends, self.cluster_cpus = clock, [], {}, cluster_cpus
        self.seconds = 500.0  # how long each run takes
        self.until = {}  # the deadline each run was handed
        self.shut_down = False

    def is_initialized(self):
        return False

    def init(self, **kwargs):
        self.kwargs = kwargs

    def shutdown(self):
        self.shut_down = True

    def cluster_resources(self):
        return {"CPU": self.cluster_cpus}

    def remote(self, **kwargs):
        ray = self

        class Remote:
            def __init__(self, function):
                pass

            def remote(self, cell, out, until=None):
                ray.started.append((cell.name, ray.clock[0]))
                ray.until[cell.name] = until
                ray.ends[cell.name] = ray.clock[0] + ray.seconds
                return cell.name

        return Remote

    def wait(self, refs, num_returns, timeout):
        first = min(refs, key=self.ends.get)
        self.clock[0] = max(self.clock[0], self.ends[first])
        return [first], [r for r in refs if r != first]

    def get(self, ref):
        return {"name": ref, "status": "done", "seconds": self.seconds}


def fake_sweep(tmp_path, monkeypatch, cluster_cpus=0):
    import sys

    from snapshotrl import sweep

    clock = [1_000_000.0]
    fake = FakeRay(clock, cluster_cpus)
    monkeypatch.setitem(sys.modules, "ray", fake)
    monkeypatch.setattr(sweep.time, "time", lambda: clock[0])  # time.time, until the test ends
    monkeypatch.setattr(sweep, "preflight", lambda cell, checked=None: None)
    return sweep, fake, clock


def runs_finish_in(fake, folder, seconds):
    """The fake Ray's runs take ``seconds`` and leave the files a finished run of that long does."""
    get, fake.seconds = fake.get, seconds

    def finish(ref):
        timed_run(folder / ref, seconds)
        return get(ref)

    fake.get = finish


def test_a_sweep_until_a_time_starts_runs_as_cores_free_and_leaves_the_rest(
    tmp_path, monkeypatch, capsys
):
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch)
    start = clock[0]
    cells = until_cells(tmp_path, seeds=(1, 2, 3, 4, 5, 6))
    until = start + 1500
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False, until=until)
    # Two now; as they end, two more; then 1000 + 1.1 x 500 s no longer fits in 1500.
    assert [t - start for _, t in fake.started] == [0.0, 0.0, 500.0, 500.0]
    assert [name for name, _ in fake.started] == [c.name for c in cells[:4]]
    assert result.done == [c.name for c in cells[:4]]
    assert list(result.later) == [c.name for c in cells[4:]]
    assert not result.failed and result.ok  # left for later is not a failure
    printed = capsys.readouterr().out
    assert f"later  {cells[4].name}: needs about 9 min" in printed
    assert "until" in printed and "4 of the 6 runs to go would start, 2 left for later" in printed
    assert "2 left for later (not done by" in printed
    # The dry run's plan is what the sweep did (the fake runs left nothing on disk to change it).
    plan = sweep.plan_until(cells, tmp_path, 2, until, now=start)
    assert [(c.name, t) for c, t, why in plan if not why] == fake.started

    # Nothing would end in time: Ray is not even started.
    fake.started.clear()
    monkeypatch.setattr(fake, "init", lambda **kwargs: pytest.fail("Ray started"))
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False, until=clock[0] + 60)
    assert not fake.started and len(result.later) == 6 and not result.done
    assert "6 left for later" in capsys.readouterr().out


def test_until_starts_runs_with_no_estimate_and_stops_them_at_the_deadline(
    tmp_path, monkeypatch, capsys
):
    """A first sweep of a kind has nothing to estimate from: its runs start anyway, with the
    deadline handed down, and one the deadline stops is left for later, not failed."""
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch)
    cells = grid({"env": "Pendulum-v1", "method": "baseline", "seed": [1, 2, 3]})
    start, get = clock[0], fake.get
    until = start + 600

    def outcome(ref):  # the first run is through in 500 s; the deadline stops the others
        if ref == cells[0].name:
            return get(ref)
        return {"name": ref, "status": "stopped", "step": 4000, "seconds": 600.0}

    fake.get = outcome
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False, until=until)
    # One per core, the third when the first ends; each handed the deadline.
    assert fake.started == [(c.name, start + t) for c, t in zip(cells, (0, 0, 500))]
    assert fake.until == {c.name: until for c in cells}
    assert result.done == [cells[0].name] and result.ok
    assert list(result.later) == [c.name for c in cells[1:]]
    assert result.later[cells[1].name].startswith("stopped at step 4,000 at ")
    printed = capsys.readouterr().out
    assert printed.count("no finished td3 Pendulum-v1 run on this processor") == 3  # once each
    assert "1 finished now, 0 before, 0 failed, 2 left for later" in printed


def test_a_first_sweep_of_a_kind_goes_by_its_own_finished_runs(tmp_path, monkeypatch, capsys):
    """Nothing here to estimate from: the first two start anyway. Once they have finished, in
    1000 s each, their times are the estimate, and a third that would not end in time is left
    for later rather than started to be cut off at the deadline."""
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch)
    spec = {"env": "Pendulum-v1", "method": "baseline", "seed": [1, 2, 3, 4]}
    cells, start = grid({**spec, "total_timesteps": 1000}), clock[0]
    runs_finish_in(fake, tmp_path, 1000.0)
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False, until=start + 1900)
    assert [t - start for _, t in fake.started] == [0.0, 0.0]  # 1000 + 1.1 x 1000 > 1900
    assert list(result.later) == [c.name for c in cells[2:]] and result.ok
    printed = capsys.readouterr().out
    assert printed.count("no finished td3 Pendulum-v1 run on this processor") == 2
    assert f"later  {cells[2].name}: needs about 18 min (its estimate + 10%)" in printed


def test_a_cell_run_until_a_time_stops_with_a_checkpoint_and_resumes(tmp_path):
    [cell] = grid({"env": "Pendulum-v1", "method": "baseline", "seed": 1, **TINY})
    outcome = run_cell(cell, str(tmp_path), until=time.time() - 1)  # already past: at once
    assert outcome["status"] == "stopped" and outcome["step"] == 0
    assert (tmp_path / cell.name / "checkpoint.pt").exists()
    assert run_cell(cell, str(tmp_path))["status"] == "done"
    assert (tmp_path / cell.name / "done.json").exists()


def test_without_until_every_run_is_handed_to_ray_at_once(tmp_path, monkeypatch):
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch)
    cells = until_cells(tmp_path, seeds=(1, 2, 3, 4, 5))
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False)
    assert [t for _, t in fake.started] == [1_000_000.0] * 5  # Ray queues them on its cores
    assert len(result.done) == 5 and not result.later and fake.kwargs["num_cpus"] == 2
    assert fake.shut_down  # the Ray it started; one that was running already stays up


def test_until_on_a_cluster_starts_one_run_per_cluster_core(tmp_path, monkeypatch):
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch, cluster_cpus=3)
    cells = until_cells(tmp_path, seeds=(1, 2, 3, 4))
    sweep.run_sweep(cells, tmp_path, address="auto", progress=False, until=clock[0] + 1100)
    assert [t - 1_000_000.0 for _, t in fake.started] == [0.0, 0.0, 0.0, 500.0]
    # A cluster with no cores yet (its workers still joining): one at a time, not none.
    sweep, fake, clock = fake_sweep(tmp_path / "b", monkeypatch, cluster_cpus=0)
    (tmp_path / "b").mkdir()
    cells = until_cells(tmp_path / "b", seeds=(1, 2))
    result = sweep.run_sweep(
        cells, tmp_path / "b", address="auto", progress=False, until=clock[0] + 1100
    )
    assert [t - 1_000_000.0 for _, t in fake.started] == [0.0, 500.0] and len(result.done) == 2


def test_the_pace_of_a_sweeps_own_runs_against_the_finished_runs_here(tmp_path):
    from snapshotrl.sweep import pace

    timed_run(tmp_path / "history", 500.0)  # 1000 steps in 500 s: 250 s by step 500
    timed_run(tmp_path / "under_way", 500.0, steps=500)  # by step 500 in 500 s: twice as slow
    timed_run(tmp_path / "just_started", 100.0, steps=100)  # 10% through: says nothing yet
    timed_run(tmp_path / "other_env", 5000.0, steps=500, env="Hopper-v4")  # no history to go by
    assert pace(tmp_path, ["under_way"]) == (2.0, "under_way")
    assert pace(tmp_path, ["just_started", "other_env"]) is None
    assert pace(tmp_path, []) is None
    # A finished run of the sweep's own is held to the others, not to itself.
    timed_run(tmp_path / "done_now", 750.0)
    assert pace(tmp_path, ["done_now", "just_started"]) == (1.5, "done_now")
    assert pace(tmp_path, ["done_now", "under_way"]) == (2.0, "under_way")
    # Runs of yesterday on another processor are no history for this one.
    timed_run(tmp_path / "elsewhere", 50.0, cpu="another CPU")
    assert pace(tmp_path, ["done_now", "under_way"]) == (2.0, "under_way")
    # Once finished, a run is history for the next sweep: 375 s by step 500, the median 312.5.
    assert pace(tmp_path, ["under_way"]) == (1.6, "under_way")


def test_a_sweep_until_a_time_goes_by_its_own_runs_when_the_machine_is_slower_today(
    tmp_path, monkeypatch, capsys
):
    """The history says 500 s a run, but today's runs take 1000 s. Once two have finished, the
    sweep scales its estimates by 2 and starts no run that would be cut off."""
    sweep, fake, clock = fake_sweep(tmp_path, monkeypatch)
    cells, start = until_cells(tmp_path, seeds=(1, 2, 3, 4)), clock[0]
    runs_finish_in(fake, tmp_path, 1000.0)
    result = sweep.run_sweep(cells, tmp_path, cpus=2, progress=False, until=start + 2000)
    # At 1000 s the history's 1.1 x 500 s would fit in the 1000 s left; 1.1 x 1000 s does not.
    assert [t - start for _, t in fake.started] == [0.0, 0.0]
    assert list(result.later) == [c.name for c in cells[2:]] and result.ok
    printed = capsys.readouterr().out
    assert "this sweep's runs go 2.00x as slow as the finished runs here" in printed
    assert "needs about 18 min (its estimate + 10% at today's pace, 2.00x the history's)" in printed


def test_the_dry_run_shows_what_until_would_start(tmp_path, capsys):
    until_cells(tmp_path)  # the finished run to go by: 500 s for 1000 steps
    argv = ["sweep", "--env", "Pendulum-v1", "--method", "baseline", "--seed", "1", "2", "3"]
    argv += ["--total-timesteps", "1000", "--out", str(tmp_path), "--cpus", "2", "--dry-run"]
    assert main(argv + ["--until", "+17m"]) == 0  # 1020 s: the third would end at 1050
    lines = capsys.readouterr().out.splitlines()
    assert [line.split("  (")[1].split(" ")[0] for line in lines[:3]] == [
        "starts",
        "starts",
        "left",
    ]
    assert "needs about 9 min (its estimate + 10%)" in lines[2]
    assert lines[-1].startswith("until ") and lines[-1].endswith(
        "2 of the 3 runs to go would start, 1 left for later"
    )
    assert main(argv + ["--until", "+18m"]) == 0
    assert "3 of the 3 runs to go would start, 0 left" in capsys.readouterr().out
    # A kind with no finished run to go by starts, and the line says the deadline stops it.
    argv[argv.index("--out") + 1] = str(tmp_path / "fresh")
    assert main(argv + ["--until", "+18m"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "(starts about " in lines[0] and "it stops there with a checkpoint)" in lines[0]
    assert lines[2].endswith(
        "(waits for a core that a run with nothing to estimate its time from holds)"
    )
    assert lines[-1].endswith(
        "2 of the 3 runs to go would start, 0 left for later, 1 wait for a core that a run "
        "with no estimate holds"
    )
