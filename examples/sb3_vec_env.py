"""S3RL for Stable-Baselines3 on several envs at once (SAC or PPO), without touching SB3.

    python examples/sb3_vec_env.py [--algo SAC|PPO] [--n-envs 4] [--snapshots ds.npz] [--steps 200000]

``snapshotrl.sb3.make_vec_env`` builds the VecEnv: each sub-env in its own SnapshotReset, the
phase split between them, SB3's Monitor inside the wrapper so that ``ep_rew_mean`` counts real
episodes only. Without --snapshots a small dataset is collected with a scripted policy, so the
script runs anywhere; pass a teacher's dataset (``snapshotrl collect ...``) for a real run.
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import stable_baselines3

import snapshotrl
import snapshotrl.sb3
from snapshotrl.demo import LinearPolicy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Hopper-v4")
    parser.add_argument("--algo", default="SAC", choices=["SAC", "PPO", "TD3"])
    parser.add_argument("--n-envs", type=int, default=4)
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

    venv = snapshotrl.sb3.make_vec_env(
        args.env, args.n_envs, dataset, seed=args.seed, phase_steps=args.phase_steps
    )  # <- S3RL: clusters=6, truncate=100 by default
    model = getattr(stable_baselines3, args.algo)(
        "MlpPolicy", venv, seed=args.seed, verbose=1, device="cpu"
    )
    model.learn(total_timesteps=args.steps)

    starts = [start.snapshot >= 0 for env in venv.envs for start in env.starts]
    print(
        f"{sum(starts)} episodes started from snapshots, {len(starts) - sum(starts)} from plain resets; "
        f"{len(model.ep_info_buffer)} real episodes in SB3's statistics"
    )


if __name__ == "__main__":
    main()
