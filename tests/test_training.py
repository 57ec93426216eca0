"""TD3 runs for every method, writes its files, and resumes after a crash as if never stopped."""

from __future__ import annotations

import csv
import json
import re

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("torch")
import snapshotrl  # noqa: E402
from snapshotrl.algos import evaluation, ppo, run_files, sac, td3  # noqa: E402
from snapshotrl.cli import main  # noqa: E402
from snapshotrl.demo import LinearPolicy  # noqa: E402
from snapshotrl.experiment import run  # noqa: E402

TINY = {
    "total_timesteps": 900,
    "learning_starts": 300,
    "eval_every": 300,
    "checkpoint_every": 300,
    "batch_size": 32,
    "phase_steps": 450,
    "progress": False,
    "threads": 1,
}


@pytest.fixture(scope="module")
def teacher_data(tmp_path_factory):
    env = gym.make("Hopper-v4")
    ds = snapshotrl.collect(
        env, LinearPolicy(env), episodes=3, every=5, value_fn=lambda o: float(o[0])
    )
    path = tmp_path_factory.mktemp("ds") / "hopper.npz"
    ds.save(path)
    return path


def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("method", snapshotrl.METHODS)
def test_every_method_runs_and_writes_its_files(tmp_path, teacher_data, method):
    sources = {"teacher": "builtin"} if method == "jsrl" else {"snapshots": str(teacher_data)}
    # What differs between methods is how episodes start, not the update: a few updates will do.
    settings = {
        "env_id": "Hopper-v4",
        "method": method,
        "truncate": 20,
        **TINY,
        "learning_starts": 800,
    }
    run_dir = run("td3", settings, out=str(tmp_path), **sources)
    assert run_dir.name == f"Hopper-v4__td3__{method}__seed1"
    for name in ("config.json", "versions.json", "evaluations.csv", "checkpoint.pt", "model.pt"):
        assert (run_dir / name).exists(), name
    table = rows(run_dir / "evaluations.csv")
    assert [int(r["step"]) for r in table] == [0, 300, 600, 900]
    assert all(len(r["episode_lengths"].split(";")) == 3 for r in table)
    in_phase = [r["in_phase"] for r in table]
    assert in_phase == (["0"] * 4 if method == "baseline" else ["1", "1", "0", "0"])
    config = json.loads((run_dir / "config.json").read_text())
    assert config["method"] == method and config["algorithm"] == "td3"
    assert json.loads((run_dir / "versions.json").read_text())["mujoco"]
    # done.json: how the phase's 450 steps went, for the methods that start episodes their way
    phase = json.loads((run_dir / "done.json").read_text()).get("phase")
    if method in ("baseline", "jsrl"):
        assert phase is None
    else:
        assert phase["snapshot_steps"] + phase["plain_steps"] == 450
        if method == "baseline+stt":
            assert phase["snapshot_starts"] == 0
        elif method in ("s3rl+mix", "s3rl+stall"):
            assert phase["plain_starts"] > 0 and phase["snapshot_starts"] > 0
        else:
            assert phase["plain_starts"] == 0


PPO_TINY = {"num_steps": 150, "num_minibatches": 5, "update_epochs": 2}
CONFIGS = {td3: td3.TD3Config, sac: sac.SACConfig, ppo: ppo.PPOConfig}


def tiny(algo, **settings):
    base = {**TINY, **settings}
    if algo is ppo:
        base = {
            k: v for k, v in base.items() if k not in ("learning_starts", "batch_size")
        } | PPO_TINY
    return CONFIGS[algo](**base)


