"""Training throughput: snapshotrl's TD3, SAC and PPO against Stable-Baselines3's, same settings.

    python benchmarks/train_throughput.py [--envs Hopper-v4 Humanoid-v4] [--algos td3 sac ppo]
        [--steps 3000] [--threads 1] [--device cpu]

For each env and algorithm, one after the other in this process: snapshotrl's baseline run,
snapshotrl's s3rl run (snapshot phase all along: every episode starts from a snapshot and is
cut after T=100 steps), and Stable-Baselines3's run with the same hyper-parameters and
network sizes. TD3 and SAC take 1,000 random steps first (CleanRL and SB3 both act at random
before ``learning_starts``) and are timed over the ``--steps`` learning steps after them;
PPO is timed over whole rollouts and their updates (``--steps`` rounded up to 2,048-step
rollouts). Evaluation and checkpoints are kept out of these runs and measured on their own.

Besides steps per second, the table shows where snapshotrl's wall time goes, measured with
timers put around its pieces (the algorithms are not changed for it): env stepping, action
selection, updates (replay sampling included), the S3RL wrapper's own work (in the s3rl run:
SnapshotReset's step time minus the inner env's, the median per step times the steps, and its
resets' time beyond the inner env's), and what is left (the loop's own bookkeeping). Evaluation is priced as the protocol runs it at its most expensive: 3 episodes
of 1,000 steps every 5,000 training steps.
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any
from unittest import mock

import gymnasium as gym
import numpy as np
import torch

warnings.filterwarnings("ignore", message=".*is out of date.*")
warnings.filterwarnings("ignore", category=DeprecationWarning)

LEARNING_STARTS = 1_000
PPO_ROLLOUT = 2_048


class Clock:
    """Accumulated seconds per piece, and the moment the timed window opened."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.last_end: dict[str, float] = {}
        self.step_times: dict[str, list[float]] = {}  # per step, in the window
        self.at_window: dict[str, float] = {}
        self.window_start = self.window_end = None
        self.env_steps = 0

    def add(self, piece: str, seconds: float) -> None:
        self.seconds[piece] = self.seconds.get(piece, 0.0) + seconds

    def timed(self, piece: str, function: Callable) -> Callable:
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                self.last_end[piece] = time.perf_counter()
                self.add(piece, self.last_end[piece] - start)

        return wrapper

    def open_window(self) -> None:
        self.window_start = time.perf_counter()
        self.at_window = dict(self.seconds)

    def in_window(self, piece: str) -> float:
        return self.seconds.get(piece, 0.0) - self.at_window.get(piece, 0.0)


def time_env_calls(env: gym.Env, clock: Clock, piece: str, open_at: int | None = None) -> None:
    """Time this env object's step and reset under ``piece`` (instance attributes that shadow
    the methods: the wrapper chain stays as it is, so snapshots and checkpoints still work).
    With ``open_at``, also count steps and open the clock's window at that step."""
    step, reset = env.step, env.reset

    def timed_step(action):
        start = time.perf_counter()
        result = step(action)
        end = time.perf_counter()
        clock.add(piece, end - start)
        if clock.window_start is not None:
            clock.step_times.setdefault(piece, []).append(end - start)
        if open_at is not None:
            clock.env_steps += 1
            if clock.env_steps == open_at:
                clock.open_window()
            clock.window_end = end
        return result

    def timed_reset(**kwargs):
        start = time.perf_counter()
        result = reset(**kwargs)
        end = time.perf_counter()
        clock.add(piece, end - start)
        if clock.window_start is not None:
            clock.step_times.setdefault(f"{piece} reset", []).append(end - start)
        return result

    env.step, env.reset = timed_step, timed_reset


def snapshots_for(env_id: str):
    """A small snapshot dataset of a random linear policy: what a snapshot costs does not depend
    on how good the teacher is."""
    import snapshotrl
    from snapshotrl.demo import LinearPolicy

    env = gym.make(env_id)
    return snapshotrl.collect(
        env, LinearPolicy(env), episodes=5, every=5, value_fn=lambda o: float(o[0]), seed=3
    )


