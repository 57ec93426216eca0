"""TD3 (Fujimoto et al. 2018), after CleanRL's td3_continuous_action.py, for gymnasium 1.x.

Networks, defaults and update rules are CleanRL's, which are also the paper's TD3 table. The
differences are about gymnasium 1.x and the protocol, not the algorithm: one env stepped
directly (no vector-env autoreset to get wrong); truncated episodes bootstrap (only
`terminated` stops the target); evaluation on a separate, unchanged env with the
deterministic action; checkpoints that resume the run exactly where it stopped. S3RL and its
ablations change only how the training env is built (`envs.make_train_env`), never this file.

    python -m snapshotrl.algos.td3 --env-id Hopper-v4 --total-timesteps 1000000 --out runs/td3
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from snapshotrl.algos import checkpoint, envs, evaluation, run_files, torch_utils
from snapshotrl.algos.buffer import ReplayBuffer, read_sample
from snapshotrl.algos.config import TD3Config
from snapshotrl.algos.ensemble import CriticEnsemble, critic_stats
from snapshotrl.dataset import SnapshotDataset


class QNetwork(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim + act_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc3 = nn.Linear(256, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat([obs, action], 1)
        x = F.relu(self.fc1(x))
        x = F.relu(self.fc2(x))
        return self.fc3(x)


class Actor(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray) -> None:
        super().__init__()
        self.fc1 = nn.Linear(obs_dim, 256)
        self.fc2 = nn.Linear(256, 256)
        self.fc_mu = nn.Linear(256, act_dim)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    @property
    def low(self) -> torch.Tensor:
        return self.action_bias - self.action_scale

    @property
    def high(self) -> torch.Tensor:
        return self.action_bias + self.action_scale

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = F.relu(self.fc1(obs))
        x = F.relu(self.fc2(x))
        return torch.tanh(self.fc_mu(x)) * self.action_scale + self.action_bias

    def numpy_forward(self) -> Callable[[np.ndarray], np.ndarray]:
        """The action for one observation, computed by numpy on views of the weights (CPU only).

        For one observation torch's per-call overhead (~40 µs here) is four times the
        arithmetic. The views stay current: optimizers and ``load_state_dict`` write the
        weights in place.
        """
        (w1, b1), (w2, b2), (w3, b3) = (
            torch_utils.numpy_layer(layer) for layer in (self.fc1, self.fc2, self.fc_mu)
        )
        scale, bias = self.action_scale.numpy(), self.action_bias.numpy()

        def forward(obs: np.ndarray) -> np.ndarray:
            x = np.maximum(np.asarray(obs, dtype=np.float32) @ w1 + b1, 0.0)
            x = np.maximum(x @ w2 + b2, 0.0)
            return np.tanh(x @ w3 + b3) * scale + bias

        return forward


def update_critics(
    critics: CriticEnsemble,
    critics_target: CriticEnsemble,
    actor_target: Actor,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
    config: TD3Config,
    stats: dict[str, torch.Tensor] | None = None,
) -> torch.Tensor:
    """One TD3 critic step on ``batch``: clipped double-Q target with target policy smoothing.
    With ``stats``, CleanRL's logged quantities go in it (detached)."""
    with torch.no_grad():
        clipped_noise = (torch.randn_like(batch["actions"]) * config.policy_noise).clamp(
            -config.noise_clip, config.noise_clip
        ) * actor_target.action_scale
        next_actions = (actor_target(batch["next_obs"]) + clipped_noise).clamp(
            actor_target.low, actor_target.high
        )
        min_qf_next = critics_target(batch["next_obs"], next_actions).min(0).values
        next_q = batch["rewards"] + (1 - batch["terminated"]) * config.gamma * min_qf_next
    qf_a = critics(batch["obs"], batch["actions"])  # (2, batch): both critics at once
    losses = (qf_a - next_q).square().mean(1)  # mse(qf1), mse(qf2)
    qf_loss = losses.sum()
    if stats is not None:
        critic_stats(stats, qf_a, losses)
    optimizer.zero_grad()
    qf_loss.backward()
    optimizer.step()
    return qf_loss.detach()


def update_actor(
    actor: Actor,
    critics: CriticEnsemble,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
) -> torch.Tensor:
    """One deterministic policy gradient step through the first critic (its weights untouched)."""
    actor_loss = -critics(batch["obs"], actor(batch["obs"]), members=1, frozen=True).mean()
    optimizer.zero_grad()
    actor_loss.backward()
    optimizer.step()
    return actor_loss.detach()


