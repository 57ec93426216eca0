"""Where a TD3 update's time goes: CleanRL's formulation against snapshotrl's, op by op.

    python benchmarks/update_profile.py [--threads 1] [--obs 11 --act 3] [--steps 300] [--compile]

One "step" is what TD3 does per environment step once learning: a critic update every step,
an actor update and the target updates every second step, at batch 256. Four ways, in one
process, on the same fixed batch (the replay sampling is left out):

* cleanrl: CleanRL's code as it is (two Q-networks, per-parameter target updates, default
  multi-tensor Adam, the actor's loss backpropagated into the critic too);
* fast: snapshotrl's (`td3.update_critics`, `td3.update_actor`, `torch_utils.polyak_update`: both
  critics as one batched network, the critic frozen in the actor's loss, fused Adam, one
  multi-tensor target update);
* fast, matmul precision "medium": the same with bfloat16 matrix products (AMX CPUs);
* with ``--compile``: fast under ``torch.compile`` (compile time reported apart).

For each: milliseconds per step (CPU time of this process, steady state, so another process
on the other core disturbs it less than wall time would) and, from torch.profiler, the share of
matrix products, element-wise ops, the optimizer and the rest.
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from snapshotrl.algos import td3
from snapshotrl.algos.ensemble import CriticEnsemble
from snapshotrl.algos.torch_utils import adam, polyak_update

GEMM = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
OPTIMIZER = ("_fused_adam", "_foreach_", "Optimizer.", "aten::lerp")


def cleanrl_step(obs_dim: int, act_dim: int, batch: dict) -> Callable[[int], None]:
    config = td3.TD3Config()
    low, high = -np.ones(act_dim, np.float32), np.ones(act_dim, np.float32)
    actor, qf1, qf2 = (
        td3.Actor(obs_dim, act_dim, low, high),
        td3.QNetwork(obs_dim, act_dim),
        td3.QNetwork(obs_dim, act_dim),
    )
    actor_target, qf1_target, qf2_target = (
        copy.deepcopy(actor),
        copy.deepcopy(qf1),
        copy.deepcopy(qf2),
    )
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=3e-4)
    actor_optimizer = torch.optim.Adam(list(actor.parameters()), lr=3e-4)

    def step(i: int) -> None:
        with torch.no_grad():
            clipped_noise = (torch.randn_like(batch["actions"]) * config.policy_noise).clamp(
                -config.noise_clip, config.noise_clip
            ) * actor_target.action_scale
            next_actions = (actor_target(batch["next_obs"]) + clipped_noise).clamp(
                actor.action_bias - actor.action_scale, actor.action_bias + actor.action_scale
            )
            qf1_next = qf1_target(batch["next_obs"], next_actions)
            qf2_next = qf2_target(batch["next_obs"], next_actions)
            min_qf_next = torch.min(qf1_next, qf2_next).view(-1)
            next_q = batch["rewards"] + (1 - batch["terminated"]) * config.gamma * min_qf_next
        qf_loss = F.mse_loss(qf1(batch["obs"], batch["actions"]).view(-1), next_q) + F.mse_loss(
            qf2(batch["obs"], batch["actions"]).view(-1), next_q
        )
        q_optimizer.zero_grad()
        qf_loss.backward()
        q_optimizer.step()
        if i % 2 == 0:
            actor_loss = -qf1(batch["obs"], actor(batch["obs"])).mean()
            actor_optimizer.zero_grad()
            actor_loss.backward()
            actor_optimizer.step()
            with torch.no_grad():
                for net, target in ((actor, actor_target), (qf1, qf1_target), (qf2, qf2_target)):
                    for param, target_param in zip(net.parameters(), target.parameters()):
                        target_param.data.copy_(
                            config.tau * param.data + (1 - config.tau) * target_param.data
                        )

    return step


def fast_step(
    obs_dim: int, act_dim: int, batch: dict, compiled: bool = False
) -> Callable[[int], None]:
    config = td3.TD3Config()
    low, high = -np.ones(act_dim, np.float32), np.ones(act_dim, np.float32)
    actor, qf1, qf2 = (
        td3.Actor(obs_dim, act_dim, low, high),
        td3.QNetwork(obs_dim, act_dim),
        td3.QNetwork(obs_dim, act_dim),
    )
    actor_target = copy.deepcopy(actor)
    critics, critics_target = CriticEnsemble([qf1, qf2]), CriticEnsemble([qf1, qf2])
    q_optimizer, actor_optimizer = adam(critics.parameters(), 3e-4), adam(actor.parameters(), 3e-4)
    update_critics, update_actor = td3.update_critics, td3.update_actor
    if compiled:
        update_critics, update_actor = torch.compile(update_critics), torch.compile(update_actor)

    def step(i: int) -> None:
        update_critics(critics, critics_target, actor_target, q_optimizer, batch, config)
        if i % 2 == 0:
            update_actor(actor, critics, actor_optimizer, batch)
            polyak_update([(actor, actor_target), (critics, critics_target)], config.tau)

    return step


def cpu_time(call: Callable[[], object], n: int) -> float:
    """CPU seconds per call, after a warm-up."""
    for _ in range(n // 10):
        call()
    start = time.process_time()
    for _ in range(n):
        call()
    return (time.process_time() - start) / n


def measure(step: Callable[[int], None], steps: int) -> tuple[float, dict[str, float]]:
    for i in range(20):
        step(i)
    start = time.process_time()
    for i in range(steps):
        step(i)
    per_step = (time.process_time() - start) / steps
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for i in range(min(steps, 100)):
            step(i)
    shares = {"matrix products": 0.0, "optimizer": 0.0, "element-wise and other ops": 0.0}
    total = 0.0
    for event in prof.key_averages():
        if not event.key.startswith("aten::") and not event.key.startswith(OPTIMIZER):
            continue
        seconds = event.self_cpu_time_total
        total += seconds
        if event.key in GEMM:
            shares["matrix products"] += seconds
        elif event.key.startswith(OPTIMIZER):
            shares["optimizer"] += seconds
        else:
            shares["element-wise and other ops"] += seconds
    return per_step, {k: v / total for k, v in shares.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--obs", type=int, default=11, help="observation size (Hopper 11, Humanoid 376)"
    )
    parser.add_argument("--act", type=int, default=3, help="action size (Hopper 3, Humanoid 17)")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument(
        "--compile", action="store_true", help="also time torch.compile of the fast update"
    )
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    batch = {
        "obs": torch.randn(256, args.obs, generator=g),
        "actions": torch.rand(256, args.act, generator=g) * 2 - 1,
        "rewards": torch.randn(256, generator=g),
        "next_obs": torch.randn(256, args.obs, generator=g),
        "terminated": (torch.rand(256, generator=g) < 0.01).float(),
    }
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), obs {args.obs}, act {args.act}, batch 256; "
        "ms of CPU per TD3 step (critic update + half an actor and target update)"
    )
    ways = [
        ("cleanrl", lambda: cleanrl_step(args.obs, args.act, batch), "highest"),
        ("fast", lambda: fast_step(args.obs, args.act, batch), "highest"),
        ("fast, bf16 products", lambda: fast_step(args.obs, args.act, batch), "medium"),
    ]
    if args.compile:
        ways.append(
            (
                "fast, torch.compile",
                lambda: fast_step(args.obs, args.act, batch, compiled=True),
                "highest",
            )
        )
    # The numbers the analysis in docs/performance.md rests on: one 256x256x256 product, and
    # choosing one action through torch against through numpy.
    a, b = torch.randn(256, 256), torch.randn(256, 256)
    for precision in ("highest", "medium"):
        torch.set_float32_matmul_precision(precision)
        seconds = cpu_time(lambda: a @ b, 2000)
        print(
            f"256x256x256 product, precision {precision}: {seconds * 1e6:.0f} µs = {2 * 256**3 / seconds / 1e9:.0f} GFLOP/s"
        )
    torch.set_float32_matmul_precision("highest")
    actor = td3.Actor(
        args.obs, args.act, -np.ones(args.act, np.float32), np.ones(args.act, np.float32)
    )
    numpy_act, obs = actor.numpy_forward(), np.random.default_rng(0).normal(size=args.obs)

    def torch_act():
        with torch.no_grad():
            actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()

    print(
        f"one action: torch {cpu_time(torch_act, 5000) * 1e6:.0f} µs, numpy {cpu_time(lambda: numpy_act(obs), 5000) * 1e6:.0f} µs"
    )
    baseline = None
    for name, make, precision in ways:
        torch.set_float32_matmul_precision(precision)
        torch.manual_seed(0)
        step = make()
        start = time.perf_counter()
        step(0)
        first = time.perf_counter() - start
        per_step, shares = measure(step, args.steps)
        baseline = baseline or per_step
        parts = ", ".join(f"{k} {v:.0%}" for k, v in shares.items())
        extra = f" (first call {first:.1f} s)" if first > 1 else ""
        print(
            f"{name:<22} {per_step * 1e3:6.2f} ms  x{baseline / per_step:4.2f}  | {parts}{extra}",
            flush=True,
        )
    torch.set_float32_matmul_precision("highest")


if __name__ == "__main__":
    main()