@contextlib.contextmanager
def instrumented(algo: str, clock: Clock, open_at: int):
    """Timers around the training env, the S3RL wrapper, action selection, updates, evaluation."""
    from snapshotrl.algos import buffer, evaluation, ppo, ppo_numpy, sac, td3, torch_utils
    from snapshotrl.algos import envs as env_module
    from snapshotrl.wrappers import SnapshotReset

    make_env, make_train_env, evaluate = (
        env_module.make_env,
        env_module.make_train_env,
        evaluation.evaluate,
    )

    def timed_make_train_env(config, dataset, *rest):
        envs = []
        with mock.patch.object(
            env_module, "make_env", lambda *a, **k: envs.append(make_env(*a, **k)) or envs[-1]
        ):
            env = make_train_env(config, dataset, *rest)
        if isinstance(env, SnapshotReset):  # the env inside the wrapper is "env"
            time_env_calls(envs[0], clock, "env")
            time_env_calls(env, clock, "env+wrapper", open_at)
        else:
            time_env_calls(env, clock, "env", open_at)
        return env

    def timed_evaluate(*args, **kwargs):
        start = time.perf_counter()
        returns, lengths = evaluate(*args, **kwargs)
        clock.add("evaluation", time.perf_counter() - start)
        clock.add("evaluation steps", float(lengths.sum()))
        return returns, lengths

    patches = [
        mock.patch.object(env_module, "make_train_env", timed_make_train_env),
        mock.patch.object(evaluation, "evaluate", timed_evaluate),
    ]
    updates = {
        "td3": [(td3, "update_critics"), (td3, "update_actor")],
        "sac": [(sac, "update_critics"), (sac, "update_actor"), (sac, "update_alpha")],
        "ppo": [(ppo, "update"), (ppo_numpy, "numpy_update")],  # GPU / CPU
    }[algo]
    patches += [
        mock.patch.object(module, name, clock.timed("updates", getattr(module, name)))
        for module, name in updates
    ]
    if algo in ("td3", "sac"):
        patches.append(
            mock.patch.object(
                torch_utils, "polyak_update", clock.timed("updates", torch_utils.polyak_update)
            )
        )
        patches.append(
            mock.patch.object(
                buffer.ReplayBuffer, "sample", clock.timed("updates", buffer.ReplayBuffer.sample)
            )
        )
    actor_class = {"td3": td3.Actor, "sac": sac.Actor, "ppo": ppo.Agent}[algo]
    numpy_forward = actor_class.numpy_forward

    def timed_numpy_forward(self):
        forward = numpy_forward(self)
        if algo == "td3":
            return clock.timed("action selection", forward)
        if algo == "sac":
            return forward[0], clock.timed("action selection", forward[1])
        return clock.timed("action selection", forward[0]), *forward[1:]  # ppo: (act, value, mean)

    patches.append(mock.patch.object(actor_class, "numpy_forward", timed_numpy_forward))
    with contextlib.ExitStack() as stack:
        for patch in patches:
            stack.enter_context(patch)
        yield