def train(
    config: TD3Config,
    dataset: SnapshotDataset | None = None,
    resume: bool = False,
    teacher: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Path:
    """Train, writing the run's files to ``config.out``; returns the path of the final model."""
    torch_utils.set_up_torch(config)
    device = torch.device(config.device)
    files = run_files.RunFiles(config.out, config, "td3", resume)
    np_rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    sample_generator = torch.Generator().manual_seed(config.seed)

    env = envs.make_train_env(config, dataset, teacher)
    space = env.action_space
    envs.require_box_actions(env, "td3")
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(space.shape))
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)

    # Built in CleanRL's order from CleanRL's modules, so a seed gives CleanRL's initial weights;
    # the two critics then train stacked as one ensemble (the same arithmetic, fewer calls).
    actor = Actor(obs_dim, act_dim, low, high)
    qf1, qf2 = QNetwork(obs_dim, act_dim), QNetwork(obs_dim, act_dim)
    actor_target = Actor(obs_dim, act_dim, low, high)
    init_steps, trained_from = 0, ""
    if config.init_from:
        init_steps, trained_from = checkpoint.load_initial_networks(
            config.init_from, "td3", config, {"actor": actor, "qf1": qf1, "qf2": qf2}
        )
    actor_target.load_state_dict(actor.state_dict())
    actor, actor_target = actor.to(device), actor_target.to(device)
    critics = CriticEnsemble([qf1, qf2]).to(device)
    critics_target = CriticEnsemble([qf1, qf2]).to(device)
    q_optimizer = torch_utils.adam(critics.parameters(), config.learning_rate)
    actor_optimizer = torch_utils.adam(actor.parameters(), config.learning_rate)
    # Sized by buffer_size alone (numpy allocates lazily), so a run extended on resume keeps it.
    buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, config.device)
    if config.init_buffer and not (resume and files.dir.checkpoint.exists()):
        buffer.extend(read_sample(config.init_buffer, config.env_id, obs_dim, act_dim))
    action_scale = actor.action_scale.cpu().numpy()

    def act(obs: np.ndarray) -> np.ndarray:  # the deterministic action, for acting and evaluation
        with torch.no_grad():
            return (
                actor(torch.as_tensor(obs, dtype=torch.float32, device=device).unsqueeze(0))[0]
                .cpu()
                .numpy()
            )

    if device.type == "cpu":
        act = actor.numpy_forward()  # the same action without torch's per-call overhead

    def model(step: int) -> dict:  # the model file's contents, critics in CleanRL's layout
        return {
            **checkpoint.model_header(
                "td3", config, obs_dim, act_dim, low, high, init_steps + step, trained_from
            ),
            "actor": actor.state_dict(),
            "qf1": critics.member_state_dict(0),
            "qf2": critics.member_state_dict(1),
        }

    modules = {
        "actor": actor,
        "critics": critics,
        "actor_target": actor_target,
        "critics_target": critics_target,
        "q_optimizer": q_optimizer,
        "actor_optimizer": actor_optimizer,
    }
    checkpointer = checkpoint.Checkpointer(
        files.dir.checkpoint, modules, np_rng, sample_generator, buffer
    )
    store = lambda info: envs.store_teacher_transitions(info, buffer)
    start, wall_before, obs, _ = run_files.start_run(
        files, checkpointer, env, config.seed, resume, store
    )
    progress = run_files.Progress(
        config.total_timesteps, start, f"td3 {config.method} {config.env_id}", config.progress
    )
    evaluations = evaluation.Evaluations(files, config, act, env, progress, model)
    clock = run_files.now() - wall_before  # now() - clock: the run's wall time, across resumes
    for global_step in range(start, config.total_timesteps):
        evaluations(global_step, run_files.now() - clock)
        if global_step % config.checkpoint_every == 0 and global_step > start:
            checkpointer.save(global_step, run_files.now() - clock, env, obs)
        if run_files.stop_asked():
            run_files.stop_here(checkpointer, global_step, run_files.now() - clock, env, obs)

        if global_step < config.learning_starts and not config.init_from:
            action = np_rng.uniform(low, high).astype(np.float32)
        else:
            action = act(obs)
            action = np.clip(
                action + np_rng.normal(0.0, action_scale * config.exploration_noise), low, high
            )
        next_obs, reward, terminated, truncated, info = env.step(action)
        files.log_episode(info, global_step)
        # Bootstrap through truncation: only a real termination stops the target.
        buffer.add(obs, action, reward, next_obs, float(terminated))
        obs = next_obs
        if terminated or truncated:
            obs, reset_info = env.reset()
            store(reset_info)  # jsrl's roll-in, if any, goes in the buffer

        if global_step >= config.learning_starts:
            batch = buffer.sample(config.batch_size, sample_generator)
            logged = {} if global_step % 100 == 0 else None  # CleanRL's cadence; .item() syncs
            update_critics(
                critics, critics_target, actor_target, q_optimizer, batch, config, logged
            )
            if global_step % config.policy_frequency == 0:
                actor_loss = update_actor(actor, critics, actor_optimizer, batch)
                torch_utils.polyak_update(
                    [(actor, actor_target), (critics, critics_target)], config.tau
                )
                if logged is not None:
                    logged["actor_loss"] = actor_loss
            if logged is not None:
                files.scalars("losses", logged, global_step)
        progress.steps_done(global_step + 1, files)

    total = config.total_timesteps
    return run_files.finish_run(
        files,
        evaluations,
        checkpointer,
        progress,
        env,
        total,
        run_files.now() - clock,
        obs,
        model(total),
    )


def main(argv: list[str] | None = None) -> None:
    from snapshotrl.algos.cli_args import parse_config

    config, resume = parse_config(TD3Config, argv, __doc__)
    train(config, resume=resume)


if __name__ == "__main__":
    main()