@pytest.mark.parametrize(
    "algo, method",
    [
        (td3, "s3rl"),
        (sac, "s3rl"),
        (ppo, "s3rl"),
        (td3, "jsrl"),
        (ppo, "jsrl"),
        (td3, "s3rl+stall"),
    ],
    ids=["td3", "sac", "ppo", "td3-jsrl", "ppo-jsrl", "td3-stall"],
)
def test_a_resumed_run_is_the_run_that_was_never_stopped(
    tmp_path, teacher_data, monkeypatch, algo, method
):
    from snapshotrl.teachers import load_teacher

    ds = snapshotrl.SnapshotDataset.load(teacher_data)
    settings = {"env_id": "Hopper-v4", "method": method, "truncate": 20, "jsrl_horizon": 40}
    if method == "jsrl":  # the return curriculum moves at 600, where the run is checkpointed
        settings |= {"phase_steps": 900, "jsrl_tolerance": 0.999}
    if method == "s3rl+stall":  # the gate's returns and budget at 600 decide the starts after
        settings |= {"phase_steps": 900, "stall_window": 1}
    config_type = lambda **kw: tiny(algo, **kw)  # noqa: E731
    policy = load_teacher("builtin", env_id="Hopper-v4").policy if method == "jsrl" else None
    train = lambda config, ds, **kw: algo.train(config, ds, teacher=policy, **kw)  # noqa: E731
    whole = train(config_type(**settings, out=str(tmp_path / "whole")), ds)
    assert [r["step"] for r in rows(whole.parent / "evaluations.csv")] == ["0", "300", "600", "900"]

    crash_seed = 1 + 10_000 + 900  # the evaluation at step 900: after the checkpoint at 600
    real_evaluate = evaluation.evaluate

    def crashing_evaluate(policy, env, episodes, seed, **kwargs):
        if seed == crash_seed:
            raise KeyboardInterrupt("killed")
        return real_evaluate(policy, env, episodes, seed, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate", crashing_evaluate)
    config = config_type(**settings, out=str(tmp_path / "resumed"))
    with pytest.raises(KeyboardInterrupt):
        train(config, ds)
    monkeypatch.setattr(evaluation, "evaluate", real_evaluate)
    (tmp_path / "resumed" / "evaluations.csv").open("a").write(
        "700,1,1,1,1,1,1\n"
    )  # a row after the checkpoint
    with pytest.raises(FileExistsError, match="--resume"):
        train(config, ds)
    train(config, ds, resume=True)

    a, b = rows(whole.parent / "evaluations.csv"), rows(tmp_path / "resumed" / "evaluations.csv")
    assert [r["step"] for r in b] == ["0", "300", "600", "900"]  # none lost, none twice
    for x, y in zip(a, b):
        assert (x["returns"], x["episode_lengths"]) == (y["returns"], y["episode_lengths"])

    # best_model.pt: the model of the best evaluation, the same whether or not the run stopped
    best_step = max(a, key=lambda r: float(r["return_mean"]))["step"]
    whole_best, resumed_best = (
        torch.load(p / "best_model.pt", weights_only=True)
        for p in (whole.parent, tmp_path / "resumed")
    )
    assert whole_best["steps"] == resumed_best["steps"] == int(best_step)
    for name, value in whole_best.items():
        if isinstance(value, dict):
            for key, tensor in value.items():
                assert torch.equal(
                    torch.as_tensor(tensor), torch.as_tensor(resumed_best[name][key])
                ), (name, key)


@pytest.mark.parametrize("algo", [td3, sac, ppo], ids=["td3", "sac", "ppo"])
def test_a_run_stopped_by_a_signal_or_its_deadline_goes_on_as_if_never_stopped(
    tmp_path, teacher_data, monkeypatch, algo
):
    """SIGTERM (or Ctrl-C) mid-run, and an --until time that has come, stop the loop at its
    next step with a checkpoint there, between the periodic ones; --resume then gives the run
    that never stopped, evaluation for evaluation."""
    import signal

    from snapshotrl.errors import RunStopped

    ds = snapshotrl.SnapshotDataset.load(teacher_data)
    settings = {"env_id": "Hopper-v4", "method": "s3rl", "truncate": 20}
    settings |= {"eval_every": 150, "checkpoint_every": 600}
    whole = algo.train(tiny(algo, **settings, out=str(tmp_path / "whole")), ds)
    steps = [r["step"] for r in rows(whole.parent / "evaluations.csv")]
    assert steps == [str(s) for s in range(0, 901, 150)]

    real_evaluate = evaluation.evaluate

    def signalling_evaluate(policy, env, episodes, seed, **kwargs):
        if seed == 1 + 10_000 + 450:  # the evaluation at step 450: no checkpoint there
            signal.raise_signal(signal.SIGTERM)
        return real_evaluate(policy, env, episodes, seed, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate", signalling_evaluate)
    before = signal.getsignal(signal.SIGTERM)  # the default, or Ray's after a sweep test
    stopped = tmp_path / "signal"
    config = tiny(algo, **settings, out=str(stopped))
    with pytest.raises(RunStopped, match="SIGTERM") as error, run_files.stopping():
        algo.train(config, ds)
    monkeypatch.setattr(evaluation, "evaluate", real_evaluate)
    assert signal.getsignal(signal.SIGTERM) is before  # put back as it was
    # TD3 and SAC stop at the step of the signal; PPO after its rollout (150 steps a rollout)
    assert error.value.step == (600 if algo is ppo else 450)
    saved = torch.load(stopped / "checkpoint.pt", weights_only=True)
    assert saved["step"] == error.value.step and not (stopped / "done.json").exists()
    runs = [stopped]

    if algo is td3:  # a deadline already past: the first step is where it stops
        deadline = tmp_path / "until"
        with pytest.raises(RunStopped, match="--until") as error, run_files.stopping(until=1.0):
            algo.train(tiny(algo, **settings, out=str(deadline)), ds)
        assert error.value.step == 0
        runs.append(deadline)

    for run_dir in runs:
        algo.train(tiny(algo, **settings, out=str(run_dir)), ds, resume=True)
        a, b = rows(whole.parent / "evaluations.csv"), rows(run_dir / "evaluations.csv")
        assert [r["step"] for r in b] == steps, run_dir.name
        for x, y in zip(a, b):
            assert (x["returns"], x["episode_lengths"]) == (y["returns"], y["episode_lengths"])


def test_train_stopped_by_ctrl_c_says_how_to_go_on(tmp_path, monkeypatch, capsys):
    import shlex
    import signal

    real_evaluate = evaluation.evaluate

    def interrupting_evaluate(policy, env, episodes, seed, **kwargs):
        if seed == 1 + 10_000 + 300:
            signal.raise_signal(signal.SIGINT)
        return real_evaluate(policy, env, episodes, seed, **kwargs)

    monkeypatch.setattr(evaluation, "evaluate", interrupting_evaluate)
    common = ["--env", "Hopper-v4", "--total-timesteps", "600", "--eval-every", "300"]
    common += ["--checkpoint-every", "600", "--threads", "1", "--set", "learning_starts=300"]
    common += ["--no-progress"]
    argv = ["train", *common, "--method", "baseline", "--out", str(tmp_path), "--until", "+3h"]
    assert main(argv) == 75
    err = capsys.readouterr().err
    assert "stopped at step 300 (SIGINT); its checkpoint is written" in err
    assert "the same command with --resume goes on from there" in err
    monkeypatch.setattr(evaluation, "evaluate", real_evaluate)
    assert main([*argv, "--resume"]) == 0
    run_dir = tmp_path / "Hopper-v4__td3__baseline__seed1__learning_starts300"
    assert [r["step"] for r in rows(run_dir / "evaluations.csv")] == ["0", "300", "600"]
    assert "until" not in json.loads((run_dir / "config.json").read_text())

    # teacher train: the same, and the export command it prints works on the stopped run
    monkeypatch.setattr(evaluation, "evaluate", interrupting_evaluate)
    teacher_argv = ["teacher", "train", *common, "--out", str(tmp_path / "t"), "--best"]
    assert main(teacher_argv) == 75
    printed = capsys.readouterr().err.split("`")[1]
    assert printed.startswith("snapshotrl teacher export") and "--best" in printed
    monkeypatch.setattr(evaluation, "evaluate", real_evaluate)
    monkeypatch.chdir(tmp_path)
    assert main([*shlex.split(printed)[1:], "--episodes", "1"]) == 0
    assert json.loads((tmp_path / "teacher.json").read_text())["steps"] == 300
    with np.load(tmp_path / "teacher.buffer.npz") as sample:  # all 300 of its transitions
        assert sample["rewards"].shape == (300,)


def test_a_second_ctrl_c_does_not_wait_for_the_step():
    """The first Ctrl-C asks the loop to stop at its next step; a second one, while it has not
    (a long evaluation, the teacher's snapshots), interrupts at once, as without snapshotrl."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)  # Python's own
    try:
        with run_files.stopping():
            signal.raise_signal(signal.SIGINT)
            assert run_files.stop_asked()
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        assert not run_files.stop_asked()
    finally:
        signal.signal(signal.SIGINT, previous)


@pytest.mark.parametrize(
    "algo, samples", [(td3, True), (td3, False), (sac, True)], ids=["td3", "td3-no-samples", "sac"]
)
def test_jsrl_puts_the_teachers_roll_in_in_the_students_buffer(
    tmp_path, monkeypatch, algo, samples
):
    """JSRL as published: every roll-in step is in the replay buffer next to the student's
    own, counted in evaluations.csv's teacher_steps; the curriculum follows the combined
    policy's return from the first evaluation after learning starts."""
    from snapshotrl.algos.buffer import ReplayBuffer

    marker = 0.375  # the teacher's action, which the student's never is exactly
    added, rollins = [], []
    real_add, real_evaluate = ReplayBuffer.add, evaluation.evaluate

    def spy_add(self, obs, action, reward, next_obs, terminated):
        added.append(np.array(action, dtype=np.float32))
        return real_add(self, obs, action, reward, next_obs, terminated)

    def spy_evaluate(policy, env, episodes, seed, rollin=None):
        if rollin is not None:
            rollins.append((seed - 1 - 10_000, rollin[1]))
        return real_evaluate(policy, env, episodes, seed, rollin)

    moves = []
    real_observe = snapshotrl.JumpStart.observe_return

    def spy_observe(self, value):
        moved = real_observe(self, value)
        moves.append((moved, self.rollin_steps()))
        return moved

    monkeypatch.setattr(ReplayBuffer, "add", spy_add)
    monkeypatch.setattr(evaluation, "evaluate", spy_evaluate)
    monkeypatch.setattr(snapshotrl.JumpStart, "observe_return", spy_observe)
    config = tiny(
        algo,
        env_id="Hopper-v4",
        method="jsrl",
        jsrl_horizon=40,
        jsrl_stages=4,
        jsrl_teacher_samples=samples,
        jsrl_tolerance=0.999,  # any positive return passes: the curriculum must move
        eval_every=150,
        phase_steps=600,
        out=str(tmp_path),
    )
    algo.train(config, teacher=lambda obs: np.full(3, marker, np.float32))
    table = rows(tmp_path / "evaluations.csv")
    teacher_steps = [int(r["teacher_steps"]) for r in table]
    assert teacher_steps[0] > 0 and teacher_steps == sorted(teacher_steps)
    after = {teacher_steps[i] for i, r in enumerate(table) if int(r["step"]) >= 600}
    assert len(after) == 1  # no roll-ins after the phase
    from_teacher = sum(bool(np.all(a == marker)) for a in added)
    assert from_teacher == (teacher_steps[-1] if samples else 0)
    assert len(added) == TINY["total_timesteps"] + from_teacher
    # From learning_starts (300) to the phase's end (600): the first combined evaluation sets
    # the best return, the next passes it and moves the roll-in from 40 to 30 steps.
    assert rollins == [(300, 40), (450, 40)]
    assert moves == [(False, 40), (True, 30)]


def test_train_cli_jsrl_records_the_teachers_steps(tmp_path):
    out = tmp_path / "run"
    argv = ["train", "--env", "Hopper-v4", "--method", "jsrl", "--teacher", "builtin"]
    argv += ["--total-timesteps", "400", "--learning-starts", "200", "--eval-every", "200"]
    argv += ["--phase-steps", "300", "--jsrl-horizon", "50", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    (run_dir,) = out.iterdir()  # named as the sweep would name it
    assert run_dir.name == "Hopper-v4__td3__jsrl__seed1__h50__learning_starts200__phase300"
    table = rows(run_dir / "evaluations.csv")
    assert [r["step"] for r in table] == ["0", "200", "400"]
    assert all(int(r["teacher_steps"]) > 0 for r in table)
    config = json.loads((run_dir / "config.json").read_text())
    assert (config["jsrl_curriculum"], config["jsrl_teacher_samples"]) == ("return", True)


def test_fine_tuning_starts_from_the_model_and_says_so(tmp_path):
    from snapshotrl.teachers import builtin_teachers, export_checkpoint, load_teacher

    start = builtin_teachers("td3")["Hopper-v4"]
    teacher = load_teacher(start)
    config = td3.TD3Config(
        **{**TINY, "total_timesteps": 300}, init_from=str(start), out=str(tmp_path)
    )
    model = torch.load(td3.train(config), weights_only=True)  # 300 steps: all warm-up, no update
    assert model["steps"] == teacher.card["steps"] + 300
    earlier = torch.load(start, weights_only=True).get("trained_from")  # the history goes on
    assert model["trained_from"] == f"{start} ({teacher.card['steps']} steps" + (
        f"; {earlier})" if earlier else ")"
    )
    # Exported from its checkpoint, the model counts the steps it started from in, as its own do.
    exported = torch.load(export_checkpoint(tmp_path, tmp_path / "exported.pt"), weights_only=True)
    assert (exported["steps"], exported["trained_from"]) == (model["steps"], model["trained_from"])
    reloaded = load_teacher(tmp_path / "model.pt")
    for obs in np.random.default_rng(0).normal(size=(5, 11)):
        assert np.array_equal(reloaded.policy(obs), teacher.policy(obs)) and reloaded.value(
            obs
        ) == teacher.value(obs)
    # The warm-up acted with the loaded actor and exploration noise (0.1), not uniformly at random.
    buffer = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["buffer"]
    policy_actions = np.stack([teacher.policy(obs) for obs in buffer["obs"].numpy()])
    assert np.abs(buffer["actions"].numpy() - policy_actions).max() < 0.6


def test_sac_fine_tuning_goes_on_with_the_models_networks_and_entropy_coefficient(tmp_path):
    first = sac.train(tiny(sac, total_timesteps=600, out=str(tmp_path / "first")))
    saved = torch.load(first, weights_only=True)
    assert saved["log_alpha"].item() != 0.0  # autotuned away from alpha = 1
    config = tiny(sac, total_timesteps=300, init_from=str(first), out=str(tmp_path / "tuned"))
    tuned = torch.load(sac.train(config), weights_only=True)  # 300 steps: warm-up, no update
    assert tuned["steps"] == 600 + 300 and tuned["trained_from"] == f"{first} (600 steps)"
    assert tuned["log_alpha"].item() == saved["log_alpha"].item()
    for name in ("actor", "qf1", "qf2"):
        for key, value in saved[name].items():
            assert torch.equal(tuned[name][key], value), (name, key)
    # The warm-up acted with the loaded actor (its samples), not with the uniform draws a run
    # from scratch of the same seed makes.
    sac.train(tiny(sac, total_timesteps=300, out=str(tmp_path / "scratch")))
    actions = {
        run: torch.load(tmp_path / run / "checkpoint.pt", weights_only=True)["buffer"]["actions"]
        for run in ("tuned", "scratch")
    }
    assert not torch.isclose(actions["tuned"][:300], actions["scratch"][:300]).any()
    # Without autotune, a model keeps the coefficient it used: alpha, not the idle log_alpha.
    fixed = sac.train(tiny(sac, total_timesteps=300, autotune=False, out=str(tmp_path / "fixed")))
    assert torch.load(fixed, weights_only=True)["log_alpha"].item() == pytest.approx(np.log(0.2))


@pytest.mark.parametrize("algo", [td3, sac])
def test_a_run_going_on_from_a_model_starts_with_a_sample_of_its_runs_buffer(tmp_path, algo):
    first = tmp_path / "first"
    algo.train(tiny(algo, total_timesteps=600, seed=4, out=str(first)))
    argv = ["teacher", "export", str(first), "--best", "--buffer", "250", "--episodes", "1"]
    assert main([*argv, "--out", str(tmp_path / "part1.pt")]) == 0
    sample = tmp_path / "part1.buffer.npz"
    old = torch.load(first / "checkpoint.pt", weights_only=True)["buffer"]
    with np.load(sample) as data:
        assert str(data["env_id"]) == "Hopper-v4" and data["obs"].dtype == np.float16
        drawn = data["obs"].astype(np.float32)
    # 250 distinct transitions of the 600, each one of the buffer's rows (to float16's precision)
    distance = np.abs(drawn[:, None, :] - old["obs"].numpy()[None, :, :]).max(axis=2)
    rows_found = distance.argmin(axis=1)
    assert np.allclose(distance.min(axis=1), 0.0, atol=0.02)
    assert (np.diff(rows_found) > 0).all()  # 250 distinct rows, oldest first

    part2 = tmp_path / "part2"
    settings = {"init_from": str(tmp_path / "part1.pt"), "init_buffer": str(sample)}
    algo.train(tiny(algo, total_timesteps=300, seed=4, out=str(part2), **settings))
    buffer = torch.load(part2 / "checkpoint.pt", weights_only=True)["buffer"]
    assert buffer["size"] == 250 + 300
    assert np.allclose(buffer["obs"][:250].numpy(), drawn)  # the sample first, oldest first
    # Extended on resume, the run goes on with its checkpoint's buffer, not the sample again.
    algo.train(tiny(algo, total_timesteps=600, seed=4, out=str(part2), **settings), resume=True)
    buffer = torch.load(part2 / "checkpoint.pt", weights_only=True)["buffer"]
    assert buffer["size"] == 250 + 600
    assert json.loads((part2 / "config.json").read_text())["init_buffer"] == str(sample)


def test_buffer_samples_keep_values_beyond_float16_and_hold_at_most_the_buffer(tmp_path):
    from snapshotrl.algos.buffer import ReplayBuffer, read_sample, write_sample

    buffer = ReplayBuffer(10, obs_dim=2, act_dim=1)
    for i in range(4):
        buffer.add([i, 1e6 + i], [0.5], 0.25 * i, [i + 1, 2e6], 0.0)
    path = tmp_path / "s.buffer.npz"
    assert write_sample(buffer.state_dict(), path, 100, "Pendulum-v1") == 4
    arrays = read_sample(path, "Pendulum-v1", obs_dim=2, act_dim=1)
    assert np.array_equal(arrays["obs"], buffer.arrays["obs"][:4])  # float32 kept: 1e6 > 65504
    assert np.array_equal(arrays["rewards"], [0.0, 0.25, 0.5, 0.75])
    with np.load(path) as data:
        assert data["obs"].dtype == np.float32 and data["rewards"].dtype == np.float16
    with pytest.raises(ValueError, match="empty"):
        write_sample(ReplayBuffer(5, 2, 1).state_dict(), path, 3, "Pendulum-v1")

    # From a full buffer that went round: its newest 5, oldest first; into a smaller buffer,
    # the newest of them.
    wrapped = ReplayBuffer(5, obs_dim=1, act_dim=1)
    for i in range(8):
        wrapped.add([i], [0.0], i, [i + 1], 0.0)
    assert write_sample(wrapped.state_dict(), path, 5, "Pendulum-v1") == 5
    arrays = read_sample(path, "Pendulum-v1", obs_dim=1, act_dim=1)
    assert arrays["rewards"].tolist() == [3, 4, 5, 6, 7]
    small = ReplayBuffer(3, obs_dim=1, act_dim=1)
    small.extend(arrays)
    assert sorted(small.arrays["rewards"].tolist()) == [5, 6, 7] and small.size == 3


def _sample_file(path, **changes):
    arrays = {
        "env_id": np.array("Hopper-v4"),
        "obs": np.zeros((3, 11), np.float16),
        "actions": np.zeros((3, 3), np.float16),
        "rewards": np.zeros(3, np.float16),
        "next_obs": np.zeros((3, 11), np.float16),
        "terminated": np.zeros(3, np.float16),
    }
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"env_id": np.array("Walker2d-v4")}, "transitions of Walker2d-v4, not of Hopper-v4"),
        ({"env_id": np.array(["Hopper-v4"])}, "transitions of \\['Hopper-v4'\\], not of"),
        ({"rewards": np.float16(1.0)}, "holds no transitions \\(rewards \\(\\)\\)"),
        ({"rewards": np.zeros(0, np.float16)}, "holds no transitions"),
        (
            {"obs": np.zeros((3, 17), np.float16)},
            "obs is float16 \\(3, 17\\), not float \\(3, 11\\)",
        ),
        ({"actions": np.zeros((3, 3), np.int64)}, "actions is int64"),
        ({"rewards": np.array([0.0, np.nan, 1.0])}, "rewards holds values that are not finite"),
        ({"terminated": None}, "not a replay-buffer sample \\(KeyError: .terminated"),
        (
            {"obs": np.array([None] * 3, dtype=object)},
            "not a replay-buffer sample \\(ValueError: Object arrays",
        ),
        ("text", "not a replay-buffer sample"),
        ("missing", "init_buffer: no file at"),
    ],
)
def test_buffer_samples_that_do_not_fit_are_refused_in_one_line(tmp_path, capsys, changes, message):
    path = tmp_path / "s.buffer.npz"
    if changes == "text":
        path.write_text("not a sample")
    elif changes != "missing":
        _sample_file(path, **changes)
    argv = ["teacher", "train", "--env", "Hopper-v4", "--total-timesteps", "300"]
    argv += ["--init-buffer", str(path), "--out", str(tmp_path / "run")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(message, err) and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "run").exists()  # refused before its directory was made
    config = tiny(td3, total_timesteps=300, init_buffer=str(path), out=str(tmp_path / "api"))
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        td3.train(config)  # the same check in the training code, for callers of the API


