"""Settings are described once (algos/config.py) and every user of them agrees: CLI flags,
sweep checks, variant tags, the resume rule; run directories hold no machine paths."""

import argparse
import dataclasses
import json
import subprocess
import sys

import pytest

from snapshotrl.algos import cli_args
from snapshotrl.algos.config import (
    CONFIGS,
    EXECUTION,
    IDENTITY,
    LENGTH,
    METHOD,
    PROTOCOL,
    RunConfig,
    check_settings,
    defaults,
    kind_of,
    minimum_of,
    record,
)
from snapshotrl.cli import main
from snapshotrl.runs import RunDir, conflicting_settings
from snapshotrl.sweep import variant_tag


def int_fields():
    for algo, config in CONFIGS.items():
        for f in dataclasses.fields(config):
            if str(f.type) == "int":
                yield algo, config, f


@pytest.mark.parametrize(
    ("algo", "config", "f"), list(int_fields()), ids=lambda x: getattr(x, "name", str(x))
)
def test_the_cli_and_the_sweep_take_the_same_integers(algo, config, f):
    low = minimum_of(f)
    parser = argparse.ArgumentParser(exit_on_error=False)
    cli_args.add_config_arguments(parser, config)
    flag = "--" + f.name.replace("_", "-")
    assert getattr(parser.parse_args([flag, str(low)]), f.name) == low
    assert check_settings(config, algo, {f.name: low}) == {f.name: low}
    with pytest.raises((SystemExit, argparse.ArgumentError)):
        parser.parse_args([flag, str(low - 1)])
    with pytest.raises(ValueError, match=f.name):
        check_settings(config, algo, {f.name: low - 1})


def test_learning_starts_may_be_zero_everywhere(capsys):
    from snapshotrl.algos import td3

    parser = argparse.ArgumentParser()
    cli_args.add_config_arguments(parser, td3.TD3Config)
    assert parser.parse_args(["--learning-starts", "0"]).learning_starts == 0
    assert check_settings(td3.TD3Config, "td3", {"learning_starts": 0}) == {"learning_starts": 0}


def test_every_setting_has_a_kind_and_the_kinds_decide_tags_and_resumes():
    config = CONFIGS["td3"]
    kinds = {f.name: kind_of(f) for f in dataclasses.fields(config)}
    assert (
        kinds["seed"] == IDENTITY
        and kinds["total_timesteps"] == LENGTH
        and kinds["eval_every"] == PROTOCOL
    )
    assert (
        kinds["threads"] == EXECUTION
        and kinds["clusters"] == METHOD
        and kinds["learning_rate"] == "hyper"
    )
    # A tag for a method setting the method uses and for a hyper-parameter; none for the rest.
    assert (
        variant_tag("td3", {"method": "s3rl", "clusters": 3, "eval_every": 1000, "threads": 2})
        == "K3"
    )
    assert (
        variant_tag("td3", {"method": "baseline", "clusters": 3, "batch_size": 32})
        == "batch_size32"
    )
    # A resume may change how a run is executed and extend it; nothing else.
    before = record(config(), "td3")
    assert conflicting_settings(before, {**before, "threads": 4, "device": "cuda"}, config) == []
    assert conflicting_settings(before, {**before, "total_timesteps": 2_000_000}, config) == []
    assert conflicting_settings(before, {**before, "total_timesteps": 10}, config) == [
        "total_timesteps"
    ]
    assert conflicting_settings(before, {**before, "eval_every": 10, "seed": 9}, config) == [
        "eval_every",
        "seed",
    ]
    ppo = CONFIGS["ppo"]  # its learning-rate schedule spans the run: not even an extension
    assert conflicting_settings(
        record(ppo(), "ppo"), record(ppo(total_timesteps=2_000_000), "ppo"), ppo
    ) == ["total_timesteps"]


def test_config_json_holds_no_machine_path(tmp_path):
    config = CONFIGS["td3"](out=str(tmp_path / "somewhere" / "run"))
    assert "out" not in record(config, "td3") and record(config, "td3")["algorithm"] == "td3"
    assert set(record(config, "td3")) == {"algorithm"} | (set(defaults(config)) - {"out"})


def test_train_takes_every_hyper_parameter_with_set(tmp_path, capsys):
    argv = [
        "train",
        "--env",
        "Pendulum-v1",
        "--method",
        "baseline",
        "--total-timesteps",
        "300",
        "--eval-every",
        "300",
        "--set",
        "learning_starts=100",
        "--set",
        "batch_size=16",
        "--threads",
        "1",
        "--clusters",
        "3",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    # named as the sweep names the same run: the settings off their defaults make its tag; a
    # method setting the baseline does not read makes none, and is recorded at its default
    assert "baseline does not use clusters: left at its default" in capsys.readouterr().err
    run = RunDir(tmp_path / "Pendulum-v1__td3__baseline__seed1__batch_size16__learning_starts100")
    config = run.read_config()
    assert (
        config["learning_starts"] == 100 and config["batch_size"] == 16 and config["threads"] == 1
    )
    assert config["clusters"] == 6 and "out" not in config and run.finished()
    assert (
        main(
            [
                "train",
                "--env",
                "Pendulum-v1",
                "--seed",
                "2",
                "--set",
                "seed=3",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "given both as a flag and with --set" in capsys.readouterr().err
    assert (
        main(["train", "--env", "Pendulum-v1", "--set", "policy_lr=1", "--out", str(tmp_path)]) == 2
    )
    assert "td3 has no setting policy_lr" in capsys.readouterr().err


def test_train_flags_are_runconfig_fields_with_its_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = capsys.readouterr().out
    for f in dataclasses.fields(RunConfig):
        if f.name not in ("env_id", "out"):
            assert "--" + f.name.replace("_", "-") in text, f.name


def test_a_torn_last_evaluation_row_is_dropped_and_redone(tmp_path):
    run = RunDir(tmp_path)
    run.append_evaluation(0, [1.0], [5], wall_time=0.1, in_phase=False)
    run.append_evaluation(100, [2.0], [5], wall_time=0.2, in_phase=False)
    with open(run.evaluations, "a") as f:
        f.write("200,3.0")  # killed mid-row
    assert list(run.evaluated_returns()) == [0, 100]
    run.drop_evaluations_after(100)
    assert run.evaluations.read_text().splitlines()[-1].startswith("100,")
    with open(run.evaluations, "a") as f:
        f.write("oops\n")
    run.append_evaluation(200, [3.0], [5], wall_time=0.3, in_phase=False)
    with pytest.raises(ValueError, match="broken row"):
        run.read_evaluations()


def test_reports_and_sweeps_import_no_torch():
    code = "import sys; sys.modules['torch'] = None; import snapshotrl.report, snapshotrl.sweep, snapshotrl.runs"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_committed_results_hold_no_machine_paths():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "results"
    for path in root.rglob("config.json"):
        config = json.loads(path.read_text())
        assert "out" not in config, path
        for setting in ("init_from", "init_buffer"):
            assert not str(config.get(setting, "")).startswith("/"), (path, setting)
    for path in root.rglob("sources.json"):  # the files a run resolved its sources to, dropped
        sources = json.loads(path.read_text())
        absolute = [k for k, v in sources.items() if isinstance(v, str) and v.startswith("/")]
        assert not absolute, (path, absolute)
