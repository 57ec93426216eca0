"""SAC (Haarnoja et al. 2018), after CleanRL's sac_continuous_action.py, for gymnasium 1.x.

CleanRL's networks, defaults and update rules (also the paper's SAC table): twin soft Q
networks, a tanh-squashed Gaussian actor, the policy updated `policy_frequency` times every
`policy_frequency` steps, automatic entropy tuning. As in td3.py: one env stepped directly,
truncation bootstraps, evaluation with the deterministic (mean) action on an unchanged env,
exact resume; the method only changes how the training env is built.

    python -m snapshotrl.algos.sac --env-id Hopper-v4 --total-timesteps 1000000 --out runs/sac
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from snapshotrl.algos import checkpoint, envs, evaluation, run_files, torch_utils
from snapshotrl.algos.buffer import ReplayBuffer, read_sample
from snapshotrl.algos.config import SACConfig
from snapshotrl.algos.ensemble import CriticEnsemble, critic_stats
from snapshotrl.dataset import SnapshotDataset

LOG_STD_MAX = 2
LOG_STD_MIN = -5


class SoftQNetwork(nn.Module):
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
        self.fc_mean = nn.Linear(256, act_dim)
        self.fc_logstd = nn.Linear(256, act_dim)
        self.register_buffer("action_scale", torch.tensor((high - low) / 2.0, dtype=torch.float32))
        self.register_buffer("action_bias", torch.tensor((high + low) / 2.0, dtype=torch.float32))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = F.relu(self.fc1(obs))
        x = F.relu(self.fc2(x))
        mean = self.fc_mean(x)
        log_std = torch.tanh(self.fc_logstd(x))
        log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (
            log_std + 1
        )  # from SpinUp / Denis Yarats
        return mean, log_std

    def get_action(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(sampled action, its log-probability, the deterministic mean action)."""
        mean, log_std = self(obs)
        std = log_std.exp()
        normal = torch.distributions.Normal(mean, std)
        x_t = normal.rsample()  # reparameterization trick (mean + std * N(0,1))
        y_t = torch.tanh(x_t)
        action = y_t * self.action_scale + self.action_bias
        log_prob = normal.log_prob(x_t)
        # Enforcing action bounds
        log_prob -= torch.log(self.action_scale * (1 - y_t.pow(2)) + 1e-6)
        log_prob = log_prob.sum(1, keepdim=True)
        mean = torch.tanh(mean) * self.action_scale + self.action_bias
        return action, log_prob, mean

    def numpy_forward(
        self,
    ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
        """(deterministic action, sampled action) for one observation, computed by numpy on
        views of the weights (CPU only); the sample's noise comes from torch's generator, as in
        ``get_action``. For one observation torch's per-call overhead is several times the
        arithmetic. The views stay current: optimizers and ``load_state_dict`` work in place.
        """
        (w1, b1), (w2, b2), (w_mean, b_mean), (w_std, b_std) = (
            torch_utils.numpy_layer(layer)
            for layer in (self.fc1, self.fc2, self.fc_mean, self.fc_logstd)
        )
        scale, bias = self.action_scale.numpy(), self.action_bias.numpy()

        def features(obs: np.ndarray) -> np.ndarray:
            x = np.maximum(np.asarray(obs, dtype=np.float32) @ w1 + b1, 0.0)
            return np.maximum(x @ w2 + b2, 0.0)

        def deterministic(obs: np.ndarray) -> np.ndarray:
            return np.tanh(features(obs) @ w_mean + b_mean) * scale + bias

        def sample(obs: np.ndarray) -> np.ndarray:
            x = features(obs)
            log_std = np.tanh(x @ w_std + b_std)
            log_std = LOG_STD_MIN + 0.5 * (LOG_STD_MAX - LOG_STD_MIN) * (log_std + 1)
            noise = torch.randn(len(bias)).numpy()
            return np.tanh(x @ w_mean + b_mean + np.exp(log_std) * noise) * scale + bias

        return deterministic, sample


def update_critics(
    actor: Actor,
    critics: CriticEnsemble,
    critics_target: CriticEnsemble,
    optimizer: torch.optim.Optimizer,
    batch: dict[str, torch.Tensor],
    alpha: torch.Tensor,
    gamma: float,
    stats: dict[str, torch.Tensor] | None = None,
) -> torch.Tensor:
    """One soft Q step on ``batch``: the target is the smaller target critic minus alpha log pi.
    With ``stats``, CleanRL's logged quantities go in it (detached)."""
    with torch.no_grad():
        next_actions, next_log_pi, _ = actor.get_action(batch["next_obs"])
        min_qf_next = critics_target(batch["next_obs"], next_actions).min(
            0
        ).values - alpha * next_log_pi.view(-1)
        next_q = batch["rewards"] + (1 - batch["terminated"]) * gamma * min_qf_next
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
    alpha: torch.Tensor,
) -> torch.Tensor:
    """One policy step through the smaller critic (its weights untouched)."""
    pi, log_pi, _ = actor.get_action(batch["obs"])
    min_qf_pi = critics(batch["obs"], pi, frozen=True).min(0).values
    actor_loss = ((alpha * log_pi.view(-1)) - min_qf_pi).mean()
    optimizer.zero_grad()
    actor_loss.backward()
    optimizer.step()
    return actor_loss.detach()