def test_buffers_are_exported_from_td3_and_sac_runs_only(tmp_path, capsys):
    ppo.train(tiny(ppo, out=str(tmp_path / "ppo")))
    argv = ["teacher", "export", str(tmp_path / "ppo"), "--best", "--buffer", "10"]
    assert main([*argv, "--out", str(tmp_path / "p.pt")]) == 2
    assert "ppo run: only TD3 and SAC runs keep a replay buffer" in capsys.readouterr().err
    assert not (tmp_path / "p.pt").exists() and not (tmp_path / "p.buffer.npz").exists()
    # given both as the flag and with --set: refused, as any setting is
    argv = ["teacher", "train", "--env", "Hopper-v4", "--init-buffer", "a.npz"]
    assert main([*argv, "--set", 'init_buffer="b.npz"', "--out", str(tmp_path / "u")]) == 2
    assert "init_buffer given both as a flag and with --set" in capsys.readouterr().err
    argv = ["teacher", "train", "--algo", "ppo", "--env", "Hopper-v4", "--init-buffer", "x.npz"]
    assert main([*argv, "--out", str(tmp_path / "t")]) == 2
    assert "--init-buffer is for TD3 and SAC, not ppo" in capsys.readouterr().err


@pytest.mark.parametrize(
    "env_id, source, message",
    [
        ("Walker2d-v4", "Hopper-v4", "trained on Hopper-v4, not Walker2d-v4"),
        ("Hopper-v4", "sac", "holds a sac model, not a td3 one"),
        ("Hopper-v4", "missing", "no model at"),
        ("Hopper-v4", "text", "not a readable model"),
    ],
)
def test_fine_tuning_refuses_models_that_do_not_fit(tmp_path, env_id, source, message):
    from snapshotrl.teachers import builtin_teachers

    if source == "sac":
        path = sac.train(tiny(sac, total_timesteps=300, out=str(tmp_path / "sac")))
    elif source == "text":
        path = tmp_path / "model.pt"
        path.write_text("not a model")
    else:
        path = builtin_teachers("td3").get(source, tmp_path / "missing.pt")
    with pytest.raises((ValueError, FileNotFoundError), match=message):
        td3.train(
            td3.TD3Config(
                **{**TINY, "total_timesteps": 300},
                env_id=env_id,
                init_from=str(path),
                out=str(tmp_path / "run"),
            )
        )


