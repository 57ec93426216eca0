"""Loading teachers: our files, CleanRL's format (local and hf:// offline), SB3 zips; bad files."""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("torch")
from snapshotrl.algos.td3 import Actor, QNetwork  # noqa: E402
from snapshotrl.teachers import TeacherError, load_teacher  # noqa: E402


@pytest.fixture
def cleanrl_networks():
    env = gym.make("Hopper-v4")
    torch.manual_seed(0)
    low, high = env.action_space.low, env.action_space.high
    return Actor(11, 3, low, high), QNetwork(11, 3), QNetwork(11, 3)


def save_cleanrl(path, networks):
    torch.save(tuple(n.state_dict() for n in networks), path)  # exactly what CleanRL's td3 does
    return path


def check_td3_teacher(teacher, networks):
    actor, qf1, _ = networks
    obs = np.random.default_rng(0).normal(size=11)
    x = torch.as_tensor(obs, dtype=torch.float32)[None]
    with torch.no_grad():
        assert np.allclose(teacher.policy(obs), actor(x)[0].numpy())
        assert teacher.value(obs) == pytest.approx(float(qf1(x, actor(x))[0, 0]))
    assert teacher.algorithm == "td3" and (teacher.obs_dim, teacher.act_dim) == (11, 3)


def test_cleanrl_file_round_trip(tmp_path, cleanrl_networks):
    path = save_cleanrl(tmp_path / "td3_continuous_action.cleanrl_model", cleanrl_networks)
    teacher = load_teacher(path, env_id="Hopper-v4")
    check_td3_teacher(teacher, cleanrl_networks)
    teacher.check_env(gym.make("Hopper-v4"))
    with pytest.raises(TeacherError, match="observations of size 11"):
        teacher.check_env(gym.make("Walker2d-v4"))


def test_hf_source_uses_the_real_download_code_offline(tmp_path, monkeypatch, cleanrl_networks):
    pytest.importorskip("huggingface_hub")
    repo, revision = "cleanrl/Hopper-v4-td3_continuous_action-seed1", "1e14f8f" + "0" * 33
    cache = tmp_path / "hub"
    snapshot_dir = cache / ("models--" + repo.replace("/", "--")) / "snapshots" / revision
    snapshot_dir.mkdir(parents=True)
    save_cleanrl(snapshot_dir / "td3_continuous_action.cleanrl_model", cleanrl_networks)
    refs = cache / ("models--" + repo.replace("/", "--")) / "refs"
    refs.mkdir()
    (refs / "main").write_text(revision)
    monkeypatch.setenv("HF_HUB_CACHE", str(cache))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    import importlib

    import huggingface_hub.constants

    importlib.reload(huggingface_hub.constants)  # it reads the environment at import
    try:
        teacher = load_teacher(f"hf://{repo}")
        assert teacher.env_id == "Hopper-v4" and teacher.source == f"hf://{repo}"
        check_td3_teacher(teacher, cleanrl_networks)
        with pytest.raises(TeacherError, match="could not fetch"):
            load_teacher("hf://cleanrl/Walker2d-v4-td3_continuous_action-seed1")
    finally:
        monkeypatch.undo()
        importlib.reload(huggingface_hub.constants)


def test_own_model_from_a_training_run(tmp_path):
    from snapshotrl.algos.td3 import TD3Config, train

    config = TD3Config(
        total_timesteps=600,
        learning_starts=300,
        eval_every=300,
        checkpoint_every=300,
        batch_size=32,
        out=str(tmp_path / "run"),
        progress=False,
    )
    model = train(config)
    teacher = load_teacher(model, env_id="Hopper-v4")
    assert teacher.algorithm == "td3" and np.isfinite(teacher.value(np.zeros(11)))
    with pytest.raises(TeacherError, match="trained on Hopper-v4, not Walker2d-v4"):
        load_teacher(model, env_id="Walker2d-v4")


