"""JumpStart (the jsrl method): the teacher's roll-in, its curriculum, statistics, checkpoints."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import snapshotrl
from snapshotrl import JumpStart
from snapshotrl.demo import LinearPolicy


class CountingTeacher:
    def __init__(self, env: gym.Env) -> None:
        self.policy = LinearPolicy(env, seed=0)
        self.calls = 0

    def __call__(self, obs):
        self.calls += 1
        return self.policy(obs)


def test_the_student_takes_over_exactly_where_the_teacher_stops():
    env = gym.make("Hopper-v4")
    teacher = CountingTeacher(env)
    wrapped = JumpStart(gym.make("Hopper-v4"), teacher, horizon=15, stages=3, phase_steps=300)
    obs, info = wrapped.reset(seed=7)
    assert info["jump_start"]["steps"] == 15 == teacher.calls

    # The same seed and the teacher's 15 actions by hand reach the same state, bit for bit.
    expected, _ = env.reset(seed=7)
    total = 0.0
    for _ in range(15):
        expected, reward, *_ = env.step(teacher.policy(expected))
        total += float(reward)
    np.testing.assert_array_equal(obs, expected)
    assert info["jump_start"]["teacher_return"] == pytest.approx(total)
    assert wrapped.total_steps == 0  # the teacher's steps are not the student's
    assert wrapped.unwrapped.data.time > 0


def test_the_roll_in_shrinks_stage_by_stage_and_ends_with_the_phase():
    wrapped = JumpStart(
        gym.make("Pendulum-v1"),
        lambda obs: np.zeros(1),
        horizon=90,
        stages=3,
        phase_steps=300,
        curriculum="steps",
    )
    assert [wrapped.rollin_steps(s) for s in (0, 99, 100, 199, 200, 299, 300, 10_000)] == [
        90,
        90,
        60,
        60,
        30,
        30,
        0,
        0,
    ]
    assert JumpStart(gym.make("Pendulum-v1"), lambda o: np.zeros(1)).horizon == 100  # half of 200
    # Pendulum's 200-step limit counts the roll-in: the student gets the rest of the episode.
    obs, info = wrapped.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        *_, truncated, info = wrapped.step(np.zeros(1))
        steps += 1
    assert (
        steps == 200 - 90
        and info["phase_episode"]["l"] == 110
        and info["phase_episode"]["teacher_steps"] == 90
    )


def test_phase_episodes_are_kept_apart_from_real_ones():
    inner = gym.wrappers.RecordEpisodeStatistics(gym.make("Pendulum-v1"))
    wrapped = JumpStart(inner, lambda obs: np.zeros(1), horizon=50, stages=1, phase_steps=160)
    wrapped.reset(seed=0)
    records = []
    for _ in range(160 + 200):
        _, _, terminated, truncated, info = wrapped.step(np.zeros(1))
        if terminated or truncated:
            records.append(info)
            wrapped.reset()
    first, second = records[0], records[1]
    # Episode 1: 50 teacher steps + 150 student steps; episode 2 is cut where the phase ends (at 160).
    assert "episode" not in first and first["phase_episode"]["l"] == 150
    assert first["phase_episode"]["inner"]["l"] == 200
    assert first["phase_episode"]["inner"]["r"] == pytest.approx(
        first["phase_episode"]["r"] + first["phase_episode"]["teacher_return"], rel=1e-6
    )
    assert second["phase_episode"]["l"] == 10
    assert (
        "phase_episode" not in records[2] and records[2]["episode"]["l"] == 200
    )  # after the phase: plain


def test_in_phase_episode_says_which_episodes_are_reported_apart():
    wrapped = JumpStart(
        gym.make("Pendulum-v1"), lambda obs: np.zeros(1), horizon=50, phase_steps=460
    )
    wrapped.reset(seed=0)
    flags, reported = [], []
    for _ in range(460 + 400):
        flag = wrapped.in_phase_episode
        _, _, terminated, truncated, info = wrapped.step(np.zeros(1))
        assert wrapped.in_phase_episode == flag  # it changes at resets only
        if terminated or truncated:
            flags.append(flag)
            reported.append("phase_episode" in info)
            wrapped.reset()
    assert flags == reported == [True, True, True, False, False]


def test_a_teacher_that_falls_during_the_roll_in_leaves_a_plain_start():
    falling = JumpStart(
        gym.make("Hopper-v4"), lambda obs: np.ones(3), horizon=400, phase_steps=1000
    )
    obs, info = falling.reset(seed=0)
    assert info["jump_start"]["steps"] == 0
    assert falling.unwrapped.data.time == 0.0  # a fresh reset, not the fallen state


def test_state_dict_resumes_the_curriculum_and_the_episode():
    make = lambda: JumpStart(
        gym.make("Pendulum-v1"), lambda obs: np.zeros(1), horizon=40, phase_steps=500
    )  # noqa: E731
    a = make()
    a.reset(seed=0)
    for _ in range(30):
        a.step(np.zeros(1))
    b = make()
    b.load_state_dict(a.state_dict())
    assert b.state_dict() == a.state_dict() and b.rollin_steps() == a.rollin_steps()


@pytest.mark.parametrize(
    "bad", [{"horizon": 0}, {"horizon": 200}, {"stages": 0}, {"phase_steps": -1}]
)
def test_bad_settings_fail_clearly(bad):
    with pytest.raises(
        ValueError, match="horizon|student" if "horizon" in bad else next(iter(bad))
    ):
        JumpStart(gym.make("Pendulum-v1"), lambda obs: np.zeros(1), **bad)
    with pytest.raises(TypeError, match="policy"):
        JumpStart(gym.make("Pendulum-v1"), "builtin")


def test_jsrl_is_a_method_everywhere():
    assert "jsrl" in snapshotrl.METHODS and "jsrl" not in snapshotrl.ABLATION
    assert snapshotrl.method_settings("jsrl") == {"jump_start": True}


def test_the_roll_in_hands_over_its_transitions_for_the_replay_buffer():
    """JSRL puts the teacher's samples in the buffer: reset() lists each roll-in step, in
    order, ending where the student starts; actions as the env applied them (clipped)."""
    wild = lambda obs: np.full(3, 5.0)  # noqa: E731  out of Hopper's [-1, 1]: falls soon
    steady = CountingTeacher(gym.make("Hopper-v4"))
    for teacher in (steady, wild):
        wrapped = JumpStart(gym.make("Hopper-v4"), teacher, horizon=30, stages=3, phase_steps=90)
        obs, info = wrapped.reset(seed=3)
        transitions = info["jump_start"]["transitions"]
        if teacher is steady:
            assert len(transitions) == 30 == info["jump_start"]["steps"] == wrapped.teacher_steps
            np.testing.assert_array_equal(transitions[-1][3], obs)  # the student starts there
        else:  # fell in the roll-in: its steps are still samples (and counted), ending terminal
            assert info["jump_start"]["steps"] == 0 and 0 < len(transitions) < 30
            assert transitions[-1][4] and wrapped.teacher_steps == len(transitions)
            assert np.all(np.stack([t[1] for t in transitions]) == 1.0)
        for (_, _, _, next_obs, terminated, _), (o, *_) in zip(transitions, transitions[1:]):
            np.testing.assert_array_equal(next_obs, o)
            assert not terminated
    # Without teacher samples nothing is handed over, and the steps are still counted.
    quiet = JumpStart(gym.make("Hopper-v4"), steady, horizon=30, teacher_samples=False)
    _, info = quiet.reset(seed=3)
    assert "transitions" not in info["jump_start"] and quiet.teacher_steps == 30


def test_the_return_curriculum_moves_on_by_jsrls_rule():
    """Next stage when the combined policy's return reaches best - tolerance * |best|."""
    jump = JumpStart(
        gym.make("Pendulum-v1"),
        lambda obs: np.zeros(1),
        horizon=90,
        stages=3,
        phase_steps=10_000,
        curriculum="return",
        tolerance=0.1,
    )
    assert jump.rollin_steps() == 90 and jump.rollin_steps(9_999) == 90  # not by steps
    assert jump.observe_return(100.0) is False  # the first only sets the best
    assert jump.observe_return(89.0) is False  # below 100 - 10
    assert jump.observe_return(90.0) is True and jump.rollin_steps() == 60
    assert jump.observe_return(120.0) is True and jump.best_return == 120.0
    assert jump.rollin_steps() == 30
    assert jump.observe_return(107.0) is False  # below 120 - 12
    assert jump.observe_return(108.0) is True and jump.rollin_steps() == 0  # last stage passed
    assert jump.observe_return(500.0) is False and jump.stage == 3
    # Negative returns: the tolerance is of the best's size (-200 - 20 = -220).
    neg = JumpStart(
        gym.make("Pendulum-v1"),
        lambda o: np.zeros(1),
        horizon=10,
        curriculum="return",
        tolerance=0.1,
    )
    assert [neg.observe_return(r) for r in (-200.0, -221.0, -219.0)] == [False, False, True]
    # The phase still ends the roll-ins, whatever the stage.
    assert jump.rollin_steps(10_000) == 0
    fresh = JumpStart(gym.make("Pendulum-v1"), lambda o: np.zeros(1), horizon=10, phase_steps=5)
    with pytest.raises(ValueError, match="steps"):
        fresh.observe_return(1.0)
    # Its state goes through a checkpoint.
    copy = JumpStart(
        gym.make("Pendulum-v1"), lambda obs: np.zeros(1), horizon=90, stages=3, curriculum="return"
    )
    copy.load_state_dict(jump.state_dict())
    assert (copy.stage, copy.best_return, copy.teacher_steps) == (3, 500.0, 0)