def test_resume_refuses_changed_settings(tmp_path):
    settings = {"env_id": "Hopper-v4", **TINY, "total_timesteps": 300}
    td3.train(td3.TD3Config(**settings, out=str(tmp_path)))
    with pytest.raises(ValueError, match="learning_rate"):
        td3.train(td3.TD3Config(**settings, learning_rate=1e-3, out=str(tmp_path)), resume=True)


def test_a_run_keeps_its_snapshots_and_refuses_others_on_resume(tmp_path, teacher_data):
    settings = {"env_id": "Hopper-v4", "method": "srl", **TINY, "total_timesteps": 300}
    run_dir = run("td3", settings, snapshots=str(teacher_data), out=str(tmp_path))
    assert (run_dir / "snapshots.npz").read_bytes() == teacher_data.read_bytes()
    other = tmp_path / "other.npz"
    snapshotrl.collect(
        "Hopper-v4", lambda o: np.zeros(3), episodes=1, every=5, value_fn=lambda o: 0.0
    ).save(other)
    with pytest.raises(ValueError, match="started with other snapshots"):
        run(
            "td3",
            {**settings, "total_timesteps": 600},
            snapshots=str(other),
            out=str(tmp_path),
            resume=True,
        )
    run(
        "td3", {**settings, "total_timesteps": 600}, out=str(tmp_path), resume=True
    )  # keeps its own
    assert [r["step"] for r in rows(run_dir / "evaluations.csv")] == ["0", "300", "600"]


