"""The README's first command.

``snapshotrl demo`` first proves the snapshots exact (collect with the shipped teacher, save,
load, replay from every snapshot), then trains a short TD3 ``baseline`` and ``s3rl`` pair side
by side, prints a table and writes a learning-curve PNG. ``--snapshots-only`` stops after the
first part, which needs no torch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from . import __version__
from .dataset import SnapshotDataset, collect
from .replay import verify
from .snapshot import capture, fingerprint, restore


class LinearPolicy:
    """A fixed random linear controller: ``clip(W @ obs)``, or ``argmax(W @ obs)`` for discrete actions.

    Deterministic (a pure function of the observation), so :func:`snapshotrl.verify` can
    replay it from any snapshot; random enough that its episodes end at many different steps.
    """

    def __init__(self, env: gym.Env, seed: int = 0, gain: float = 0.1) -> None:
        space = env.action_space
        self.discrete = isinstance(space, gym.spaces.Discrete)
        if not (self.discrete or isinstance(space, gym.spaces.Box)):
            raise ValueError(f"LinearPolicy needs a Box or Discrete action space, not {space}")
        n_actions = int(space.n) if self.discrete else int(np.prod(space.shape))
        obs_size = int(np.prod(env.observation_space.shape))
        rng = np.random.default_rng(seed)
        self.weights = gain * rng.standard_normal((n_actions, obs_size)) / np.sqrt(obs_size)
        self.space = space

    def __call__(self, obs: np.ndarray) -> np.ndarray | int:
        scores = self.weights @ np.ravel(obs).astype(np.float64)
        if self.discrete:
            return int(np.argmax(scores)) + int(self.space.start)
        action = np.clip(scores.reshape(self.space.shape), self.space.low, self.space.high)
        return action.astype(self.space.dtype)


def time_per_call(fn: Callable[[], Any], repeats: int = 2000) -> float:
    """Median over 5 rounds of the mean seconds per call of ``fn``."""
    rounds = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            fn()
        rounds.append((time.perf_counter() - start) / repeats)
    return float(np.median(rounds))


def run_demo(
    env_id: str = "Hopper-v4",
    episodes: int = 10,
    every: int = 10,
    seed: int = 0,
    out: str | Path = "snapshots.npz",
    policy: Callable[[Any], Any] | None = None,
    value_fn: Callable[[Any], float] | None = None,
    label: str = "scripted linear policy",
) -> bool:
    """Collect, save, load and verify; print a summary. Returns whether restores were exact.

    Without ``policy`` a scripted one (:class:`LinearPolicy`) is used; it must be deterministic.
    """
    out = Path(out)
    env = gym.make(env_id)
    fingerprint(env)  # an env snapshotrl cannot copy exactly fails here, before any work
    if policy is None:
        policy = LinearPolicy(env, seed=seed)
        value_fn = lambda obs: float(np.linalg.norm(obs))  # noqa: E731
    print(f"snapshotrl {__version__} demo: {env_id}, {label}, seed {seed}")

    dataset = collect(env, policy, episodes=episodes, every=every, seed=seed, value_fn=value_fn)
    lengths, returns = dataset.episode_lengths, dataset.episode_returns
    print(
        f"  collected {episodes} episodes (length {lengths.min()}-{lengths.max()}, return "
        f"{returns.mean():.1f} ± {returns.std():.1f}): {len(dataset)} snapshots, one every "
        f"{every} steps"
    )

    dataset.save(out)
    loaded = SnapshotDataset.load(out)
    size = out.stat().st_size
    print(
        f"  saved {out}: {size / 1024:.1f} KiB on disk, {size / len(loaded):.0f} B per snapshot "
        f"({loaded[0].nbytes} B in memory); loaded back without unpickling"
    )

    fresh = gym.make(env_id)  # never reset: the first restore goes into a fresh env,
    report = verify(loaded, fresh, policy)  # the later ones into an env mid-episode
    verdict = "yes" if report.exact else "NO"
    print(
        f"  replayed the policy from all {report.checked} snapshots ({report.steps} steps, "
        f"first into a fresh env, then into one mid-episode): bit-identical: {verdict}"
    )
    for line in report.mismatches[:5]:
        print(f"    {line}")

    obs, _ = env.reset(seed=seed)
    action = policy(obs)
    snap = capture(env)
    step_s = time_per_call(lambda: (env.step(action), restore(env, snap)), repeats=500)
    capture_s = time_per_call(lambda: capture(env, observation=obs))
    recompute_s = time_per_call(lambda: capture(env))
    restore_s = time_per_call(lambda: restore(env, snap))
    step_s -= restore_s  # the step loop restored after each step, to stay in one state
    share = 100 * (capture_s + restore_s) / step_s
    print(
        f"  cost: capture {capture_s * 1e6:.1f} µs + restore {restore_s * 1e6:.1f} µs = "
        f"{share:.1f}% of one env.step ({step_s * 1e6:.0f} µs); capture without the "
        f"observation at hand {recompute_s * 1e6:.1f} µs"
    )
    env.close()
    fresh.close()
    return report.exact


# --------------------------------------------------------------------------------------
# The training half: baseline vs s3rl, side by side.

DEMO_TRAINING = {
    # Scaled down from the paper's 1M steps / 100k phase / 25k random steps to fit about ten
    # minutes on two CPU cores; K = 6 and T = 100 as in the paper.
    "total_timesteps": 50_000,
    "phase_steps": 20_000,
    "learning_starts": 5_000,
    "eval_every": 2_500,
    "threads": 1,
    "progress": False,
}


def _train_one(args: tuple[str, str, dict, str, str]) -> str:
    from .experiment import run

    algo, method, settings, teacher, out = args
    import warnings

    warnings.filterwarnings("ignore", message=".*is out of date.*")
    return str(run(algo, {**settings, "method": method}, teacher=teacher, out=out))


def _latest(run_dir: Path, method: str) -> str:
    """``s3rl at 12,500 steps: 312`` (its latest evaluation), or that it has none yet."""
    from .runs import RunDir

    returns = RunDir(run_dir).evaluated_returns()
    if not returns:
        return f"{method}: starting"
    step = max(returns)
    return f"{method} at {step:,} steps: {returns[step]:.0f}"


def run_training_demo(
    env_id: str = "Hopper-v4",
    teacher: str = "builtin",
    seed: int = 1,
    out: str | Path = "demo-out",
    total_timesteps: int | None = None,
) -> dict[str, Path]:
    """Train TD3 ``baseline`` and ``s3rl`` in two processes; print a table, write a PNG."""
    import multiprocessing
    from concurrent.futures import ALL_COMPLETED, ProcessPoolExecutor, wait

    from .report.figures import plot_curves, read_curve

    out = Path(out)
    settings = {**DEMO_TRAINING, "env_id": env_id, "seed": seed}
    if total_timesteps is not None:
        settings["total_timesteps"] = total_timesteps
        settings["phase_steps"] = min(settings["phase_steps"], total_timesteps * 2 // 5)
    methods = ("baseline", "s3rl")
    print(
        f"  training TD3 baseline and s3rl on {env_id} for {settings['total_timesteps']:,} steps each "
        f"(snapshot phase {settings['phase_steps']:,}, {settings['learning_starts']:,} random steps first), "
        "in parallel...",
        flush=True,
    )
    import shutil

    from .runs import run_name

    for method in methods:  # the demo's own scratch runs: start afresh each time
        shutil.rmtree(out / run_name(env_id, "td3", method, seed), ignore_errors=True)
    start = time.perf_counter()
    jobs = [("td3", m, settings, teacher, str(out)) for m in methods]
    with ProcessPoolExecutor(
        max_workers=2, mp_context=multiprocessing.get_context("spawn")
    ) as pool:
        futures = [pool.submit(_train_one, job) for job in jobs]
        while not all(f.done() for f in futures):  # a line every 30 s: the runs are minutes long
            if wait(futures, timeout=30, return_when=ALL_COMPLETED).not_done:
                print(
                    "  "
                    + ", ".join(
                        _latest(out / run_name(env_id, "td3", m, seed), m) for m in methods
                    ),
                    flush=True,
                )
        run_dirs = dict(zip(methods, (Path(f.result()) for f in futures)))
    minutes = (time.perf_counter() - start) / 60

    curves = {m: read_curve(run_dirs[m] / "evaluations.csv") for m in methods}
    steps = curves["baseline"][0]
    shown = [
        i
        for i, s in enumerate(steps)
        if s % (4 * settings["eval_every"]) == 0 or i == len(steps) - 1
    ]
    print(f"  done in {minutes:.1f} min. Evaluation return (mean of 3 deterministic episodes):")
    print("    " + "step".rjust(8) + "".join(m.rjust(12) for m in methods))
    for i in shown:
        print("    " + f"{steps[i]:>8,}" + "".join(f"{curves[m][1][i]:12.1f}" for m in methods))
    after = steps > settings["phase_steps"]
    means = {m: curves[m][1][after].mean() for m in methods}
    print(
        f"  mean after the phase: baseline {means['baseline']:.1f}, s3rl {means['s3rl']:.1f} "
        f"(one seed, a short run: an illustration, not evidence)"
    )
    png = plot_curves(
        {m: [run_dirs[m] / "evaluations.csv"] for m in methods},
        out / "learning_curves.png",
        title=f"TD3 on {env_id}: baseline vs S3RL (seed {seed})",
        phase_steps=settings["phase_steps"],
    )
    print(f"  learning curves: {png}")
    return run_dirs
