"""How far PPO's normalisation statistics, as a run kept them, are from the states its policy
visits from the env's own starts: the paper's third reason why S3RL helps PPO little (the
snapshot phase shifts the observation and reward normalisation).

    python tools/ppo_normalisation_shift.py RUN [--episodes 10] [--seed 0]

RUN is a PPO run trained with ``--keep-models N``. For each kept model (but step 0's), its deterministic
policy plays ``--episodes`` episodes from plain resets, and the script prints, over the
observation's dimensions, how far the mean of those states is from the saved running mean, in
the saved running standard deviations (median and largest dimension), and the ratio of their
standard deviation to the saved one (median, and the dimension furthest from 1, as a ratio
above 1 either way). ``reward scale`` is the running standard deviation of the discounted
return that rewards are divided by. A normaliser fitted to the same states would give shifts
near 0 and ratios near 1; the rows after the phase show how quickly the run's own statistics
come back to what its policy sees.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from snapshotrl.runs import RunDir  # noqa: E402
from snapshotrl.teachers import load_teacher  # noqa: E402


def visited_states(model: Path, env_id: str, episodes: int, seed: int) -> np.ndarray:
    policy = load_teacher(model, env_id=env_id).policy
    env = gym.make(env_id)
    states = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done = False
        while not done:
            states.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            done = terminated or truncated
    return np.asarray(states, np.float64)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", message=".*is out of date.*")
    run = RunDir(args.run)
    config = run.read_config() or {}
    if config.get("algorithm") != "ppo":
        print(f"{args.run}: not a PPO run", file=sys.stderr)
        return 2
    models = sorted(run.root.glob("models/model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    models = [m for m in models if m.stem != "model_0"]  # statistics of one observation
    if not models:
        print(f"{args.run}: no kept models (train with --keep-models N)", file=sys.stderr)
        return 2
    env_id, phase = config["env_id"], config.get("phase_steps", 0)
    print(f"{env_id} {config.get('method')} seed {config.get('seed')}, phase {phase} steps")
    print(
        "step | in phase | states | mean shift, sd: median / max | sd ratio: median / worst"
        " | reward scale"
    )
    for model in models:
        step = int(model.stem.split("_")[1])
        saved = torch.load(model, weights_only=True)
        mean, var = saved["obs_rms"]["mean"].numpy(), saved["obs_rms"]["var"].numpy()
        sd = np.sqrt(var + 1e-8)
        states = visited_states(model, env_id, args.episodes, args.seed)
        shift = np.abs(states.mean(0) - mean) / sd
        ratio = states.std(0) / sd
        worst = ratio[np.argmax(np.maximum(ratio, 1 / np.maximum(ratio, 1e-12)))]
        scale = float(np.sqrt(saved["return_rms"]["var"].numpy() + 1e-8))
        print(
            f"{step} | {'yes' if step < phase else 'no'} | {len(states)} | "
            f"{np.median(shift):.2f} / {shift.max():.2f} | {np.median(ratio):.2f} / {worst:.2f}"
            f" | {scale:.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
