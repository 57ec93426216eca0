"""What SnapshotReset adds to a training loop's env time.

    python benchmarks/wrapper_overhead.py [--envs Hopper-v4 Humanoid-v4] [--steps 20000]

For each env, N random-action steps (with resets) are run three ways, in one process:
bare `gym.make(env)`; through SnapshotReset during the phase (S3RL: K=6, T=100, every reset a
snapshot start); and through SnapshotReset after the phase (transparent). During the phase
the episodes visit other states than bare ones, so there the wrapper's own cost is measured
directly: each wrapped step's time minus the time of the inner env.step it made, and each
snapshot reset's time next to a plain reset. Also: exact k-means on 10,000 values.
"""

from __future__ import annotations

import argparse
import time
import warnings

import gymnasium as gym
import numpy as np

import snapshotrl
from snapshotrl.demo import LinearPolicy, time_per_call
from snapshotrl.sampling import kmeans_1d

warnings.filterwarnings("ignore", message=".*is out of date.*")


def timed_loop(env: gym.Env, actions: list, inner: gym.Env | None = None) -> dict[str, float]:
    """Step through ``actions``; time steps, resets, and (if given) ``inner``'s own steps."""
    inner_time = [0.0]
    if inner is not None:
        original = inner.step

        def timed_step(action):
            start = time.perf_counter()
            result = original(action)
            inner_time[0] += time.perf_counter() - start
            return result

        inner.step = timed_step  # an instance attribute: shadows the method for this object only
    steps = resets = 0.0
    n_resets = 0
    start = time.perf_counter()
    env.reset(seed=0)
    resets += time.perf_counter() - start
    for action in actions:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        steps += time.perf_counter() - start
        if terminated or truncated:
            start = time.perf_counter()
            env.reset()
            resets += time.perf_counter() - start
            n_resets += 1
    if inner is not None:
        del inner.step
    n = len(actions)
    return {
        "step": steps / n,
        "inner_step": inner_time[0] / n,
        "reset": resets / max(n_resets, 1),
        "resets": n_resets,
        "total": steps + resets,
    }


def measure(env_id: str, n: int) -> dict[str, float]:
    teacher_env = gym.make(env_id)
    dataset = snapshotrl.collect(
        teacher_env,
        LinearPolicy(teacher_env),
        episodes=10,
        every=10,
        value_fn=lambda obs: float(np.linalg.norm(obs)),
    )
    space = teacher_env.action_space
    space.seed(0)
    actions = [space.sample() for _ in range(n)]

    # Bare and transparent loops follow the same trajectory: alternate them and keep the
    # fastest of three each, so that a busy moment on the machine does not decide the result.
    bare_runs, after_runs = [], []
    for _ in range(3):
        bare_runs.append(timed_loop(gym.make(env_id), actions))
        after_runs.append(
            timed_loop(snapshotrl.SnapshotReset(gym.make(env_id), dataset, phase_steps=0), actions)
        )
    bare = min(bare_runs, key=lambda r: r["total"])
    after = min(after_runs, key=lambda r: r["total"])
    inner = gym.make(env_id)
    phase = timed_loop(
        snapshotrl.SnapshotReset(inner, dataset, phase_steps=10 * n, seed=0), actions, inner
    )
    own_step = phase["step"] - phase["inner_step"]
    return {
        "env": env_id,
        "bare_step_us": bare["step"] * 1e6,
        "bare_reset_us": bare["reset"] * 1e6,
        "phase_step_us": phase["step"] * 1e6,
        "own_step_us": own_step * 1e6,
        "own_step_pct": 100 * own_step / phase["inner_step"],
        "snapshot_reset_us": phase["reset"] * 1e6,
        "phase_resets": phase["resets"],
        "phase_total_pct": 100
        * (own_step * n + phase["resets"] * max(phase["reset"] - bare["reset"], 0))
        / (phase["inner_step"] * n),
        "after_pct": 100 * (after["total"] - bare["total"]) / bare["total"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["Hopper-v4", "Humanoid-v4"])
    parser.add_argument("--steps", type=int, default=10_000)
    args = parser.parse_args()
    rows = [measure(env_id, args.steps) for env_id in args.envs]
    lines = [
        ("bare env.step", "bare_step_us", "{:.1f} µs"),
        ("bare env.reset", "bare_reset_us", "{:.1f} µs"),
        ("phase: wrapped step", "phase_step_us", "{:.1f} µs"),
        ("phase: the wrapper's own part", "own_step_us", "{:.2f} µs"),
        ("  as % of the inner step", "own_step_pct", "{:.2f}%"),
        ("phase: snapshot reset", "snapshot_reset_us", "{:.1f} µs"),
        ("  (resets in the run)", "phase_resets", "{:.0f}"),
        ("phase: wrapper + resets beyond plain", "phase_total_pct", "{:.2f}%"),
        ("after the phase: whole loop vs bare", "after_pct", "{:+.2f}%"),
    ]
    label_width = max(len(label) for label, _, _ in lines) + 2
    width = max(len(r["env"]) for r in rows) + 4
    print(f"snapshotrl {snapshotrl.__version__}, {args.steps} steps per loop")
    print(" " * label_width + "".join(r["env"].ljust(width) for r in rows))
    for label, key, fmt in lines:
        print(label.ljust(label_width) + "".join(fmt.format(r[key]).ljust(width) for r in rows))

    values = np.random.default_rng(0).gamma(2.0, 500.0, size=10_000)
    seconds = time_per_call(lambda: kmeans_1d(values, 6), repeats=3)
    print(f"exact 1-D k-means, 10,000 values, K=6: {seconds * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
