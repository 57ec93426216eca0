"""S3RL in a CleanRL-style TD3 loop (gymnasium 1.x vector env): the one line is in make_env.

    python examples/cleanrl_td3.py [--snapshots snapshots.npz] [--steps 200000]

A compact TD3 after CleanRL's td3_continuous_action.py, written for gymnasium 1.x: with the
default NEXT_STEP autoreset, the step after an episode ends only resets, so that transition
is not stored; truncated episodes bootstrap (only `terminated` stops the target).
"""

from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

import snapshotrl
from snapshotrl.demo import LinearPolicy


def mlp(inputs: int, outputs: int, out=None) -> nn.Sequential:
    layers = [
        nn.Linear(inputs, 256),
        nn.ReLU(),
        nn.Linear(256, 256),
        nn.ReLU(),
        nn.Linear(256, outputs),
    ]
    return nn.Sequential(*layers, *([out] if out else []))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="Hopper-v4")
    parser.add_argument("--snapshots")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--learning-starts", type=int, default=25_000)
    parser.add_argument("--phase-steps", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)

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

    def make_env():
        env = gym.make(args.env)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env = snapshotrl.SnapshotReset(
            env, dataset, phase_steps=args.phase_steps, seed=args.seed
        )  # <- S3RL
        return env

    envs = gym.vector.SyncVectorEnv([make_env])
    obs_dim = envs.single_observation_space.shape[0]
    act_dim = envs.single_action_space.shape[0]
    high = torch.tensor(envs.single_action_space.high, dtype=torch.float32)
    actor, actor_target = mlp(obs_dim, act_dim, nn.Tanh()), mlp(obs_dim, act_dim, nn.Tanh())
    qf1, qf2 = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    qf1_target, qf2_target = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
    for target, source in ((actor_target, actor), (qf1_target, qf1), (qf2_target, qf2)):
        target.load_state_dict(source.state_dict())
    q_optimizer = torch.optim.Adam([*qf1.parameters(), *qf2.parameters()], lr=3e-4)
    actor_optimizer = torch.optim.Adam(actor.parameters(), lr=3e-4)

    size = min(args.steps, 1_000_000)
    buffer = {
        "obs": np.zeros((size, obs_dim), np.float32),
        "next_obs": np.zeros((size, obs_dim), np.float32),
        "action": np.zeros((size, act_dim), np.float32),
        "reward": np.zeros(size, np.float32),
        "terminated": np.zeros(size, np.float32),
    }
    stored = 0
    obs, _ = envs.reset(seed=args.seed)
    autoreset = np.zeros(1, dtype=bool)
    for step in range(args.steps):
        if step < args.learning_starts:
            action = envs.action_space.sample()
        else:
            with torch.no_grad():
                action = actor(torch.as_tensor(obs, dtype=torch.float32)) * high
                action = (action + torch.randn_like(action) * 0.1 * high).clamp(-high, high).numpy()
        next_obs, reward, terminated, truncated, info = envs.step(action)
        if "episode" in info:  # only real episodes: the wrapper moves phase ones elsewhere
            for i in np.flatnonzero(info["_episode"]):
                print(f"step {step}: episode return {info['episode']['r'][i]:.1f}")
        if not autoreset[0]:  # NEXT_STEP: this step only reset the env; nothing to learn from
            i = stored % size
            buffer["obs"][i], buffer["next_obs"][i], buffer["action"][i] = (
                obs[0],
                next_obs[0],
                action[0],
            )
            buffer["reward"][i], buffer["terminated"][i] = reward[0], terminated[0]
            stored += 1
        obs, autoreset = next_obs, terminated | truncated

        if step >= args.learning_starts and stored >= 256:
            batch = {
                k: torch.as_tensor(v[rng.integers(min(stored, size), size=256)])
                for k, v in buffer.items()
            }
            with torch.no_grad():
                noise = (torch.randn_like(batch["action"]) * 0.2).clamp(-0.5, 0.5) * high
                next_action = (actor_target(batch["next_obs"]) * high + noise).clamp(-high, high)
                target_input = torch.cat([batch["next_obs"], next_action], 1)
                next_q = torch.min(qf1_target(target_input), qf2_target(target_input)).view(-1)
                target_q = batch["reward"] + (1 - batch["terminated"]) * 0.99 * next_q
            q_input = torch.cat([batch["obs"], batch["action"]], 1)
            q_loss = F.mse_loss(qf1(q_input).view(-1), target_q) + F.mse_loss(
                qf2(q_input).view(-1), target_q
            )
            q_optimizer.zero_grad()
            q_loss.backward()
            q_optimizer.step()
            if step % 2 == 0:
                actor_loss = -qf1(torch.cat([batch["obs"], actor(batch["obs"]) * high], 1)).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                with torch.no_grad():
                    for target, source in (
                        (actor_target, actor),
                        (qf1_target, qf1),
                        (qf2_target, qf2),
                    ):
                        for t, s in zip(target.parameters(), source.parameters()):
                            t.mul_(0.995).add_(s, alpha=0.005)
    starts = envs.get_attr("starts")[0]
    print(
        f"{sum(s.snapshot >= 0 for s in starts)} of {len(starts)} episodes started from snapshots"
    )
    envs.close()


if __name__ == "__main__":
    main()
