"""The snapshotrl command: --help, --version, demo, inspect, and one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

import snapshotrl
from snapshotrl.cli import main


def test_version_and_help(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert (
        exit_.value.code == 0
        and capsys.readouterr().out.strip() == f"snapshotrl {snapshotrl.__version__}"
    )
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "demo" in capsys.readouterr().out


def test_console_script_is_installed():
    result = subprocess.run(
        [sys.executable, "-m", "snapshotrl.cli", "--version"], capture_output=True, text=True
    )
    assert result.returncode == 0 and snapshotrl.__version__ in result.stdout


def test_demo_collects_verifies_and_inspects(tmp_path, capsys):
    argv = [
        "demo",
        "--snapshots-only",
        "--episodes",
        "2",
        "--every",
        "5",
        "--seed",
        "4",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    out = tmp_path / "snapshots.npz"
    assert "bit-identical: yes" in text and out.exists()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Hopper-v4" in text and "mjSTATE_INTEGRATION" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--snapshots-only", "--env", "NoSuchEnv-v0", "--out", "{tmp}/x"], "NoSuchEnv"),
        (
            ["demo", "--snapshots-only", "--env", "FrozenLake-v1", "--out", "{tmp}/x"],
            "cannot snapshot FrozenLake",
        ),
        (
            ["demo", "--env", "InvertedDoublePendulum-v4", "--out", "{tmp}/x"],
            "no built-in teacher for InvertedDoublePendulum-v4",  # an env no teacher ships for
        ),
        (["inspect", "{tmp}/missing.npz"], "no snapshot dataset"),
        (["inspect", "{tmp}/garbage.npz"], "not a readable snapshot dataset"),
    ],
)
def test_errors_are_one_line_and_nonzero(tmp_path, capsys, argv, message):
    (tmp_path / "garbage.npz").write_bytes(b"garbage")
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and err.startswith("snapshotrl: error:")


def test_bad_counts_are_usage_errors(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["demo", "--episodes", "0"])
    assert exit_.value.code == 2 and "positive integer" in capsys.readouterr().err


def test_training_demo_with_a_teacher(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from snapshotrl.algos.td3 import TD3Config, train

    teacher = train(
        TD3Config(
            total_timesteps=300,
            learning_starts=200,
            eval_every=300,
            batch_size=32,
            progress=False,
            out=str(tmp_path / "teacher"),
        )
    )
    argv = [
        "demo",
        "--teacher",
        str(teacher),
        "--total-timesteps",
        "500",
        "--episodes",
        "2",
        "--out",
        str(tmp_path / "d"),
    ]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "bit-identical: yes" in text and "baseline" in text and "s3rl" in text
    assert (tmp_path / "d" / "runs" / "learning_curves.png").stat().st_size > 10_000


def test_a_reader_that_leaves_early_is_not_an_error(tmp_path):
    """`snapshotrl sweep --dry-run | head -1`: the closed pipe ends the listing quietly."""
    seeds = [str(seed) for seed in range(1, 3001)]  # more lines than a pipe buffers
    argv = [
        "sweep",
        "--out",
        str(tmp_path),
        "--env",
        "Pendulum-v1",
        "--method",
        "baseline",
        "--seed",
        *seeds,
        "--dry-run",
    ]
    process = subprocess.Popen(
        [sys.executable, "-m", "snapshotrl.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert process.stdout.readline().startswith(b"new")
    process.stdout.close()
    err = process.stderr.read().decode()
    assert process.wait(timeout=120) == 141 and "Traceback" not in err and "BrokenPipe" not in err


def test_a_broken_pipe_that_is_not_stdout_is_an_error(monkeypatch):
    from snapshotrl import cli

    def broken(args):
        raise BrokenPipeError("a worker's pipe")

    monkeypatch.setattr(cli, "_sweep", broken)
    monkeypatch.setattr(cli, "_stdout_reader_left", lambda: False)
    with pytest.raises(BrokenPipeError):
        main(["sweep", "--env", "Hopper-v4", "--dry-run"])


def test_a_core_only_install_names_the_extra_it_lacks(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torch'] = None\n"
        "from snapshotrl.cli import main\n"
        f"sys.exit(main(['collect', '--env', 'Hopper-v4', '--teacher', 'builtin', '--out', {str(tmp_path / 'x.npz')!r}]))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 2 and "pip install 'snapshotrl[train]'" in result.stderr
    assert "Traceback" not in result.stderr


def test_make_vector_env_takes_gymnasiums_name_for_the_mode():
    import gymnasium as gym
    import numpy as np

    import snapshotrl

    ds = snapshotrl.collect("Pendulum-v1", lambda o: np.zeros(1), episodes=1, every=50)
    venv = snapshotrl.make_vector_env(
        "Pendulum-v1", 2, ds, vectorization_mode="sync", clusters=None
    )
    assert isinstance(venv, gym.vector.SyncVectorEnv)