def test_a_longer_resumed_run_keeps_its_replay_buffer_in_order(tmp_path):
    config = td3.TD3Config(
        **{**TINY, "total_timesteps": 300, "buffer_size": 200}, out=str(tmp_path)
    )
    td3.train(config)  # the buffer wrapped around: 300 transitions in 200 slots
    state = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["buffer"]
    assert state["size"] == 200 and state["position"] == 100
    td3.train(
        td3.TD3Config(**{**TINY, "total_timesteps": 600, "buffer_size": 200}, out=str(tmp_path)),
        resume=True,
    )
    assert [r["step"] for r in rows(tmp_path / "evaluations.csv")] == ["0", "300", "600"]


def test_a_run_is_evaluated_at_its_end_and_can_be_extended_not_shortened(tmp_path):
    settings = {
        "env_id": "Hopper-v4",
        **TINY,
        "total_timesteps": 400,
    }  # not a multiple of eval_every
    td3.train(td3.TD3Config(**settings, out=str(tmp_path)))
    assert [r["step"] for r in rows(tmp_path / "evaluations.csv")] == ["0", "300", "400"]
    with pytest.raises(ValueError, match="cannot shorten"):
        td3.train(
            td3.TD3Config(**{**settings, "total_timesteps": 300}, out=str(tmp_path)), resume=True
        )
    assert json.loads((tmp_path / "config.json").read_text())["total_timesteps"] == 400  # untouched
    td3.train(td3.TD3Config(**{**settings, "total_timesteps": 600}, out=str(tmp_path)), resume=True)
    assert [r["step"] for r in rows(tmp_path / "evaluations.csv")] == ["0", "300", "400", "600"]


