"""Shared helpers: roll envs forward and compare what they return, bit for bit."""

from __future__ import annotations

import os
import struct
import warnings

# One thread per torch (here and in the subprocesses tests start): the tests' training runs are
# tiny, and on a machine whose cores are all busy, torch's spinning worker threads make each
# of them minutes long instead of seconds.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym
import numpy as np
import pytest

warnings.filterwarnings("ignore", message=".*is out of date.*")

MUJOCO_IDS = [
    f"{name}-{version}"
    for name in ("Hopper", "Walker2d", "HalfCheetah", "Ant", "Swimmer", "Humanoid")
    for version in ("v4", "v5")
]
CLASSIC_IDS = [
    "CartPole-v1",
    "Pendulum-v1",
    "MountainCar-v0",
    "MountainCarContinuous-v0",
    "Acrobot-v1",
]


def bits(value) -> bytes:
    """The exact bytes of an observation or reward, so -0.0 != 0.0 and NaN == NaN."""
    if isinstance(value, (float, np.floating)):
        return struct.pack("<d", float(value))
    return np.ascontiguousarray(value).tobytes()


def rollout(env: gym.Env, actions) -> list[tuple]:
    """Step through ``actions``, resetting (unseeded) whenever an episode ends.

    Each entry is (obs bytes, reward bytes, terminated, truncated); a reset adds (obs bytes,
    "reset"). Continuing across resets checks the restored RNG as well as the dynamics.
    """
    record = []
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        record.append((bits(obs), bits(reward), bool(terminated), bool(truncated)))
        if terminated or truncated:
            obs, _ = env.reset()
            record.append((bits(obs), "reset"))
    return record


def first_difference(a: list, b: list) -> str | None:
    for i, (x, y) in enumerate(zip(a, b)):
        if x != y:
            return f"entry {i}: {x[1:]} vs {y[1:]} (observations {'equal' if x[0] == y[0] else 'differ'})"
    if len(a) != len(b):
        return f"lengths {len(a)} vs {len(b)}"
    return None


def random_actions(env: gym.Env, n: int, seed: int) -> list:
    space = env.action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def advance(env: gym.Env, steps: int, seed: int) -> np.ndarray:
    """Reset with ``seed`` and take ``steps`` random steps (resetting when an episode ends)."""
    obs, _ = env.reset(seed=seed)
    for action in random_actions(env, steps, seed + 12345):
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    return obs


@pytest.fixture
def hopper():
    env = gym.make("Hopper-v4")
    yield env
    env.close()