@pytest.mark.parametrize(
    "bad, message", [({"curriculum": "time"}, "curriculum"), ({"tolerance": 1.5}, "tolerance")]
)
def test_bad_curriculum_settings_fail_clearly(bad, message):
    with pytest.raises(ValueError, match=message):
        JumpStart(gym.make("Pendulum-v1"), lambda obs: np.zeros(1), **bad)


def test_a_jsrl_run_from_before_the_published_version_is_read_as_what_it_was(tmp_path):
    """config.json files of jsrl runs made before jsrl_curriculum and jsrl_teacher_samples
    existed lack them; those runs used the step schedule without teacher samples, and are read
    (reports, resume) as such, not as the new defaults."""
    import json

    from snapshotrl.algos.config import TD3Config, record
    from snapshotrl.runs import RunDir, conflicting_settings
    from snapshotrl.sweep import variant_tag

    wanted = record(TD3Config(method="jsrl"), "td3")
    old = {
        k: v
        for k, v in wanted.items()
        if not k.startswith(("jsrl_curriculum", "jsrl_teacher", "jsrl_tol"))
    }
    run = RunDir(tmp_path / "run")
    run.root.mkdir()
    run.config.write_text(json.dumps(old))
    read = run.read_config()
    assert (read["jsrl_curriculum"], read["jsrl_teacher_samples"]) == ("steps", False)
    assert conflicting_settings(read, wanted, TD3Config) == [
        "jsrl_curriculum",
        "jsrl_teacher_samples",
    ]
    settings = {k: v for k, v in read.items() if k != "algorithm"}
    assert variant_tag("td3", settings) == "curriculum-steps__no-teacher-samples"
    # Other methods' old files mean the defaults, as before.
    run.config.write_text(json.dumps({**old, "method": "s3rl"}))
    assert "jsrl_curriculum" not in run.read_config()


def test_ppo_never_takes_teacher_samples_so_the_switch_makes_no_variant():
    from snapshotrl.sweep import grid, variant_tag

    assert variant_tag("ppo", {"method": "jsrl", "jsrl_teacher_samples": False}) == ""
    assert (
        variant_tag("td3", {"method": "jsrl", "jsrl_teacher_samples": False})
        == "no-teacher-samples"
    )
    cells = grid(
        {"env": "Hopper-v4", "algo": "ppo", "method": "jsrl", "jsrl_teacher_samples": [True, False]}
    )
    assert len(cells) == 1
