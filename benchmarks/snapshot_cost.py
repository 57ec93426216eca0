"""What a snapshot costs, next to an env step and next to a whole-env deep copy.

    python benchmarks/snapshot_cost.py [--envs Hopper-v4 Humanoid-v4] [--repeats 2000]

Prints, per env: µs per env.step, per capture (recomputing the observation, and given it as
`collect` does), per restore, their share of a step, and bytes per snapshot in memory and on
disk (a dataset of ~1000 snapshots, divided by its length); then the same for copy.deepcopy(env),
with whether the copy continues exactly. Numbers are medians of 5 rounds.
"""

from __future__ import annotations

import argparse
import copy
import os
import pickle
import platform
import tempfile
import warnings

import gymnasium as gym
import mujoco
import numpy as np

import snapshotrl
from snapshotrl.demo import time_per_call

warnings.filterwarnings("ignore", message=".*is out of date.*")


def step_time(env: gym.Env, repeats: int) -> float:
    """Seconds per env.step along random-action episodes (reset time left out)."""
    import time

    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(repeats)]
    rounds = []
    for _ in range(5):
        total = 0.0
        for action in actions:
            start = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            total += time.perf_counter() - start
            if terminated or truncated:
                env.reset()
        rounds.append(total / repeats)
    return float(np.median(rounds))


def deepcopy_is_exact(env_id: str) -> bool:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.action_space.seed(1)
    for _ in range(5):
        env.step(env.action_space.sample())
    clone = copy.deepcopy(env)
    actions = [env.action_space.sample() for _ in range(20)]
    try:
        ours = [env.step(a)[0] for a in actions]
        theirs = [clone.step(a)[0] for a in actions]
    except Exception:  # e.g. the copy refuses to step before a reset
        return False
    return all(np.array_equal(a, b) for a, b in zip(ours, theirs))


def measure(env_id: str, repeats: int) -> dict[str, float | str]:
    env = gym.make(env_id)
    step_s = step_time(env, repeats)
    obs, _ = env.reset(seed=0)
    for action in [env.action_space.sample() for _ in range(3)]:
        obs, *_ = env.step(action)
    snap = snapshotrl.capture(env)
    capture_s = time_per_call(lambda: snapshotrl.capture(env), repeats)
    capture_given_s = time_per_call(lambda: snapshotrl.capture(env, observation=obs), repeats)
    restore_s = time_per_call(lambda: snapshotrl.restore(env, snap), repeats)

    # Bytes on disk: a dataset of about 1000 snapshots (random actions, one every 2 steps).
    dataset = snapshotrl.collect(env, lambda o: env.action_space.sample(), episodes=1, every=2)
    episodes = max(1, int(np.ceil(1000 / len(dataset))))
    dataset = snapshotrl.collect(
        env, lambda o: env.action_space.sample(), episodes=episodes, every=2
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "d.npz")
        dataset.save(path)
        disk_per_snapshot = os.path.getsize(path) / len(dataset)

    copies_s = time_per_call(lambda: copy.deepcopy(env), max(20, repeats // 50))
    model, data = env.unwrapped.model, env.unwrapped.data
    return {
        "env": env_id,
        "step_us": step_s * 1e6,
        "capture_us": capture_s * 1e6,
        "capture_given_obs_us": capture_given_s * 1e6,
        "restore_us": restore_s * 1e6,
        "share_pct": 100 * (capture_s + restore_s) / step_s,
        "share_given_obs_pct": 100 * (capture_given_s + restore_s) / step_s,
        "memory_bytes": snap.nbytes,
        "disk_bytes": disk_per_snapshot,
        "snapshots_on_disk": len(dataset),
        "deepcopy_us": copies_s * 1e6,
        "deepcopy_share_pct": 100 * 2 * copies_s / step_s,
        "deepcopy_memory_bytes": model.nbuffer + data.nbuffer,  # + an arena, mostly untouched
        "deepcopy_pickle_bytes": len(pickle.dumps(env)),
        "deepcopy_exact": "yes" if deepcopy_is_exact(env_id) else "no",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", nargs="+", default=["Hopper-v4", "Humanoid-v4"])
    parser.add_argument("--repeats", type=int, default=2000)
    args = parser.parse_args()
    rows = [measure(env_id, args.repeats) for env_id in args.envs]
    print(
        f"snapshotrl {snapshotrl.__version__}, MuJoCo {mujoco.__version__}, gymnasium "
        f"{gym.__version__}, numpy {np.__version__}, {platform.machine()}, {os.cpu_count()} CPUs"
    )
    width = max(len(r["env"]) for r in rows) + 2
    header = ["", *[r["env"] for r in rows]]
    lines = [
        ("env.step", "step_us", "{:.1f} µs"),
        ("capture(env)", "capture_us", "{:.1f} µs"),
        ("capture(env, observation=obs)", "capture_given_obs_us", "{:.1f} µs"),
        ("restore(env, snap)", "restore_us", "{:.1f} µs"),
        ("capture + restore, % of a step", "share_pct", "{:.1f}%"),
        ("  same, observation given", "share_given_obs_pct", "{:.1f}%"),
        ("snapshot in memory", "memory_bytes", "{:.0f} B"),
        ("snapshot on disk (per snapshot)", "disk_bytes", "{:.0f} B"),
        ("  (dataset size)", "snapshots_on_disk", "{:.0f} snapshots"),
        ("deepcopy(env) as a snapshot", "deepcopy_us", "{:.0f} µs"),
        ("  copy + copy back, % of a step", "deepcopy_share_pct", "{:.0f}%"),
        ("  in memory (MjModel + MjData)", "deepcopy_memory_bytes", "{:.0f} B"),
        ("  pickled", "deepcopy_pickle_bytes", "{:.0f} B"),
        ("  continues exactly?", "deepcopy_exact", "{}"),
    ]
    label_width = max(len(label) for label, _, _ in lines) + 2
    print("".join(h.ljust(width) if i else h.ljust(label_width) for i, h in enumerate(header)))
    for label, key, fmt in lines:
        print(label.ljust(label_width) + "".join(fmt.format(r[key]).ljust(width) for r in rows))


if __name__ == "__main__":
    main()