def test_sb3_zip(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.TD3(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        learning_starts=50,
        batch_size=16,
        policy_kwargs={"net_arch": [16]},
        seed=0,
        device="cpu",
    )
    model.learn(100)
    model.save(tmp_path / "td3.zip")
    teacher = load_teacher(tmp_path / "td3.zip", env_id="Pendulum-v1")
    obs = np.array([1.0, 0.0, 0.5], dtype=np.float32)
    assert np.allclose(teacher.policy(obs), model.predict(obs, deterministic=True)[0])
    assert teacher.algorithm == "td3" and np.isfinite(teacher.value(obs))


@pytest.mark.parametrize("name", ["garbage.cleanrl_model", "garbage.pt", "garbage.zip"])
def test_corrupt_files_give_a_clear_error(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(os.urandom(200))
    with pytest.raises(TeacherError, match=str(path.name)):
        load_teacher(path, env_id="Hopper-v4")


def test_wrong_cleanrl_contents(tmp_path):
    path = tmp_path / "x.cleanrl_model"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(TeacherError, match="not a CleanRL TD3 model"):
        load_teacher(path)


def test_unknown_sources():
    with pytest.raises(TeacherError, match="no teacher file"):
        load_teacher("/nonexistent/model.pt")
    with pytest.raises(TeacherError, match="no built-in teacher for Ant-v4"):
        load_teacher("builtin", env_id="Ant-v4")
    with pytest.raises(TeacherError, match="hf://<org>/<repo>"):
        load_teacher("hf://just-a-name")


def test_export_a_running_checkpoint(tmp_path):
    from snapshotrl.algos.td3 import TD3Config, train
    from snapshotrl.teachers import export_checkpoint

    config = TD3Config(
        total_timesteps=400,
        learning_starts=200,
        eval_every=200,
        checkpoint_every=200,
        batch_size=32,
        out=str(tmp_path / "run"),
        progress=False,
    )
    model = train(config)
    exported = export_checkpoint(tmp_path / "run", tmp_path / "exported.pt")
    a, b = load_teacher(model, env_id="Hopper-v4"), load_teacher(exported, env_id="Hopper-v4")
    obs = np.linspace(-1, 1, 11)
    assert np.array_equal(a.policy(obs), b.policy(obs)) and a.value(obs) == b.value(obs)
    assert torch.load(exported, weights_only=True)["steps"] == 400

    from snapshotrl.cli import main

    assert (
        main(
            [
                "teacher",
                "export",
                str(tmp_path / "run"),
                "--out",
                str(tmp_path / "t.pt"),
                "--episodes",
                "2",
            ]
        )
        == 0
    )
    import json

    card = json.loads((tmp_path / "t.json").read_text())
    assert card["steps"] == 400 and card["eval_episodes"] == 2 and card["env_id"] == "Hopper-v4"

    # A checkpoint of the layout before the critics were one ensemble: a clear error, no traceback.
    state = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    critics = state["modules"].pop("critics")
    state["modules"]["qf1"] = critics
    torch.save(state, tmp_path / "run" / "checkpoint.pt")
    with pytest.raises(TeacherError, match="older snapshotrl"):
        export_checkpoint(tmp_path / "run", tmp_path / "old.pt")


def test_export_the_best_evaluation(tmp_path):
    import csv
    import json

    from snapshotrl.algos.sac import SACConfig, train
    from snapshotrl.cli import main

    config = SACConfig(
        total_timesteps=600,
        learning_starts=200,
        eval_every=200,
        checkpoint_every=200,
        batch_size=32,
        out=str(tmp_path / "run"),
        progress=False,
    )
    train(config)
    with open(tmp_path / "run" / "evaluations.csv") as f:
        rows = list(csv.DictReader(f))
    best = max(rows, key=lambda r: float(r["return_mean"]))
    assert (
        main(
            [
                "teacher",
                "export",
                str(tmp_path / "run"),
                "--best",
                "--out",
                str(tmp_path / "t.pt"),
                "--episodes",
                "2",
            ]
        )
        == 0
    )
    card = json.loads((tmp_path / "t.json").read_text())
    assert card["steps"] == int(best["step"]) and card["algorithm"] == "sac"
    assert card["selected"] == (
        f"the best of the run's evaluations (3 episodes every 200 steps): "
        f"{float(best['return_mean']):.1f} at step {best['step']} of the run"
    )
    assert "trained_from" not in card
    # Only TD3 runs can be exported from their checkpoint.
    assert main(["teacher", "export", str(tmp_path / "run"), "--out", str(tmp_path / "u.pt")]) == 2
