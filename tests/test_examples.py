"""The examples the README points to run end to end (tiny step counts)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.mark.parametrize(
    ("script", "extra"),
    [
        ("cleanrl_td3.py", ["--learning-starts", "200"]),
        ("sb3_td3.py", []),
        ("sb3_vec_env.py", ["--algo", "SAC", "--n-envs", "2"]),
    ],
)
def test_example_runs(tmp_path, script, extra):
    pytest.importorskip("torch")
    if script.startswith("sb3_"):
        pytest.importorskip("stable_baselines3")
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--steps", "500", "--phase-steps", "250", *extra],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "started from snapshots" in result.stdout
