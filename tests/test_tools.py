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


def test_add_runs_copies_finished_runs_once_without_machine_paths_or_bulk(tmp_path, capsys):
    import json

    add_runs = _tool("add_runs")
    runs, results = tmp_path / "runs", tmp_path / "results"
    for name, steps in (("done", 100), ("killed", 50)):
        run = runs / name
        run.mkdir(parents=True)
        config = {"algorithm": "td3", "env_id": "Pendulum-v1", "total_timesteps": 100}
        (run / "config.json").write_text(json.dumps({**config, "out": str(run)}))
        (run / "evaluations.csv").write_text(
            "step,return_mean,return_std,episode_lengths,returns,wall_time,in_phase,teacher_steps\n"
            f"0,-1.0,0.0,10,-1.0,0.0,0,0\n{steps},-0.5,0.0,10,-0.5,1.0,0,0\n"
        )
        (run / "checkpoint.pt").write_bytes(b"bulk")
        sources = {"teacher": "t.pt", "requested_teacher": "t.pt", "teacher_card_return": 1.0}
        sources |= {"requested_teacher_file": str(tmp_path / "t.pt"), "snapshots": None}
        (run / "sources.json").write_text(json.dumps(sources))
    assert add_runs.main(runs, results) == 0
    assert sorted(p.name for p in results.iterdir()) == ["done"]  # killed is not finished
    copied = results / "done"
    kept = ["config.json", "evaluations.csv", "sources.json"]
    assert sorted(p.name for p in copied.iterdir()) == kept
    assert "out" not in json.loads((copied / "config.json").read_text())
    assert json.loads((copied / "sources.json").read_text()) == {  # the machine's path dropped
        "teacher": "t.pt",
        "requested_teacher": "t.pt",
        "teacher_card_return": 1.0,
        "snapshots": None,
    }
    assert not (results / "sweep_log.jsonl").exists()  # the runs had no sweep log: none made
    (runs / "sweep_log.jsonl").write_text(
        json.dumps({"name": "done", "status": "done"}) + "\n" + json.dumps({"name": "x"}) + "\n"
    )
    (results / "done").rename(results / "elsewhere")  # renamed in results since: still known
    assert add_runs.main(runs, results) == 0 and "nothing new" in capsys.readouterr().out
    assert not (results / "done").exists()
    (results / "elsewhere").rename(results / "done")
    (results / "done" / "evaluations.csv").write_text("step\n")  # other results: not this run
    (results / "done").rename(results / "other")
    assert add_runs.main(runs, results) == 0
    log = (results / "sweep_log.jsonl").read_text().splitlines()
    assert [json.loads(line)["name"] for line in log] == ["done"]  # its own lines only


def test_halfcheetah_posture_tells_upright_from_on_its_back(tmp_path, capsys):
    import gymnasium as gym

    from snapshotrl.builtin import builtin_model

    tool = _tool("halfcheetah_posture")
    env = gym.make("HalfCheetah-v4")
    env.reset(seed=0)
    assert tool.posture(env) > 0.99  # the env starts upright
    qpos, qvel = env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()
    qpos[tool.PITCH] = np.pi
    env.unwrapped.set_state(qpos, qvel)
    assert tool.posture(env) < -0.99
    # The shipped PPO teacher runs upright, all the way (its card: about 5,000).
    teacher = builtin_model("HalfCheetah-v4", "ppo")
    ret, cosine, back = tool.play(teacher, episodes=1, seed=100)
    assert ret > 4000 and cosine > 0.9 and back == 0.0
    assert tool.main([str(teacher), "--episodes", "1"]) == 0
    assert "HalfCheetah-v4-ppo.pt" in capsys.readouterr().out


def test_phase_split_gives_old_runs_the_record_a_new_run_writes(tmp_path, capsys):
    """A finished s3rl+mix run writes its phase split in done.json; the same run in a results
    folder without it (as runs made before it was recorded) gets the same split from the run's
    checkpoint. Another run of the same name (other evaluations) is left alone."""
    import json
    import shutil

    import snapshotrl
    from snapshotrl.algos.td3 import TD3Config, train

    runs, results = tmp_path / "runs", tmp_path / "results"
    ds = snapshotrl.collect(
        "Hopper-v4", lambda obs: np.zeros(3), episodes=2, every=5, seed=0, value_fn=lambda o: 0.0
    )
    settings = dict(
        env_id="Hopper-v4", method="s3rl+mix", mix_from=0.5, mix_to=0.5, clusters=1, truncate=10,
        total_timesteps=300, learning_starts=100, batch_size=16, eval_every=150, eval_episodes=1,
        phase_steps=200, progress=False, threads=1,
    )  # fmt: skip
    train(TD3Config(**settings, out=str(runs / "a")), ds)
    train(TD3Config(**settings, seed=2, out=str(runs / "b")), ds)
    new = json.loads((runs / "a" / "done.json").read_text())["phase"]
    assert new["snapshot_starts"] > 0 and new["plain_starts"] > 0
    assert new["snapshot_steps"] + new["plain_steps"] == 200
    for name, source in (("a", "a"), ("b", "a")):  # results/b holds a's evaluations: not b
        kept = results / name
        kept.mkdir(parents=True)
        for f in ("config.json", "evaluations.csv"):
            shutil.copy(runs / source / f, kept / f)
        (kept / "done.json").write_text(json.dumps({"steps": 300, "total_timesteps": 300}))
    tool = _tool("phase_split")
    assert tool.main(runs, results) == 0
    assert json.loads((results / "a" / "done.json").read_text())["phase"] == new
    assert "phase" not in json.loads((results / "b" / "done.json").read_text())
    assert capsys.readouterr().out.splitlines()[-1] == "1 runs given their phase split"
    assert tool.main(runs, results) == 0  # once only
    assert capsys.readouterr().out.splitlines()[-1] == "0 runs given their phase split"


def test_critic_trace_averages_each_part_of_the_run_and_names_a_missing_tag(tmp_path, capsys):
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(tmp_path))
    for step in range(0, 100_000, 1000):  # a loss of 1 for the first half of the run, then 100
        writer.add_scalar("losses/qf_loss", 1.0 if step < 50_000 else 100.0, step)
    writer.close()
    trace = _tool("critic_trace")
    assert (
        trace.main([str(tmp_path), "--tag", "losses/qf_loss", "losses/nope", "--parts", "2"]) == 0
    )
    out = capsys.readouterr().out
    assert "100 points from 0 to 99,000, min 1, max 100" in out
    assert out.split("\n")[0].endswith("0k:1 50k:100")  # each half's mean, at its first step
    assert "losses/nope: not in" in out
    trace.main([str(tmp_path), "--tag", "losses/qf_loss", "--from", "200000"])
    assert "nothing logged from step 200,000" in capsys.readouterr().out
