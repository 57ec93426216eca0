"""PPO's loss and its gradients in numpy, for the CPU: :func:`numpy_update` is
:func:`snapshotrl.algos.ppo.update` with the forward and backward passes written out by hand.

At PPO's minibatch of 64 through 64-unit layers the arithmetic is tiny, and torch's per-call
overhead is most of the cost of its autograd: here each step of the forward pass (the tanh
actor and critic, the Gaussian log-probability, the clipped surrogate, the clipped value loss,
the entropy bonus) and of its backward pass is one numpy call on numpy views of the agent's
weights. The gradients then go to the parameters' ``.grad`` and the run's own torch optimizer
steps, as in the torch update, so Adam, checkpoints and resuming are the same code on both
paths.

Gradients follow autograd's rules at ties: ``max(a, b)`` sends half the gradient to each side
where ``a == b`` (PPO's common case: a ratio inside the clip range makes both surrogates equal),
and ``clamp`` passes it at its bounds. ``tests/test_updates.py`` checks every parameter and
Adam moment against the torch update after several rollouts.
"""

from __future__ import annotations

import numpy as np
import torch

from .config import PPOConfig

HALF_LOG_2PI = np.float32(0.5 * np.log(2 * np.pi))


def _max_grad(a: np.ndarray, b: np.ndarray, da: np.ndarray, db: np.ndarray) -> np.ndarray:
    """The gradient of ``maximum(a, b)`` as autograd gives it: half to each side at a tie."""
    return np.where(a == b, (da + db) * np.float32(0.5), np.where(a > b, da, db))


class _Mlp:
    """A stack of three ``nn.Linear`` layers with tanh between them, on numpy views of their
    weights (torch's (out, in) layout; the optimizer writes them in place)."""

    def __init__(self, layers: list[torch.nn.Linear]) -> None:
        self.params = [t for layer in layers for t in (layer.weight, layer.bias)]
        self.w = [layer.weight.detach().numpy() for layer in layers]
        self.b = [layer.bias.detach().numpy() for layer in layers]

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        h1 = np.tanh(x @ self.w[0].T + self.b[0])
        h2 = np.tanh(h1 @ self.w[1].T + self.b[1])
        return h2 @ self.w[2].T + self.b[2], (x, h1, h2)

    def backward(self, grad_out: np.ndarray, saved: tuple[np.ndarray, ...]) -> list[np.ndarray]:
        """The gradients of ``params`` (in torch's layout) for the output's gradient."""
        x, h1, h2 = saved
        g2 = (grad_out @ self.w[2]) * (1 - h2 * h2)
        g1 = (g2 @ self.w[1]) * (1 - h1 * h1)
        return [g1.T @ x, g1.sum(0), g2.T @ h1, g2.sum(0), grad_out.T @ h2, grad_out.sum(0)]