def test_a_resume_under_other_code_keeps_the_versions_the_run_started_with(tmp_path, monkeypatch):
    settings = {"env_id": "Hopper-v4", **TINY, "total_timesteps": 300}
    td3.train(td3.TD3Config(**settings, out=str(tmp_path)))
    started = json.loads((tmp_path / "versions.json").read_text())
    assert isinstance(started["cpu"], str)  # a seed's curve is the same on its kind of CPU only
    td3.train(td3.TD3Config(**{**settings, "total_timesteps": 600}, out=str(tmp_path)), resume=True)
    assert (
        json.loads((tmp_path / "versions.json").read_text()) == started
    )  # same code: nothing to add
    newer = {**started, "snapshotrl_commit": "0123abc"}
    monkeypatch.setattr(run_files, "versions", lambda: newer)
    for total in (900, 1200):  # the same newer code twice is recorded once
        td3.train(
            td3.TD3Config(**{**settings, "total_timesteps": total}, out=str(tmp_path)), resume=True
        )
    assert json.loads((tmp_path / "versions.json").read_text()) == {
        **started,
        "resumed_with": [newer],
    }


def test_ppo_refuses_a_new_length_on_resume(tmp_path):
    ppo.train(tiny(ppo, env_id="Pendulum-v1", total_timesteps=300, out=str(tmp_path)))
    with pytest.raises(ValueError, match="total_timesteps"):
        ppo.train(
            tiny(ppo, env_id="Pendulum-v1", total_timesteps=600, out=str(tmp_path)), resume=True
        )


