"""Unmodified Stable-Baselines3 TD3 gets S3RL from the wrapper alone."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import snapshotrl
from snapshotrl.demo import LinearPolicy

sb3 = pytest.importorskip("stable_baselines3")


def test_td3_trains_on_snapshot_starts_then_plain_resets():
    teacher_env = gym.make("Hopper-v4")
    teacher = LinearPolicy(teacher_env, seed=0)
    ds = snapshotrl.collect(
        teacher_env, teacher, episodes=5, every=5, seed=0, value_fn=lambda obs: float(obs[5])
    )  # x-velocity
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = snapshotrl.SnapshotReset(
        gym.wrappers.RecordEpisodeStatistics(gym.make("Hopper-v4")),
        ds,
        clusters=3,
        truncate=50,
        phase_steps=1500,
        seed=0,
    )
    # As the docs say: a VecEnv, so SB3 adds no Monitor outside the wrapper.
    model = sb3.TD3(
        "MlpPolicy",
        DummyVecEnv([lambda: env]),
        learning_starts=300,
        batch_size=64,
        seed=0,
        policy_kwargs={"net_arch": [32, 32]},
        device="cpu",
    )
    model.learn(total_timesteps=2500)

    assert env.total_steps == 2500
    during = [s for s in env.starts if s.step < 1500]
    after = [s for s in env.starts if s.step >= 1500]
    assert len(during) >= 1500 // 50 and all(0 <= s.snapshot < len(ds) for s in during)
    assert len({s.cluster for s in during}) == 3  # every value cluster was started from
    assert after and all(s.snapshot == -1 for s in after)
    # SB3 stepped through the wrapper: its own counter agrees with ours
    assert (
        model.num_timesteps == 2500 and np.isfinite(model.actor.mu[0].weight.detach().numpy()).all()
    )
    # and SB3's episode log holds the real episodes only: none of the phase's
    finished_real = len(after) - 1  # the last plain episode may still be running
    assert finished_real <= len(model.ep_info_buffer) <= len(after)
    assert all(info["l"] > 0 for info in model.ep_info_buffer)


@pytest.fixture(scope="module")
def pendulum_dataset():
    env = gym.make("Pendulum-v1")
    return snapshotrl.collect(
        env, lambda obs: np.zeros(1), episodes=2, every=10, value_fn=lambda o: float(o[0])
    )


@pytest.mark.parametrize("algo", ["PPO", "SAC"])
@pytest.mark.parametrize("phase_steps", [10_000, 0])
def test_sb3_on_two_sub_envs_counts_real_episodes_only(pendulum_dataset, algo, phase_steps):
    import snapshotrl.sb3

    venv = snapshotrl.sb3.make_vec_env(
        "Pendulum-v1", 2, pendulum_dataset, seed=0, phase_steps=phase_steps, truncate=20
    )
    kwargs = (
        {"n_steps": 256, "batch_size": 64, "n_epochs": 1}
        if algo == "PPO"
        else {"learning_starts": 100, "batch_size": 32}
    )
    model = getattr(sb3, algo)("MlpPolicy", venv, seed=0, device="cpu", **kwargs)
    model.learn(total_timesteps=512)  # 256 steps a sub-env: one whole 200-step episode each
    if phase_steps:  # every episode so far is a 20-step snapshot episode: none is real
        assert len(model.ep_info_buffer) == 0
        assert all(start.snapshot >= 0 for env in venv.envs for start in env.starts)
    else:
        assert len(model.ep_info_buffer) == 2 and all(
            info["l"] == 200 for info in model.ep_info_buffer
        )
    assert [env.phase_steps for env in venv.envs] == [phase_steps // 2] * 2


def test_a_statistics_wrapper_outside_snapshot_reset_is_warned_about(pendulum_dataset):
    env = snapshotrl.SnapshotReset(
        gym.wrappers.RecordEpisodeStatistics(gym.make("Pendulum-v1")), pendulum_dataset
    )
    with pytest.warns(UserWarning, match="Monitor is outside SnapshotReset"):
        sb3.SAC("MlpPolicy", env, learning_starts=10, device="cpu").learn(20)


def test_sb3_monitor_inside_is_snapshotted_exactly():
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("Pendulum-v1"))
    env.reset(seed=0)
    for _ in range(7):
        env.step(np.ones(1))
    snap = snapshotrl.capture(env)
    other = Monitor(gym.make("Pendulum-v1"))
    snapshotrl.restore(other, snap)
    for _ in range(193):  # to the end of the episode: the same return, counted from the start
        a = env.step(np.ones(1))
        b = other.step(np.ones(1))
    assert a[4]["episode"]["r"] == b[4]["episode"]["r"] and b[4]["episode"]["l"] == 200
