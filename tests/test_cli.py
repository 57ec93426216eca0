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
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"snapshotrl {snapshotrl.__version__}"
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "demo" in capsys.readouterr().out


def test_console_script_is_installed():
    result = subprocess.run([sys.executable, "-m", "snapshotrl.cli", "--version"], capture_output=True, text=True)
    assert result.returncode == 0 and snapshotrl.__version__ in result.stdout


def test_demo_collects_verifies_and_inspects(tmp_path, capsys):
    out = tmp_path / "demo.npz"
    assert main(["demo", "--episodes", "2", "--every", "5", "--seed", "4", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bit-identical: yes" in text and out.exists()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Hopper-v4" in text and "mjSTATE_INTEGRATION" in text


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["demo", "--env", "NoSuchEnv-v0", "--out", "{tmp}/x.npz"], "NoSuchEnv"),
        (["demo", "--env", "FrozenLake-v1", "--out", "{tmp}/x.npz"], "cannot snapshot FrozenLake"),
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