def test_methods_with_snapshots_need_them(tmp_path):
    with pytest.raises(ValueError, match="needs --teacher or --snapshots"):
        run("td3", {"env_id": "Hopper-v4", "method": "s3rl", **TINY}, out=str(tmp_path))


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--env", "NoSuchEnv-v9", "--method", "baseline"], "NoSuchEnv"),
        (["train", "--env", "Hopper-v4", "--method", "magic"], "unknown method 'magic'"),
        (
            ["train", "--env", "Walker2d-v4", "--teacher", "{model}"],
            "trained on Hopper-v4, not Walker2d-v4",
        ),
        (
            ["train", "--env", "Hopper-v4", "--teacher", "{garbage}"],
            "not a readable snapshotrl model",
        ),
        (
            ["collect", "--env", "Hopper-v4", "--teacher", "{garbage}", "--out", "{tmp}/x.npz"],
            "not a readable",
        ),
        (
            [
                "teacher",
                "train",
                "--env",
                "Hopper-v4",
                "--algo",
                "ppo",
                "--set",
                "learning_starts=5",
                "--out",
                "{tmp}/p",
            ],
            "ppo has no setting learning_starts",
        ),
    ],
)
def test_cli_errors_are_one_line(tmp_path, capsys, argv, message):
    model = td3.train(td3.TD3Config(**{**TINY, "total_timesteps": 300}, out=str(tmp_path / "t")))
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"\x00" * 64)
    argv = [a.format(model=model, garbage=garbage, tmp=tmp_path) for a in argv]
    assert main([*argv, "--out", str(tmp_path / "runs")] if argv[0] == "train" else argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


@pytest.mark.parametrize("flag", ["--total-timesteps=0", "--total-timesteps=-5", "--eval-every=0"])
def test_cli_refuses_non_positive_counts(capsys, flag):
    with pytest.raises(SystemExit) as exit_:
        main(["train", "--env", "Hopper-v4", flag])
    assert exit_.value.code == 2 and "positive integer" in capsys.readouterr().err


def test_cli_collect_and_teacher_train(tmp_path, capsys):
    teacher_dir = tmp_path / "teacher"
    assert (
        main(
            [
                "teacher",
                "train",
                "--env",
                "Hopper-v4",
                "--total-timesteps",
                "300",
                "--set",
                "learning_starts=200",
                "--eval-every",
                "300",
                "--no-progress",
                "--out",
                str(teacher_dir),
            ]
        )
        == 0
    )
    card = json.loads((teacher_dir / "model.json").read_text())
    assert card["env_id"] == "Hopper-v4" and card["eval_episodes"] == 10 and card["steps"] == 300
    out = tmp_path / "ds.npz"
    assert (
        main(
            [
                "collect",
                "--env",
                "Hopper-v4",
                "--teacher",
                str(teacher_dir / "model.pt"),
                "--episodes",
                "2",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    ds = snapshotrl.SnapshotDataset.load(out)
    assert ds.values is not None and np.isfinite(ds.values).all()
    assert ds.metadata["collection"]["teacher"] == str(teacher_dir / "model.pt")


def test_sac_runs_and_its_model_is_a_teacher(tmp_path):
    from snapshotrl.teachers import load_teacher

    model = sac.train(
        sac.SACConfig(env_id="Pendulum-v1", **{**TINY, "total_timesteps": 600}, out=str(tmp_path))
    )
    assert [int(r["step"]) for r in rows(tmp_path / "evaluations.csv")] == [0, 300, 600]
    teacher = load_teacher(model, env_id="Pendulum-v1")
    obs = np.array([1.0, 0.0, 0.0])
    assert teacher.algorithm == "sac" and np.array_equal(teacher.policy(obs), teacher.policy(obs))
    assert np.isfinite(teacher.value(obs))


def test_ppo_runs_and_its_model_is_a_teacher_with_its_normalisation(tmp_path):
    from snapshotrl.teachers import load_teacher

    model = ppo.train(tiny(ppo, env_id="Pendulum-v1", total_timesteps=600, out=str(tmp_path)))
    teacher = load_teacher(model, env_id="Pendulum-v1")
    saved = torch.load(model, weights_only=True)
    assert saved["obs_rms"]["count"] > 600  # the statistics went with the model
    obs = np.array([1.0, 0.0, 0.0])
    assert (
        teacher.algorithm == "ppo"
        and np.isfinite(teacher.value(obs))
        and teacher.policy(obs).shape == (1,)
    )


@pytest.mark.parametrize("algo", [td3, sac], ids=["td3", "sac"])
def test_td3_and_sac_bootstrap_through_stt_and_the_phase_end(tmp_path, monkeypatch, algo):
    """A transition cut by STT or by the end of the phase is stored as not terminal (its target
    bootstraps); only the env's own terminations stop it."""
    from snapshotrl.algos.buffer import ReplayBuffer

    stored, real_add = [], ReplayBuffer.add
    monkeypatch.setattr(
        ReplayBuffer,
        "add",
        lambda self, o, a, r, n, terminated: (
            stored.append(terminated) or real_add(self, o, a, r, n, terminated)
        ),
    )
    ends = []
    real_step = snapshotrl.SnapshotReset.step

    def step(self, action):
        result = real_step(self, action)
        ends.append(result[2:4])
        return result

    monkeypatch.setattr(snapshotrl.SnapshotReset, "step", step)
    config = tiny(
        algo,
        env_id="Pendulum-v1",  # never terminates: every cut is a truncation
        method="baseline+stt",
        truncate=7,
        phase_steps=450,
        total_timesteps=600,
        out=str(tmp_path),
    )
    algo.train(config)
    assert sum(truncated for _, truncated in ends) >= 450 // 7  # STT cuts, and the phase end
    assert len(stored) == 600 and not any(stored)


def test_ppo_bootstraps_truncated_episodes(tmp_path, monkeypatch):
    """With STT every 10 steps and no terminations, each truncation adds gamma * V(final obs)
    to the reward the rollout keeps: with V fixed at 1000, exactly those rewards are about
    990 (the others are normalised and clipped to [-10, 10])."""
    added, kept = [], []
    real = ppo.Agent.numpy_forward
    real_gae = ppo.advantages_and_returns

    def spy(self):
        act, value, mean = real(self)
        return act, lambda obs: added.append(obs.shape) or np.float32(1000.0), mean

    def spy_gae(rewards, *args):
        kept.append(np.array(rewards))
        return real_gae(rewards, *args)

    monkeypatch.setattr(ppo.Agent, "numpy_forward", spy)
    monkeypatch.setattr(ppo, "advantages_and_returns", spy_gae)
    ppo.train(
        tiny(
            ppo,
            env_id="Pendulum-v1",
            total_timesteps=300,
            eval_every=300,
            out=str(tmp_path),
            method="baseline+stt",
            truncate=10,
            phase_steps=300,
        )
    )
    rollouts = 300 // PPO_TINY["num_steps"]
    assert len(added) == 300 // 10 + rollouts  # one per truncation, plus one per rollout's end
    rewards = np.concatenate(kept)
    cut = np.zeros(300, bool)
    cut[9::10] = True  # the 10th step of each episode
    np.testing.assert_allclose(rewards[cut], 990.0, atol=10.0)
    assert np.all(np.abs(rewards[~cut]) <= 10.0)


@pytest.mark.parametrize("mode, obs_count", [("update", 632), ("frozen", 302)])
def test_ppo_phase_normalisation_frozen_counts_real_episodes_only(tmp_path, mode, obs_count):
    """Pendulum (never terminates, 200-step limit), STT every 10 steps for 300 steps, 600 in
    all. Every step and reset observes: 600 steps + 32 resets (the first, 30 after phase
    episodes, one at step 500). Frozen leaves out the 30 phase episodes, so only the real
    episodes after weaning count: their 2 resets and 300 steps (and 300 returns)."""
    config = tiny(
        ppo,
        env_id="Pendulum-v1",
        total_timesteps=600,
        method="baseline+stt",
        truncate=10,
        phase_steps=300,
        phase_normalisation=mode,
        out=str(tmp_path / mode),
    )
    saved = torch.load(ppo.train(config), weights_only=True)
    assert saved["obs_rms"]["count"] == pytest.approx(1e-4 + obs_count, abs=1e-9)
    assert saved["return_rms"]["count"] == pytest.approx(1e-4 + (600 if mode == "update" else 300))
    if mode == "frozen":  # the option names the run's variant, and changes nothing without a phase
        from snapshotrl.sweep import variant_tag

        assert variant_tag("ppo", {"method": "s3rl", "phase_normalisation": mode}) == "norm-frozen"
        assert variant_tag("ppo", {"method": "baseline", "phase_normalisation": mode}) == ""
        runs = {
            m: ppo.train(
                tiny(ppo, env_id="Pendulum-v1", phase_normalisation=m, out=str(tmp_path / m / "b"))
            )
            for m in ("update", "frozen")
        }
        a, b = (torch.load(path, weights_only=True) for path in runs.values())
        for name in ("agent", "obs_rms", "return_rms"):
            for key, value in a[name].items():
                assert torch.equal(torch.as_tensor(value), torch.as_tensor(b[name][key])), key


def test_a_run_being_trained_cannot_be_trained_by_a_second_process(tmp_path):
    import subprocess
    import sys

    files = run_files.RunFiles(tmp_path / "run", td3.TD3Config(), "td3", resume=False)
    second = subprocess.run(
        [
            sys.executable,
            "-c",
            (
                "from snapshotrl.algos import run_files, td3\n"
                f"run_files.RunFiles({str(tmp_path / 'run')!r}, td3.TD3Config(), 'td3', resume=True)"
            ),
        ],
        capture_output=True,
        text=True,
    )
    assert second.returncode != 0 and "being trained by another process" in second.stderr
    files.close()  # the run ends: now it can be resumed elsewhere
    third = subprocess.run(
        [
            sys.executable,
            "-c",
            (
                "from snapshotrl.algos import run_files, td3\n"
                f"run_files.RunFiles({str(tmp_path / 'run')!r}, td3.TD3Config(), 'td3', resume=True)"
            ),
        ],
        capture_output=True,
        text=True,
    )
    assert third.returncode == 0, third.stderr


def test_a_run_off_a_terminal_prints_a_progress_line_now_and_then(tmp_path, monkeypatch, capsys):
    from snapshotrl.algos import run_files

    monkeypatch.setattr(run_files.Progress, "LINE_EVERY", 0.0)  # every time it may: at once
    td3.train(
        td3.TD3Config(**{**TINY, "total_timesteps": 300, "progress": True}, out=str(tmp_path / "r"))
    )
    lines = [line for line in capsys.readouterr().err.splitlines() if "steps/s" in line]
    assert lines and "/300 steps" in lines[-1] and "to go" in lines[-1]


def test_a_resumed_runs_progress_line_shows_its_last_evaluation_not_nan(
    tmp_path, monkeypatch, capsys
):
    from snapshotrl.algos import run_files

    monkeypatch.setattr(run_files.Progress, "LINE_EVERY", 0.0)
    settings = {**TINY, "total_timesteps": 400}
    td3.train(td3.TD3Config(**settings, out=str(tmp_path)))
    last = float(rows(tmp_path / "evaluations.csv")[-1]["return_mean"])
    capsys.readouterr()
    longer = {**settings, "total_timesteps": 600, "progress": True}
    td3.train(td3.TD3Config(**longer, out=str(tmp_path)), resume=True)
    lines = [line for line in capsys.readouterr().err.splitlines() if "steps/s" in line]
    assert lines and f"last evaluation {last:.0f}," in lines[0] and "nan" not in lines[0]


@pytest.mark.parametrize("algo", [td3, sac, ppo], ids=["td3", "sac", "ppo"])
def test_tensorboard_gets_cleanrls_tags(tmp_path, monkeypatch, algo):
    tags = set()
    real = run_files.RunFiles.scalar
    monkeypatch.setattr(
        run_files.RunFiles,
        "scalar",
        lambda self, name, value, step: (tags.add(name), real(self, name, value, step)),
    )
    algo.train(tiny(algo, out=str(tmp_path / "r")))
    expected = {
        td3: {
            "losses/qf1_values",
            "losses/qf2_values",
            "losses/qf1_loss",
            "losses/qf2_loss",
            "losses/qf_loss",
            "losses/actor_loss",
        },
        sac: {
            "losses/qf1_values",
            "losses/qf1_loss",
            "losses/qf_loss",
            "losses/actor_loss",
            "losses/alpha",
            "losses/alpha_loss",
        },
        ppo: {
            "losses/value_loss",
            "losses/policy_loss",
            "losses/entropy",
            "losses/old_approx_kl",
            "losses/approx_kl",
            "losses/clipfrac",
            "losses/explained_variance",
            "charts/learning_rate",
        },
    }[algo]
    assert expected | {"charts/episodic_return", "charts/episodic_length", "charts/SPS"} <= tags, (
        tags
    )


def test_track_logs_to_weights_and_biases_as_cleanrl_does(tmp_path, monkeypatch):
    import sys
    import types

    calls = {}
    fake = types.ModuleType("wandb")
    fake.init = lambda **kwargs: (
        calls.setdefault("init", kwargs)
        and types.SimpleNamespace(finish=lambda: calls.setdefault("finish", True))
    )
    monkeypatch.setitem(sys.modules, "wandb", fake)
    td3.train(
        tiny(
            td3,
            total_timesteps=300,
            track=True,
            out=str(tmp_path / "Hopper-v4__td3__baseline__seed1"),
        )
    )
    config = calls["init"]["config"]
    assert (config["env_id"], config["exp_name"], config["seed"]) == (
        "Hopper-v4",
        "td3_baseline",
        1,
    )
    assert (
        calls["init"]["sync_tensorboard"]
        and calls["init"]["project"] == "snapshotrl"
        and calls["finish"]
    )


def test_track_without_wandb_is_one_line_before_anything_is_written(tmp_path, capsys, monkeypatch):
    import importlib.util

    from snapshotrl.cli import main

    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a)
    )
    real = importlib.machinery.PathFinder.find_spec
    argv = [
        "train",
        "--env",
        "Pendulum-v1",
        "--method",
        "baseline",
        "--track",
        "--out",
        str(tmp_path / "runs"),
    ]
    assert main(argv) == 2
    assert "pip install wandb" in capsys.readouterr().err and not (tmp_path / "runs").exists()


def test_threads_limit_numpy_blas_as_well_as_torch():
    """--threads N: N torch threads and N BLAS threads for numpy (whose products the CPU's PPO
    update uses); 0 leaves both as they were."""
    import threadpoolctl

    from snapshotrl.algos.torch_utils import set_up_torch

    def blas_threads() -> set[int]:
        return {
            pool["num_threads"]
            for pool in threadpoolctl.threadpool_info()
            if pool["user_api"] == "blas"
        }

    before_torch, before_blas = torch.get_num_threads(), blas_threads()
    try:
        set_up_torch(ppo.PPOConfig(threads=0))
        assert (torch.get_num_threads(), blas_threads()) == (before_torch, before_blas)
        set_up_torch(ppo.PPOConfig(threads=2))
        assert torch.get_num_threads() == 2 and blas_threads() == {2}
        set_up_torch(ppo.PPOConfig(threads=1))
        assert torch.get_num_threads() == 1 and blas_threads() == {1}
    finally:
        torch.set_num_threads(before_torch)
        threadpoolctl.threadpool_limits(min(before_blas), user_api="blas")
