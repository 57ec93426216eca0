"""S3RL for Stable-Baselines3's TD3, without touching TD3: one wrapper line.

    python examples/sb3_td3.py [--snapshots snapshots.npz] [--steps 200000]

Without --snapshots a small dataset is collected with a scripted policy, so the script runs
anywhere; pass a teacher's dataset (`snapshotrl collect ...`) for a real S3RL run.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
from stable_baselines3 import TD3
from stable_baselines3.common.vec_env import DummyVecEnv

import snapshotrl
from snapshotrl.demo import LinearPolicy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Hopper-v4")
    parser.add_argument("--snapshots", help="a dataset saved by SnapshotDataset.save")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--phase-steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    if args.snapshots:
        dataset = snapshotrl.SnapshotDataset.load(args.snapshots)
    else:
        env = gym.make(args.env)
        dataset = snapshotrl.collect(
            env,
            LinearPolicy(env),
            episodes=10,
            every=10,
            seed=args.seed,
            value_fn=lambda obs: float(np.linalg.norm(obs)),
        )

    def make_env() -> gym.Env:
        env = gym.make(args.env)
        # Inside the wrapper, so that info["episode"] only ever holds real episodes:
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = snapshotrl.SnapshotReset(
            env,
            dataset,
            clusters=6,
            truncate=100,  # <- S3RL
            phase_steps=args.phase_steps,
            seed=args.seed,
        )
        return env

    # A VecEnv, so that SB3 adds no Monitor *outside* the wrapper (that would log the short
    # snapshot episodes as if they were real ones); SB3 reads info["episode"] instead.
    vec_env = DummyVecEnv([make_env])
    model = TD3("MlpPolicy", vec_env, seed=args.seed, verbose=1, device="cpu")
    model.learn(total_timesteps=args.steps)

    wrapper = vec_env.envs[0]
    snapshot_starts = sum(start.snapshot >= 0 for start in wrapper.starts)
    print(
        f"{snapshot_starts} episodes started from snapshots, "
        f"{len(wrapper.starts) - snapshot_starts} from plain resets"
    )


if __name__ == "__main__":
    main()