def numpy_update(
    agent: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    rollout: dict[str, np.ndarray],
    config: PPOConfig,
    generator: torch.Generator,
) -> dict[str, float]:
    """:func:`snapshotrl.algos.ppo.update` on a rollout of float32 numpy arrays, for an agent
    on the CPU: the same minibatches (drawn from ``generator`` as there), losses, gradient
    clipping and optimizer steps; the same statistics, as floats."""
    actor = _Mlp([agent.actor_mean[i] for i in (0, 2, 4)])
    critic = _Mlp([agent.critic[i] for i in (0, 2, 4)])
    log_std = agent.actor_logstd.detach().numpy()  # (1, act_dim)
    params = list(agent.parameters())
    f32 = np.float32
    clip, ent_coef, vf_coef = f32(config.clip_coef), f32(config.ent_coef), f32(config.vf_coef)
    batch_size = len(rollout["obs"])
    minibatch_size = batch_size // config.num_minibatches
    clipfracs: list[float] = []
    for _ in range(config.update_epochs):
        order = torch.randperm(batch_size, generator=generator).numpy()
        for begin in range(0, batch_size, minibatch_size):
            mb = order[begin : begin + minibatch_size]
            n = f32(len(mb))
            obs, actions = rollout["obs"][mb], rollout["actions"][mb]
            mean, actor_saved = actor.forward(obs)
            value, critic_saved = critic.forward(obs)
            value = value[:, 0]

            # the Gaussian policy: log-probability of the rollout's actions, and entropy
            std = np.exp(log_std)
            var = std * std
            diff = actions - mean
            log_scale = np.log(std)  # torch's Normal takes log(exp(log_std)) too
            newlogprob = (-(diff * diff) / (2 * var) - log_scale - HALF_LOG_2PI).sum(1)
            entropy_loss = float((f32(0.5) + HALF_LOG_2PI + log_scale).sum())  # every row's
            logratio = newlogprob - rollout["logprobs"][mb]
            ratio = np.exp(logratio)
            old_approx_kl = float(-logratio.sum() / n)
            approx_kl = float(((ratio - 1) - logratio).sum() / n)
            clipfracs.append(float(np.count_nonzero(np.abs(ratio - 1) > clip) / n))

            # the clipped surrogate and its gradient with respect to the new log-probabilities
            advantages = rollout["advantages"][mb]
            if config.norm_adv:
                advantages = (advantages - advantages.mean()) / (advantages.std(ddof=1) + f32(1e-8))
            pg1, pg2 = -advantages * ratio, -advantages * np.clip(ratio, 1 - clip, 1 + clip)
            pg_loss = float(np.maximum(pg1, pg2).sum() / n)
            inside = (ratio >= 1 - clip) & (ratio <= 1 + clip)
            d_logprob = _max_grad(pg1, pg2, -advantages, -advantages * inside) * (ratio / n)

            # the value loss and its gradient with respect to V(obs)
            returns, old_values = rollout["returns"][mb], rollout["values"][mb]
            if config.clip_vloss:
                unclipped = (value - returns) ** 2
                change = value - old_values
                v_clipped = old_values + np.clip(change, -clip, clip)
                clipped = (v_clipped - returns) ** 2
                v_loss = float(f32(0.5) * np.maximum(unclipped, clipped).sum() / n)
                in_range = (change >= -clip) & (change <= clip)
                d_value = _max_grad(
                    unclipped, clipped, 2 * (value - returns), 2 * (v_clipped - returns) * in_range
                )
            else:
                v_loss = float(f32(0.5) * ((value - returns) ** 2).sum() / n)
                d_value = 2 * (value - returns)
            d_value *= f32(0.5) * vf_coef / n

            # loss = pg_loss - ent_coef * entropy + vf_coef * v_loss, back to the parameters:
            # d logprob / d mean = diff / var, d logprob / d log_std = diff^2 / var - 1, and
            # each row's entropy has d / d log_std = 1 (their mean: 1 as well)
            d_mean = d_logprob[:, None] * diff / var
            d_log_std = (d_logprob[:, None] * (diff * diff / var - 1)).sum(0, keepdims=True)
            d_log_std -= ent_coef
            grads = {
                id(p): g
                for mlp, grad_out, saved in (
                    (critic, d_value[:, None], critic_saved),
                    (actor, d_mean, actor_saved),
                )
                for p, g in zip(mlp.params, mlp.backward(grad_out, saved))
            }
            grads[id(agent.actor_logstd)] = d_log_std

            # clip_grad_norm_, then the optimizer's step on those gradients
            total_norm = float(np.sqrt(sum(float(np.vdot(g, g)) for g in grads.values())))
            scale = f32(min(config.max_grad_norm / (total_norm + 1e-6), 1.0))
            for param in params:
                grad = grads[id(param)]
                param.grad = torch.from_numpy(grad if scale == 1 else grad * scale)
            optimizer.step()
        if config.target_kl and approx_kl > config.target_kl:  # once per epoch, as CleanRL
            break
    return {
        "value_loss": v_loss,
        "policy_loss": pg_loss,
        "entropy": entropy_loss,
        "old_approx_kl": old_approx_kl,
        "approx_kl": approx_kl,
        "clipfrac": float(np.mean(clipfracs)),
    }