def run_ours(
    algo: str,
    env_id: str,
    steps: int,
    method: str,
    threads: int,
    device: str,
    dataset,
    precision: str,
    plain_reset: float = 0.0,
) -> dict[str, Any]:
    """SPS and shares of one run; ``plain_reset``: the seconds of a plain reset (from a baseline run)."""
    from snapshotrl.experiment import algorithm

    config_type, train = algorithm(algo)
    clock = Clock()
    with tempfile.TemporaryDirectory() as out:
        settings = {
            "env_id": env_id,
            "method": method,
            "phase_steps": 10**9,
            "truncate": 100,
            "progress": False,
            "checkpoint_every": 10**9,
            "threads": threads,
            "device": device,
            "out": str(Path(out) / "run"),
            "matmul_precision": precision,
        }
        if algo == "ppo":
            total, open_at = -(-steps // PPO_ROLLOUT) * PPO_ROLLOUT, 1
        else:
            total, open_at = LEARNING_STARTS + steps, LEARNING_STARTS
            settings["learning_starts"] = LEARNING_STARTS
        # Evaluations at step 0 and at the end only: both outside the timed window.
        config = config_type(**settings, total_timesteps=total, eval_every=total)
        with instrumented(algo, clock, open_at):
            train(config, dataset if method != "baseline" else None)
    if algo == "ppo":  # the last rollout's update comes after its last step
        clock.window_end = clock.last_end["updates"]
    timed_steps = total - open_at
    wall = clock.window_end - clock.window_start
    shares = {
        piece: clock.in_window(piece) / wall for piece in ("env", "action selection", "updates")
    }
    if method != "baseline":
        # Per step, the wrapper's own time is its step's minus the inner step's. A garbage-collector
        # pause or a scheduler hiccup can land in either; the median keeps them out.
        outer, inner = (np.array(clock.step_times[piece]) for piece in ("env+wrapper", "env"))
        n = min(len(outer), len(inner))
        shares["s3rl wrapper"] = float(np.median(outer[-n:] - inner[-n:])) * n / wall
        # A snapshot start replaces the plain reset the run would have made: what it costs beyond one.
        resets = np.array(clock.step_times.get("env+wrapper reset", []))
        inner_resets = np.sum(clock.step_times.get("env reset", []))
        extra = np.sum(resets) - inner_resets - len(resets) * plain_reset
        shares["s3rl resets"] = max(float(extra), 0.0) / wall
    shares["rest"] = 1.0 - sum(shares.values())
    sps = timed_steps / wall
    # Evaluation at its most expensive: 3 episodes of 1,000 steps every 5,000 steps, priced per
    # step from the evaluations this run made (the same code and action function as a real run).
    per_eval_step = clock.seconds["evaluation"] / clock.seconds["evaluation steps"]
    eval_seconds, train_seconds = 3 * 1000 * per_eval_step, 5000 / sps
    plain = clock.step_times.get("env reset", []) if method == "baseline" else []
    return {
        "sps": sps,
        "shares": shares,
        "evaluation": eval_seconds / (eval_seconds + train_seconds),
        "plain_reset": float(np.median(plain)) if len(plain) else 0.0,
    }


def run_sb3(algo: str, env_id: str, steps: int, device: str, precision: str) -> float:
    from stable_baselines3 import PPO, SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    class Window(BaseCallback):
        def __init__(self, open_at: int) -> None:
            super().__init__()
            self.open_at, self.start, self.end = open_at, None, None

        def _on_step(self) -> bool:
            if self.num_timesteps == self.open_at:
                self.start = time.perf_counter()
            self.end = time.perf_counter()
            return True

    torch.set_float32_matmul_precision(precision)
    env = gym.make(env_id)
    if algo == "ppo":
        total = -(-steps // PPO_ROLLOUT) * PPO_ROLLOUT
        venv = VecNormalize(DummyVecEnv([lambda: gym.make(env_id)]), gamma=0.99)
        model = PPO(
            "MlpPolicy",
            venv,
            learning_rate=3e-4,
            n_steps=PPO_ROLLOUT,
            batch_size=64,
            n_epochs=10,
            gamma=0.99,
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.0,
            vf_coef=0.5,
            max_grad_norm=0.5,
            policy_kwargs={
                "net_arch": {"pi": [64, 64], "vf": [64, 64]},
                "activation_fn": torch.nn.Tanh,
            },
            device=device,
            seed=1,
        )
        start = time.perf_counter()
        model.learn(total)
        return total / (time.perf_counter() - start)
    common = {
        "learning_rate": 3e-4,
        "buffer_size": 1_000_000,
        "learning_starts": LEARNING_STARTS,
        "batch_size": 256,
        "tau": 0.005,
        "gamma": 0.99,
        "train_freq": 1,
        "gradient_steps": 1,
        "policy_kwargs": {"net_arch": [256, 256]},
        "device": device,
        "seed": 1,
    }
    if algo == "td3":
        act_dim = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(act_dim), 0.1 * np.ones(act_dim) * env.action_space.high)
        model = TD3(
            "MlpPolicy",
            env,
            action_noise=noise,
            policy_delay=2,
            target_policy_noise=0.2,
            target_noise_clip=0.5,
            **common,
        )
    else:
        model = SAC("MlpPolicy", env, ent_coef="auto", target_update_interval=1, **common)
    window = Window(LEARNING_STARTS)
    model.learn(LEARNING_STARTS + steps, callback=window)
    return steps / (window.end - window.start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--envs", nargs="+", default=["Hopper-v4", "Humanoid-v4"])
    parser.add_argument(
        "--algos", nargs="+", default=["td3", "sac", "ppo"], choices=["td3", "sac", "ppo"]
    )
    parser.add_argument("--steps", type=int, default=3000, help="timed learning steps per run")
    parser.add_argument("--threads", type=int, default=1, help="torch threads, for both libraries")
    parser.add_argument("--device", default="cpu")
    parser.add_argument(
        "--matmul-precision",
        default="highest",
        choices=["highest", "high", "medium"],
        help="float32 matrix-product precision, for both libraries (medium: bfloat16 on AMX CPUs)",
    )
    parser.add_argument("--no-sb3", action="store_true", help="only snapshotrl's runs")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    import platform

    import stable_baselines3

    import snapshotrl

    print(
        f"snapshotrl {snapshotrl.__version__}, Stable-Baselines3 {stable_baselines3.__version__}, torch "
        f"{torch.__version__}, {platform.machine()}, {torch.get_num_threads()} torch thread(s), device {args.device}, "
        f"matmul precision {args.matmul_precision}"
    )
    header = (
        f"{'env':<12} {'algo':<4} {'ours SPS':>9} {'s3rl SPS':>9} {'SB3 SPS':>8} {'ratio':>6} | "
        f"{'env':>5} {'act':>5} {'update':>6} {'rest':>5} | {'wrapper':>7} {'resets':>7} | {'eval':>5}"
    )
    print(header, flush=True)
    for env_id in args.envs:
        dataset = snapshots_for(env_id)
        for algo in args.algos:
            run = (algo, env_id, args.steps)
            ours = run_ours(
                *run, "baseline", args.threads, args.device, None, args.matmul_precision
            )
            s3rl = run_ours(
                *run,
                "s3rl",
                args.threads,
                args.device,
                dataset,
                args.matmul_precision,
                ours["plain_reset"],
            )
            sb3 = float("nan") if args.no_sb3 else run_sb3(*run, args.device, args.matmul_precision)
            shares = ours["shares"]
            print(
                f"{env_id:<12} {algo:<4} {ours['sps']:>9.0f} {s3rl['sps']:>9.0f} {sb3:>8.0f} "
                f"{ours['sps'] / sb3:>5.2f}x | {shares['env']:>5.1%} {shares['action selection']:>5.1%} "
                f"{shares['updates']:>6.1%} {shares['rest']:>5.1%} | {s3rl['shares']['s3rl wrapper']:>7.2%} "
                f"{s3rl['shares']['s3rl resets']:>7.2%} | "
                f"{ours['evaluation']:>5.1%}",
                flush=True,
            )
    print(
        "\nratio: ours / SB3 (baseline runs). env, act, update, rest: shares of our baseline run's wall time. "
        "wrapper: SnapshotReset's own share of the s3rl run's wall time (per step); resets: what its snapshot "
        "starts cost beyond the plain resets they replace (0: no more). eval: the share 3 evaluation "
        "episodes of 1,000 steps every 5,000 steps would take."
    )


if __name__ == "__main__":
    main()
