"""The README's first command: collect snapshots on Hopper-v4, save, load, prove they are exact."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from . import __version__
from .dataset import SnapshotDataset, collect, verify
from .snapshot import capture, fingerprint, restore


class LinearPolicy:
    """A fixed random linear controller: ``clip(W @ obs)``, or ``argmax(W @ obs)`` for discrete actions.

    Deterministic (a pure function of the observation), so :func:`snapshotrl.verify` can
    replay it from any snapshot; random enough that its episodes end at many different steps.
    """

    def __init__(self, env: gym.Env, seed: int = 0, gain: float = 0.1) -> None:
        space = env.action_space
        self.discrete = isinstance(space, gym.spaces.Discrete)
        if not (self.discrete or isinstance(space, gym.spaces.Box)):
            raise ValueError(f"LinearPolicy needs a Box or Discrete action space, not {space}")
        n_actions = int(space.n) if self.discrete else int(np.prod(space.shape))
        obs_size = int(np.prod(env.observation_space.shape))
        rng = np.random.default_rng(seed)
        self.weights = gain * rng.standard_normal((n_actions, obs_size)) / np.sqrt(obs_size)
        self.space = space

    def __call__(self, obs: np.ndarray) -> np.ndarray | int:
        scores = self.weights @ np.ravel(obs).astype(np.float64)
        if self.discrete:
            return int(np.argmax(scores)) + int(self.space.start)
        action = np.clip(scores.reshape(self.space.shape), self.space.low, self.space.high)
        return action.astype(self.space.dtype)


def time_per_call(fn: Callable[[], Any], repeats: int = 2000) -> float:
    """Median over 5 rounds of the mean seconds per call of ``fn``."""
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        rounds.append((time.perf_counter() - start) / repeats)
    return float(np.median(rounds))


def run_demo(env_id: str = "Hopper-v4", episodes: int = 10, every: int = 10, seed: int = 0,
             out: str | Path = "snapshots.npz") -> bool:  # fmt: skip
    """Collect, save, load and verify; print a summary. Returns whether restores were exact."""
    out = Path(out)
    env = gym.make(env_id)
    fingerprint(env)  # an env snapshotrl cannot copy exactly fails here, before any work
    policy = LinearPolicy(env, seed=seed)
    print(f"snapshotrl {__version__} demo: {env_id}, scripted linear policy, seed {seed}")

    dataset = collect(env, policy, episodes=episodes, every=every, seed=seed,
                      value_fn=lambda obs: float(np.linalg.norm(obs)))  # fmt: skip
    lengths, returns = dataset.episode_lengths, dataset.episode_returns
    print(f"  collected {episodes} episodes (length {lengths.min()}-{lengths.max()}, return "
          f"{returns.mean():.1f} ± {returns.std():.1f}): {len(dataset)} snapshots, one every "
          f"{every} steps")  # fmt: skip

    dataset.save(out)
    loaded = SnapshotDataset.load(out)
    size = out.stat().st_size
    print(f"  saved {out}: {size / 1024:.1f} KiB on disk, {size / len(loaded):.0f} B per snapshot "
          f"({loaded[0].nbytes} B in memory); loaded back without unpickling")  # fmt: skip

    fresh = gym.make(env_id)  # never reset: the first restore goes into a fresh env,
    report = verify(loaded, fresh, policy)  # the later ones into an env mid-episode
    verdict = "yes" if report.exact else "NO"
    print(f"  replayed the policy from all {report.checked} snapshots ({report.steps} steps, "
          f"first into a fresh env, then into one mid-episode): bit-identical: {verdict}")  # fmt: skip
    for line in report.mismatches[:5]:
        print(f"    {line}")

    obs, _ = env.reset(seed=seed)
    action = policy(obs)
    snap = capture(env)
    step_s = time_per_call(lambda: (env.step(action), restore(env, snap)), repeats=500)
    capture_s = time_per_call(lambda: capture(env, observation=obs))
    recompute_s = time_per_call(lambda: capture(env))
    restore_s = time_per_call(lambda: restore(env, snap))
    step_s -= restore_s  # the step loop restored after each step, to stay in one state
    share = 100 * (capture_s + restore_s) / step_s
    print(f"  cost: capture {capture_s * 1e6:.1f} µs + restore {restore_s * 1e6:.1f} µs = "
          f"{share:.1f}% of one env.step ({step_s * 1e6:.0f} µs); capture without the "
          f"observation at hand {recompute_s * 1e6:.1f} µs")  # fmt: skip
    env.close()
    fresh.close()
    return report.exact
