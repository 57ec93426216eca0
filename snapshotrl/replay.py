"""Checking a dataset against its own rollouts: ``verify`` replays a deterministic policy from
every snapshot and compares what it reaches with the snapshots that follow."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from .dataset import SnapshotDataset
from .snapshot import Snapshot, capture

__all__ = ["ReplayReport", "verify"]


@dataclass
class ReplayReport:
    """What :func:`verify` compared and what differed."""

    checked: int = 0  # snapshots replayed
    steps: int = 0  # env steps taken while replaying
    mismatches: list[str] = field(default_factory=list)

    @property
    def exact(self) -> bool:
        return self.checked > 0 and not self.mismatches


def verify(
    dataset: SnapshotDataset,
    env: gym.Env,
    policy: Callable[[Any], Any],
    *,
    indices: Any = None,
) -> ReplayReport:
    """Replay the collecting policy from snapshots and check that it retraces the dataset.

    From each snapshot (all, or those in ``indices``) the policy is run in ``env`` until the
    next snapshot of the same episode, whose observation, simulator state, RNG state, time-limit
    count and return so far must come out bit-identical; from an episode's last snapshot it runs
    to the episode's end, whose length, return and termination must match. ``policy`` must be
    the deterministic policy the dataset was collected with.
    """
    report = ReplayReport()
    n = len(dataset)
    episode, step, so_far = dataset.episode_index, dataset.step_index, dataset.return_so_far
    for i in range(n) if indices is None else (int(j) % n for j in indices):
        obs, _ = dataset.restore(env, i)
        following = i + 1 < n and episode[i + 1] == episode[i]
        target = step[i + 1] - step[i] if following else None
        where = f"snapshot {i} (episode {episode[i]}, step {step[i]})"
        total, taken, terminated = float(so_far[i]), 0, False
        while target is None or taken < target:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            taken += 1
            if terminated or truncated:
                break
        report.checked += 1
        report.steps += taken
        if following:
            report.mismatches.extend(
                _compare(
                    dataset[i + 1],
                    capture(env, observation=obs),
                    total,
                    float(so_far[i + 1]),
                    taken,
                    target,
                    where,
                )
            )
        else:
            e = episode[i]
            expected = (
                int(dataset.episode_lengths[e]),
                float(dataset.episode_returns[e]),
                bool(dataset.episode_terminated[e]),
            )
            got = (int(step[i]) + taken, total, bool(terminated))
            if got != expected:
                report.mismatches.append(
                    f"{where}: the episode ended at (length, return, terminated) = {got}, "
                    f"the dataset says {expected}"
                )
    return report


def _compare(
    want: Snapshot,
    got: Snapshot,
    total: float,
    want_total: float,
    taken: int,
    target: int,
    where: str,
) -> list[str]:
    if taken != target:
        return [f"{where}: the episode ended after {taken} steps, before the next snapshot"]
    problems = []
    for name in ("observation", "state", "derived"):
        a, b = getattr(want, name), getattr(got, name)
        if a.shape != b.shape or a.tobytes() != b.tobytes():
            diff = np.max(np.abs(a.astype(np.float64) - b.astype(np.float64)), initial=0.0)
            problems.append(f"{where}: {name} differs {taken} steps later (max |diff| {diff:.3g})")
    if want.rng_state != got.rng_state:
        problems.append(f"{where}: the env's RNG state differs {taken} steps later")
    if want.elapsed_steps != got.elapsed_steps:
        problems.append(
            f"{where}: elapsed steps {got.elapsed_steps}, expected {want.elapsed_steps}"
        )
    if total != want_total:
        problems.append(f"{where}: return so far {total!r}, expected {want_total!r}")
    return problems
