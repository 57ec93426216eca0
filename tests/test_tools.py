"""The scripts in tools/ that the docs quote numbers from."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import torch

TOOLS = Path(__file__).resolve().parents[1] / "tools"


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, TOOLS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_normalisation_shift_compares_saved_statistics_with_the_visited_states(tmp_path, capsys):
    from snapshotrl.algos.ppo import PPOConfig, train

    config = PPOConfig(
        total_timesteps=512,
        num_steps=128,
        num_minibatches=2,
        eval_every=256,
        eval_episodes=1,
        keep_models=256,
        out=str(tmp_path / "run"),
        progress=False,
    )
    train(config)
    shift = _tool("ppo_normalisation_shift")
    assert shift.main([str(tmp_path / "run"), "--episodes", "2"]) == 0
    rows = [line.split(" | ") for line in capsys.readouterr().out.splitlines()[2:]]
    assert [row[0] for row in rows] == ["256", "512"]  # step 0's statistics are skipped
    # the numbers are those of the states the model's policy visits, against its statistics
    model = torch.load(tmp_path / "run" / "models" / "model_512.pt", weights_only=True)
    states = shift.visited_states(tmp_path / "run" / "models" / "model_512.pt", "Hopper-v4", 2, 0)
    sd = np.sqrt(model["obs_rms"]["var"].numpy() + 1e-8)
    median_shift = np.median(np.abs(states.mean(0) - model["obs_rms"]["mean"].numpy()) / sd)
    assert rows[1][2] == str(len(states)) and rows[1][3].startswith(f"{median_shift:.2f} / ")
    assert shift.main([str(tmp_path)]) == 2  # not a run
    assert "not a PPO run" in capsys.readouterr().err
