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