def update_alpha(
    actor: Actor,
    log_alpha: torch.Tensor,
    optimizer: torch.optim.Optimizer,
    obs: torch.Tensor,
    target_entropy: float,
    stats: dict[str, torch.Tensor] | None = None,
) -> torch.Tensor:
    """One step of automatic entropy tuning, on a fresh sample of the just-updated policy (as
    CleanRL does); returns the new alpha, as a tensor (reading it out would sync). With
    ``stats``, its loss goes in it."""
    with torch.no_grad():
        _, log_pi, _ = actor.get_action(obs)
    alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
    if stats is not None:
        stats["alpha_loss"] = alpha_loss.detach()
    optimizer.zero_grad()
    alpha_loss.backward()
    optimizer.step()
    return log_alpha.exp().detach()


def train(
    config: SACConfig,
    dataset: SnapshotDataset | None = None,
    resume: bool = False,
    teacher: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Path:
    """Train, writing the run's files to ``config.out``; returns the path of the final model."""
    torch_utils.set_up_torch(config)
    device = torch.device(config.device)
    files = run_files.RunFiles(config.out, config, "sac", resume)
    np_rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    sample_generator = torch.Generator().manual_seed(config.seed)

    env = envs.make_train_env(config, dataset, teacher)
    space = env.action_space
    envs.require_box_actions(env, "sac")
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(space.shape))
    low, high = space.low.astype(np.float32), space.high.astype(np.float32)

    # Built in CleanRL's order from CleanRL's modules, so a seed gives CleanRL's initial weights;
    # the two critics then train stacked as one ensemble (the same arithmetic, fewer calls).
    actor = Actor(obs_dim, act_dim, low, high)
    qf1, qf2 = SoftQNetwork(obs_dim, act_dim), SoftQNetwork(obs_dim, act_dim)
    init_steps, trained_from, saved_log_alpha = 0, "", None
    if config.init_from:
        init_steps, trained_from = checkpoint.load_initial_networks(
            config.init_from, "sac", config, {"actor": actor, "qf1": qf1, "qf2": qf2}
        )
        saved_log_alpha = checkpoint.saved_tensor(config.init_from, "log_alpha")
    actor = actor.to(device)
    critics, critics_target = (
        CriticEnsemble([qf1, qf2]).to(device),
        CriticEnsemble([qf1, qf2]).to(device),
    )
    q_optimizer = torch_utils.adam(critics.parameters(), config.q_lr)
    actor_optimizer = torch_utils.adam(actor.parameters(), config.policy_lr)
    modules: dict[str, Any] = {
        "actor": actor,
        "critics": critics,
        "critics_target": critics_target,
        "q_optimizer": q_optimizer,
        "actor_optimizer": actor_optimizer,
    }

    # Automatic entropy tuning
    target_entropy = -float(act_dim)
    log_alpha = torch.zeros(1, requires_grad=True, device=device)
    if config.init_from:  # go on with the model's entropy coefficient, not a fresh alpha of 1
        with torch.no_grad():
            log_alpha.fill_(
                float(saved_log_alpha) if saved_log_alpha is not None else np.log(config.alpha)
            )
    a_optimizer = torch.optim.Adam([log_alpha], lr=config.q_lr)
    # alpha stays a tensor: reading it out with .item() on every update would sync each step
    alpha = (
        log_alpha.exp().detach() if config.autotune else torch.tensor(config.alpha, device=device)
    )
    if config.autotune:
        modules["a_optimizer"] = a_optimizer

    # Sized by buffer_size alone (numpy allocates lazily), so a run extended on resume keeps it.
    buffer = ReplayBuffer(config.buffer_size, obs_dim, act_dim, config.device)
    if config.init_buffer and not (resume and files.dir.checkpoint.exists()):
        buffer.extend(read_sample(config.init_buffer, config.env_id, obs_dim, act_dim))

    def act(obs: np.ndarray) -> np.ndarray:  # the deterministic action, for evaluation
        with torch.no_grad():
            return (
                actor.get_action(torch.as_tensor(obs, dtype=torch.float32, device=device)[None])[2][
                    0
                ]
                .cpu()
                .numpy()
            )

    def explore(obs: np.ndarray) -> np.ndarray:  # a sampled action, for acting
        with torch.no_grad():
            return (
                actor.get_action(torch.as_tensor(obs, dtype=torch.float32, device=device)[None])[0][
                    0
                ]
                .cpu()
                .numpy()
            )

    if device.type == "cpu":  # the same actions without torch's per-call overhead
        act, explore = actor.numpy_forward()

    def model(step: int) -> dict:  # the model file's contents
        return {
            **checkpoint.model_header(
                "sac", config, obs_dim, act_dim, low, high, init_steps + step, trained_from
            ),
            "actor": actor.state_dict(),
            "qf1": critics.member_state_dict(0),
            "qf2": critics.member_state_dict(1),
            # for --init-from: the entropy coefficient goes on from the one this model used
            "log_alpha": log_alpha.detach().cpu()
            if config.autotune
            else torch.tensor([float(np.log(config.alpha))]),
        }

    checkpointer = checkpoint.Checkpointer(
        files.dir.checkpoint,
        modules,
        np_rng,
        sample_generator,
        buffer,
        extra=lambda: {"log_alpha": log_alpha.detach().cpu()},
    )
    store = lambda info: envs.store_teacher_transitions(info, buffer)
    start, wall_before, obs, extra = run_files.start_run(
        files, checkpointer, env, config.seed, resume, store
    )
    if extra is not None:
        with torch.no_grad():
            log_alpha.copy_(extra["log_alpha"])
        if config.autotune:
            alpha = log_alpha.exp().detach()
    progress = run_files.Progress(
        config.total_timesteps, start, f"sac {config.method} {config.env_id}", config.progress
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
            action = explore(obs)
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
                actor, critics, critics_target, q_optimizer, batch, alpha, config.gamma, logged
            )
            if global_step % config.policy_frequency == 0:  # TD3 delayed update
                for _ in range(config.policy_frequency):  # compensate for the delay
                    actor_loss = update_actor(actor, critics, actor_optimizer, batch, alpha)
                    if config.autotune:
                        alpha = update_alpha(
                            actor, log_alpha, a_optimizer, batch["obs"], target_entropy, logged
                        )
                if logged is not None:
                    logged["actor_loss"] = actor_loss
            if global_step % config.target_network_frequency == 0:
                torch_utils.polyak_update([(critics, critics_target)], config.tau)
            if logged is not None:
                files.scalars("losses", {**logged, "alpha": alpha}, global_step)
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

    config, resume = parse_config(SACConfig, argv, __doc__)
    train(config, resume=resume)


if __name__ == "__main__":
    main()
