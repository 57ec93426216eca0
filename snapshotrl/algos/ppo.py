"""PPO (Schulman et al. 2017), after CleanRL's ppo_continuous_action.py, for gymnasium 1.x.

CleanRL's agent, defaults and update (also the paper's PPO table): 64-64 tanh actor and critic
with orthogonal init, a state-independent log-std, GAE, clipped surrogate and value losses,
annealed learning rate, and the observation and reward normalisation CleanRL gets from
gymnasium wrappers, done here in the loop with the same formulas (running mean/variance, clip
at 10), so that their statistics are saved with the model and evaluation uses them frozen.

``phase_normalisation="frozen"`` (beyond CleanRL and the paper; the default ``"update"`` is
theirs): the phase's episodes, which the wrapper reports apart from real ones, leave the running
observation and reward statistics as they are, so only the student's real episodes move them.

Truncation bootstraps, as Stable-Baselines3 does since its PR 658: when an episode is cut by a
time limit (or by STT) rather than ended, ``gamma * V(final observation)`` is added to the
last reward, since the return would have gone on. One env is stepped directly, so the final
observation is at hand (no vector-env autoreset to get wrong).

On the CPU, the update below runs as its numpy transcription (``ppo_numpy.numpy_update``: the
same losses, gradients and optimizer steps to float rounding, about three times as fast at
PPO's minibatch of 64); ``update`` is the reference it is tested against, and runs on GPUs.

    python -m snapshotrl.algos.ppo --env-id Hopper-v4 --total-timesteps 1000000 --out runs/ppo
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn as nn
from torch.distributions.normal import Normal

from snapshotrl.algos import checkpoint, envs, evaluation, ppo_numpy, run_files, torch_utils
from snapshotrl.algos.config import PPOConfig
from snapshotrl.dataset import SnapshotDataset


class RunningMeanStd:
    """Running mean and variance, as gymnasium's normalisation wrappers keep them."""

    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        self.mean = np.zeros(shape, np.float64)
        self.var = np.ones(shape, np.float64)
        self.count = 1e-4

    def update(self, x: np.ndarray) -> None:  # one sample
        delta = x - self.mean
        total = self.count + 1
        self.mean = self.mean + delta / total
        self.var = (self.var * self.count + np.square(delta) * self.count / total) / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        return {
            "mean": torch.from_numpy(np.asarray(self.mean, np.float64)),
            "var": torch.from_numpy(np.asarray(self.var, np.float64)),
            "count": float(self.count),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean, self.var, self.count = (
            state["mean"].numpy(),
            state["var"].numpy(),
            float(state["count"]),
        )


def normalize_obs(obs: np.ndarray, rms: RunningMeanStd) -> np.ndarray:
    return np.clip((obs - rms.mean) / np.sqrt(rms.var + 1e-8), -10, 10).astype(np.float32)


def layer_init(layer: nn.Linear, std: float = np.sqrt(2), bias_const: float = 0.0) -> nn.Linear:
    torch.nn.init.orthogonal_(layer.weight, std)
    torch.nn.init.constant_(layer.bias, bias_const)
    return layer


class Agent(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int) -> None:
        super().__init__()
        self.critic = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 1), std=1.0),
        )
        self.actor_mean = nn.Sequential(
            layer_init(nn.Linear(obs_dim, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, 64)),
            nn.Tanh(),
            layer_init(nn.Linear(64, act_dim), std=0.01),
        )
        self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

    def get_value(self, x: torch.Tensor) -> torch.Tensor:
        return self.critic(x)

    def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None):
        action_mean = self.actor_mean(x)
        action_logstd = self.actor_logstd.expand_as(action_mean)
        probs = Normal(
            action_mean, torch.exp(action_logstd), validate_args=False
        )  # checks cost more than the math
        if action is None:
            action = probs.sample()
        return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)

    def torch_forward(
        self, device: torch.device
    ) -> tuple[
        Callable[[np.ndarray], tuple[np.ndarray, float, float]],
        Callable[[np.ndarray], float],
        Callable[[np.ndarray], np.ndarray],
    ]:
        """(act, value, mean) for one normalised observation, in torch on ``device``: what
        :meth:`numpy_forward` computes, for devices other than the CPU."""

        def tensor(obs: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(obs, device=device)[None]

        @torch.no_grad()
        def act(obs: np.ndarray) -> tuple[np.ndarray, float, float]:
            action, logprob, _, value = self.get_action_and_value(tensor(obs))
            return action[0].cpu().numpy(), float(logprob[0]), float(value[0, 0])

        @torch.no_grad()
        def value(obs: np.ndarray) -> float:
            return float(self.get_value(tensor(obs))[0, 0])

        @torch.no_grad()
        def mean(obs: np.ndarray) -> np.ndarray:
            return self.actor_mean(tensor(obs))[0].cpu().numpy()

        return act, value, mean

    def numpy_forward(
        self,
    ) -> tuple[
        Callable[[np.ndarray], tuple[np.ndarray, float, float]],
        Callable[[np.ndarray], float],
        Callable[[np.ndarray], np.ndarray],
    ]:
        """(act, value, mean) for one normalised observation, computed by numpy on views of the
        weights (CPU only): ``act`` returns (sampled action, its log-probability, V(obs)) as
        ``get_action_and_value`` does, drawing the sample from torch's generator the same way;
        ``value`` returns V(obs); ``mean`` the deterministic action. For one observation torch's per-call overhead is several
        times the arithmetic. The views stay current: optimizers and ``load_state_dict`` work
        in place.
        """
        actor = [torch_utils.numpy_layer(self.actor_mean[i]) for i in (0, 2, 4)]
        critic = [torch_utils.numpy_layer(self.critic[i]) for i in (0, 2, 4)]
        log_std = self.actor_logstd.detach().numpy()[0]
        half_log_2pi = np.float32(0.5 * np.log(2 * np.pi))

        def mlp(layers, x: np.ndarray) -> np.ndarray:
            (w1, b1), (w2, b2), (w3, b3) = layers
            return np.tanh(np.tanh(x @ w1 + b1) @ w2 + b2) @ w3 + b3

        def act(obs: np.ndarray) -> tuple[np.ndarray, float, float]:
            mean = mlp(actor, obs)
            std = np.exp(log_std)
            action = mean + std * torch.randn(len(mean)).numpy()
            log_prob = (-((action - mean) ** 2) / (2 * std**2) - log_std - half_log_2pi).sum()
            return action, float(log_prob), float(mlp(critic, obs)[0])

        def value(obs: np.ndarray) -> float:
            return float(mlp(critic, obs)[0])

        def mean(obs: np.ndarray) -> np.ndarray:
            return mlp(actor, obs)

        return act, value, mean


def update(
    agent: Agent,
    optimizer: torch.optim.Optimizer,
    rollout: dict[str, torch.Tensor],
    config: PPOConfig,
    generator: torch.Generator,
) -> dict[str, torch.Tensor]:
    """CleanRL's PPO update on one rollout (``obs``, ``actions``, ``logprobs``, ``values``,
    ``advantages``, ``returns``): ``update_epochs`` passes over shuffled minibatches of the
    clipped surrogate, clipped value loss and entropy bonus. Returns the last minibatch's
    statistics, as tensors (reading them out would sync)."""
    batch_size = len(rollout["obs"])
    minibatch_size = batch_size // config.num_minibatches
    clipfracs = []
    for _ in range(config.update_epochs):
        order = torch.randperm(batch_size, generator=generator)
        for begin in range(0, batch_size, minibatch_size):
            mb = order[begin : begin + minibatch_size]
            _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                rollout["obs"][mb], rollout["actions"][mb]
            )
            logratio = newlogprob - rollout["logprobs"][mb]
            ratio = logratio.exp()
            with torch.no_grad():
                old_approx_kl = (-logratio).mean()
                approx_kl = ((ratio - 1) - logratio).mean()  # http://joschu.net/blog/kl-approx.html
                clipfracs.append(((ratio - 1.0).abs() > config.clip_coef).float().mean())
            mb_advantages = rollout["advantages"][mb]
            if config.norm_adv:
                mb_advantages = (mb_advantages - mb_advantages.mean()) / (
                    mb_advantages.std() + 1e-8
                )
            pg_loss = torch.max(
                -mb_advantages * ratio,
                -mb_advantages * torch.clamp(ratio, 1 - config.clip_coef, 1 + config.clip_coef),
            ).mean()
            newvalue = newvalue.view(-1)
            mb_returns, mb_values = rollout["returns"][mb], rollout["values"][mb]
            if config.clip_vloss:
                v_loss_unclipped = (newvalue - mb_returns) ** 2
                v_clipped = mb_values + torch.clamp(
                    newvalue - mb_values, -config.clip_coef, config.clip_coef
                )
                v_loss = 0.5 * torch.max(v_loss_unclipped, (v_clipped - mb_returns) ** 2).mean()
            else:
                v_loss = 0.5 * ((newvalue - mb_returns) ** 2).mean()
            entropy_loss = entropy.mean()
            loss = pg_loss - config.ent_coef * entropy_loss + v_loss * config.vf_coef
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(agent.parameters(), config.max_grad_norm, foreach=True)
            optimizer.step()
        if config.target_kl and approx_kl > config.target_kl:  # once per epoch, as CleanRL
            break
    return {
        "value_loss": v_loss.detach(),
        "policy_loss": pg_loss.detach(),
        "entropy": entropy_loss.detach(),
        "old_approx_kl": old_approx_kl,
        "approx_kl": approx_kl,
        "clipfrac": torch.stack(clipfracs).mean(),
    }


def advantages_and_returns(
    rewards: np.ndarray,
    values: np.ndarray,
    dones: np.ndarray,
    next_value: float,
    next_done: float,
    gamma: float,
    gae_lambda: float,
) -> tuple[np.ndarray, np.ndarray]:
    """GAE(lambda) over one rollout, as CleanRL computes it (in float32); ``dones[t]`` is 1 when
    the step t observation began a new episode."""
    f32 = np.float32
    advantages = np.zeros_like(rewards)
    lastgaelam = f32(0.0)
    gamma, gae_lambda = f32(gamma), f32(gae_lambda)
    for t in reversed(range(len(rewards))):
        if t == len(rewards) - 1:
            nextnonterminal, nextvalues = f32(1.0) - f32(next_done), f32(next_value)
        else:
            nextnonterminal, nextvalues = f32(1.0) - dones[t + 1], values[t + 1]
        delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
        advantages[t] = lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
    return advantages, advantages + values


def train(
    config: PPOConfig,
    dataset: SnapshotDataset | None = None,
    resume: bool = False,
    teacher: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Path:
    """Train, writing the run's files to ``config.out``; returns the path of the final model."""
    torch_utils.set_up_torch(config)
    device = torch.device(config.device)
    # total_timesteps sets the learning-rate schedule: a resumed PPO run may not change it
    # (PPOConfig's total_timesteps is not extendable).
    files = run_files.RunFiles(config.out, config, "ppo", resume)
    np_rng = np.random.default_rng(config.seed)
    torch.manual_seed(config.seed)
    minibatch_generator = torch.Generator().manual_seed(config.seed)

    env = envs.make_train_env(config, dataset, teacher)
    space = env.action_space
    envs.require_box_actions(env, "ppo")
    obs_dim, act_dim = int(np.prod(env.observation_space.shape)), int(np.prod(space.shape))
    low, high = space.low, space.high
    batch_size = config.num_steps
    num_iterations = config.total_timesteps // batch_size
    if num_iterations < 1:
        raise ValueError(
            f"total_timesteps ({config.total_timesteps}) is less than one rollout ({batch_size})"
        )

    agent = Agent(obs_dim, act_dim).to(device)
    optimizer = torch_utils.adam(agent.parameters(), config.learning_rate, eps=1e-5)
    obs_rms, return_rms = RunningMeanStd((obs_dim,)), RunningMeanStd(())
    discounted_return = 0.0  # NormalizeReward's running discounted reward

    if device.type == "cpu":  # the same numbers as torch's, without its per-call overhead
        policy_step, value_of, mean_action = agent.numpy_forward()
    else:
        policy_step, value_of, mean_action = agent.torch_forward(device)

    def act(raw_obs: np.ndarray) -> np.ndarray:  # deterministic, with frozen normalisation
        return np.clip(mean_action(normalize_obs(raw_obs, obs_rms)), low, high)

    # phase_normalisation="frozen": the phase's episodes leave the statistics as they are
    # (the wrapper says which episode is one; it changes at resets only, so a final observation
    # counts with the episode it ends).
    frozen = config.phase_normalisation == "frozen" and hasattr(env, "in_phase_episode")

    def counted() -> bool:  # whether this step moves the running statistics
        return not (frozen and env.in_phase_episode)

    def observe(raw_obs: np.ndarray) -> np.ndarray:
        if counted():
            obs_rms.update(raw_obs)
        return normalize_obs(raw_obs, obs_rms)

    def model(step: int) -> dict:  # the model file's contents: the normalisation goes with it
        return {
            **checkpoint.model_header("ppo", config, obs_dim, act_dim, low, high, step),
            "agent": agent.state_dict(),
            "obs_rms": obs_rms.state_dict(),
            "return_rms": return_rms.state_dict(),
        }

    modules = {"agent": agent, "optimizer": optimizer}
    next_done = 0.0  # 1.0 when the rollout's last step ended an episode

    def ppo_state() -> dict[str, Any]:  # what PPO adds to a checkpoint: read when it is saved
        return {
            "obs_rms": obs_rms.state_dict(),
            "return_rms": return_rms.state_dict(),
            "discounted_return": float(discounted_return),
            "next_done": float(next_done),
        }

    checkpointer = checkpoint.Checkpointer(
        files.dir.checkpoint, modules, np_rng, minibatch_generator, extra=ppo_state
    )
    start, wall_before, raw_obs, extra = run_files.start_run(
        files, checkpointer, env, config.seed, resume
    )
    if extra is not None:
        obs_rms.load_state_dict(extra["obs_rms"])
        return_rms.load_state_dict(extra["return_rms"])
        discounted_return, next_done = float(extra["discounted_return"]), float(extra["next_done"])
        next_obs = normalize_obs(raw_obs, obs_rms)  # the checkpoint was taken after observing it
    else:
        next_obs = observe(raw_obs)
    progress = run_files.Progress(
        num_iterations * batch_size, start, f"ppo {config.method} {config.env_id}", config.progress
    )
    evaluations = evaluation.Evaluations(files, config, act, env, progress, model)
    clock = run_files.now() - wall_before

    rollout = {
        name: np.zeros((config.num_steps, *shape), np.float32)
        for name, shape in (
            ("obs", (obs_dim,)),
            ("actions", (act_dim,)),
            ("logprobs", ()),
            ("rewards", ()),
            ("dones", ()),
            ("values", ()),
        )
    }
    global_step = start
    last_checkpoint = start
    for iteration in range(start // batch_size + 1, num_iterations + 1):
        if global_step - last_checkpoint >= config.checkpoint_every:
            # This step's evaluation first, as TD3 and SAC do: it may move jsrl's curriculum,
            # which the checkpoint must hold (the inner loop's call is then a no-op).
            evaluations(global_step, run_files.now() - clock)
            checkpointer.save(global_step, run_files.now() - clock, env, raw_obs)
            last_checkpoint = global_step
        if run_files.stop_asked():
            evaluations(global_step, run_files.now() - clock)  # first, as for a checkpoint above
            run_files.stop_here(checkpointer, global_step, run_files.now() - clock, env, raw_obs)
        if config.anneal_lr:
            optimizer.param_groups[0]["lr"] = (
                1.0 - (iteration - 1.0) / num_iterations
            ) * config.learning_rate

        for step in range(config.num_steps):
            evaluations(global_step, run_files.now() - clock)
            global_step += 1
            action, logprob, value = policy_step(next_obs)
            rollout["obs"][step], rollout["dones"][step] = next_obs, next_done
            rollout["actions"][step], rollout["logprobs"][step], rollout["values"][step] = (
                action,
                logprob,
                value,
            )

            raw_obs, reward, terminated, truncated, info = env.step(np.clip(action, low, high))
            files.log_episode(info, global_step)
            if counted():
                discounted_return = discounted_return * config.gamma * (1 - terminated)
                discounted_return += float(reward)
                return_rms.update(discounted_return)
            reward = float(np.clip(reward / np.sqrt(return_rms.var + 1e-8), -10, 10))
            final_obs = observe(raw_obs)
            if truncated and not terminated:  # the return goes on: bootstrap from V(final obs)
                reward += config.gamma * value_of(final_obs)
            rollout["rewards"][step] = reward
            if terminated or truncated:
                raw_obs, _ = env.reset()
                next_obs, next_done = observe(raw_obs), 1.0
            else:
                next_obs, next_done = final_obs, 0.0

        advantages, returns = advantages_and_returns(
            rollout["rewards"],
            rollout["values"],
            rollout["dones"],
            value_of(next_obs),
            next_done,
            config.gamma,
            config.gae_lambda,
        )
        batch = {name: rollout[name] for name in ("obs", "actions", "logprobs", "values")}
        batch["advantages"], batch["returns"] = advantages, returns
        if device.type == "cpu":  # the same update, without torch's per-call overhead
            stats = ppo_numpy.numpy_update(agent, optimizer, batch, config, minibatch_generator)
        else:
            batch = {name: torch.from_numpy(array).to(device) for name, array in batch.items()}
            stats = update(agent, optimizer, batch, config, minibatch_generator)
        # CleanRL's tags, once per rollout as CleanRL logs them
        files.scalar("charts/learning_rate", optimizer.param_groups[0]["lr"], global_step)
        files.scalars("losses", stats, global_step)
        variance = np.var(returns)
        files.scalar(
            "losses/explained_variance",
            np.nan if variance == 0 else 1 - np.var(returns - rollout["values"]) / variance,
            global_step,
        )
        progress.steps_done(global_step, files, every=batch_size)

    return run_files.finish_run(
        files,
        evaluations,
        checkpointer,
        progress,
        env,
        global_step,
        run_files.now() - clock,
        raw_obs,
        model(global_step),
    )


def main(argv: list[str] | None = None) -> None:
    from snapshotrl.algos.cli_args import parse_config

    config, resume = parse_config(PPOConfig, argv, __doc__)
    train(config, resume=resume)


if __name__ == "__main__":
    main()
