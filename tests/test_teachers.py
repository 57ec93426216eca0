"""Loading teachers: our files, CleanRL's format (local and hf:// offline), SB3 zips; bad files."""

from __future__ import annotations

import json
import os
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

pytest.importorskip("torch")
from snapshotrl.algos.td3 import Actor, QNetwork  # noqa: E402
from snapshotrl.teachers import TeacherError, builtin_teachers, load_teacher  # noqa: E402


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
    with pytest.raises(TeacherError, match="no built-in teacher for InvertedDoublePendulum-v4"):
        load_teacher("builtin", env_id="InvertedDoublePendulum-v4")  # none ships for it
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
    assert card["values"].startswith("min(Q1, Q2)(s, pi(s))")  # what Status Classification uses
    assert card["selected"] == (
        f"the best of the run's evaluations (3 episodes every 200 steps): "
        f"{float(best['return_mean']):.1f} at step {best['step']} of the run"
    )
    assert "trained_from" not in card
    # Only TD3 runs can be exported from their checkpoint.
    assert main(["teacher", "export", str(tmp_path / "run"), "--out", str(tmp_path / "u.pt")]) == 2


# --------------------------------------------------------------------------------------
# Built-in teachers of several algorithms: which one `builtin` means


@pytest.fixture
def shipped_ppo(tmp_path, monkeypatch):
    """The package's teacher folder as it is once a PPO teacher ships for Hopper-v4: the real
    TD3 teacher and a (barely trained) PPO one with a card."""
    from snapshotrl import builtin
    from snapshotrl.algos.ppo import PPOConfig, train

    folder = tmp_path / "builtin_teachers"
    folder.mkdir()
    for name in ("Hopper-v4-td3.pt", "Hopper-v4-td3.json"):
        shutil.copy(builtin._folder() / name, folder / name)
    config = PPOConfig(
        total_timesteps=256,
        num_steps=128,
        num_minibatches=2,
        update_epochs=1,
        eval_every=128,
        eval_episodes=1,
        out=str(tmp_path / "ppo"),
        progress=False,
    )
    shutil.copy(train(config), folder / "Hopper-v4-ppo.pt")
    card = {"env_id": "Hopper-v4", "algorithm": "ppo", "eval_return_mean": 123.0}
    (folder / "Hopper-v4-ppo.json").write_text(json.dumps(card))
    monkeypatch.setattr(builtin, "_folder", lambda: folder)
    return folder


def test_builtin_means_the_students_algorithm_where_the_env_has_one(shipped_ppo, capsys):
    from snapshotrl.builtin import builtin_card

    def source(spec, algorithm):
        teacher = load_teacher(spec, env_id="Hopper-v4", algorithm=algorithm)
        assert teacher.algorithm == teacher.source.split(":")[1]
        return teacher.source

    assert source("builtin", "ppo") == "builtin:ppo"
    assert source("builtin", "td3") == "builtin:td3"
    assert source("builtin", "sac") == "builtin:td3"  # none of its own: TD3's
    assert source("builtin", None) == "builtin:td3"
    assert source("builtin:ppo", "td3") == "builtin:ppo"  # asked for by name
    assert source("builtin:td3", "ppo") == "builtin:td3"
    with pytest.raises(
        TeacherError,
        match="no built-in sac teacher for Hopper-v4; built-in for Hopper-v4: ppo, td3",
    ):
        load_teacher("builtin:sac", env_id="Hopper-v4")
    with pytest.raises(TeacherError, match="unknown teacher 'builtin:dqn'"):
        load_teacher("builtin:dqn", env_id="Hopper-v4")
    with pytest.raises(TeacherError, match="'builtin:' is not a built-in teacher"):
        load_teacher("builtin:", env_id="Hopper-v4")
    with pytest.raises(TeacherError, match="no built-in teacher for Ant-v4; built-in: Hopper-v4"):
        load_teacher("builtin", env_id="Ant-v4", algorithm="ppo")
    with pytest.raises(
        TeacherError, match="no built-in ppo teacher for Ant-v4; built-in ppo: Hopper"
    ):
        load_teacher("builtin:ppo", env_id="Ant-v4")  # lists the envs that have one of that kind
    assert builtin_teachers("ppo") == {"Hopper-v4": shipped_ppo / "Hopper-v4-ppo.pt"}
    assert builtin_teachers() == {"Hopper-v4": shipped_ppo / "Hopper-v4-td3.pt"}
    assert builtin_card("Hopper-v4", "ppo")["eval_return_mean"] == 123.0
    assert builtin_card("Hopper-v4")["algorithm"] == "td3"  # what reports normalise with
    from snapshotrl.cli import main

    assert main(["teacher", "list"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert [r.split(" | ")[1] for r in rows] == ["builtin:ppo", "builtin:td3"]
    assert rows[0].endswith("| ? | 123 | ppo |")  # a card with only a score
    assert rows[1].endswith("| td3, sac |")


def test_a_ppo_teachers_values_are_its_critic_on_normalised_observations(shipped_ppo):
    from snapshotrl.algos.ppo import Agent, RunningMeanStd, normalize_obs

    state = torch.load(shipped_ppo / "Hopper-v4-ppo.pt", weights_only=True)
    agent = Agent(11, 3)
    agent.load_state_dict(state["agent"])
    rms = RunningMeanStd((11,))
    rms.load_state_dict(state["obs_rms"])
    assert rms.count > 100  # learned statistics: normalising changes the observation
    teacher = load_teacher("builtin", env_id="Hopper-v4", algorithm="ppo")
    obs = np.random.default_rng(0).normal(1.0, 2.0, 11)
    with torch.no_grad():
        expected = float(agent.critic(torch.as_tensor(normalize_obs(obs, rms))[None])[0, 0])
        raw = float(agent.critic(torch.as_tensor(obs, dtype=torch.float32)[None])[0, 0])
    assert teacher.value(obs) == pytest.approx(expected, abs=1e-6)
    assert abs(expected - raw) > 1e-4
    with torch.no_grad():
        mean = agent.actor_mean(torch.as_tensor(normalize_obs(obs, rms))[None])[0].numpy()
    np.testing.assert_allclose(teacher.policy(obs), np.clip(mean, -1, 1), atol=1e-6)


def test_runs_record_which_builtin_teacher_they_learned_from(shipped_ppo, tmp_path):
    """A PPO student's `builtin` is the PPO teacher (sources.json and the dataset say so); a
    run recorded before, with plain `builtin` (then TD3's), is no longer what a sweep asks for."""
    from snapshotrl import experiment
    from snapshotrl.sweep import conflicts, grid, variant_tag

    settings = {
        "env_id": "Hopper-v4",
        "method": "s3rl",
        "seed": 3,
        "total_timesteps": 256,
        "num_steps": 128,
        "num_minibatches": 2,
        "update_epochs": 1,
        "eval_every": 128,
        "eval_episodes": 1,
        "phase_steps": 128,
        "progress": False,
    }
    (cell,) = grid({"algo": "ppo", "teacher": "builtin", **settings})
    out = str(tmp_path / "runs")
    run_dir = experiment.run("ppo", settings, teacher="builtin", out=out, tag=cell.tag)
    sources = json.loads((run_dir / "sources.json").read_text())
    assert (sources["requested_teacher"], sources["teacher"]) == ("builtin", "builtin:ppo")
    assert sources["teacher_card_return"] == 123.0
    from snapshotrl.dataset import SnapshotDataset

    kept = SnapshotDataset.load(run_dir / "snapshots.npz")
    assert kept.metadata["collection"]["teacher"] == "builtin:ppo"
    assert cell.name == run_dir.name and conflicts(cell, out) == []
    (sources_path := run_dir / "sources.json").write_text(
        json.dumps({**sources, "teacher": "builtin"})  # as runs before this version wrote it
    )
    assert conflicts(cell, out) == ["teacher"]
    with pytest.raises(ValueError, match="started with teacher 'builtin:td3', not 'builtin:ppo'"):
        experiment.run("ppo", settings, teacher="builtin", out=out, tag=cell.tag, resume=True)
    # Results copied in (tools/add_runs.py) get the name of what plain `builtin` was then.
    from snapshotrl.runs import RunDir

    assert RunDir(run_dir).upgrade_sources() and not RunDir(run_dir).upgrade_sources()
    assert json.loads(sources_path.read_text())["teacher"] == "builtin:td3"
    # A run from a dataset, asked for no teacher: its dataset's plain builtin is TD3's too.
    sources_path.write_text(json.dumps({"requested_teacher": None, "teacher": "builtin"}))
    assert RunDir(run_dir).upgrade_sources()
    assert json.loads(sources_path.read_text()) == {
        "requested_teacher": None,
        "teacher": "builtin:td3",
    }
    sources_path.write_text(json.dumps(sources))
    # Tags: builtin, or the built-in teacher of the student's own algorithm, is no variant;
    # another built-in one is, whatever is shipped (names never change when a teacher ships).
    ppo = {"env_id": "Hopper-v4", "method": "s3rl"}
    assert variant_tag("ppo", ppo, teacher="builtin:ppo") == ""
    assert variant_tag("ppo", ppo, teacher="builtin:td3") == "teacher-builtin-td3"
    assert variant_tag("td3", ppo, teacher="builtin:td3") == ""
    assert variant_tag("sac", ppo, teacher="builtin:sac") == ""  # none shipped: still no tag
    both = grid({"env": "Hopper-v4", "method": "s3rl", "teacher": ["builtin", "builtin:td3"]})
    assert [c.name for c in both] == ["Hopper-v4__td3__s3rl__seed1"]  # one teacher, one cell


def test_sac_values_are_the_smaller_critic_at_the_deterministic_action(tmp_path):
    """Ours and SB3's, read safely or with SB3's own loader: the same value of a state however
    often, and in whatever order, states are valued."""
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), device="cpu", seed=0, policy_kwargs={"net_arch": [16]}
    )
    model.save(tmp_path / "sac.zip")
    obs = np.array([0.6, 0.8, -0.3], dtype=np.float32)
    with torch.no_grad():
        x = torch.as_tensor(obs)[None]
        expected = float(
            torch.min(*model.policy.critic(x, model.policy.actor(x, deterministic=True)))
        )
    for trust in (False, True):
        teacher = load_teacher(tmp_path / "sac.zip", env_id="Pendulum-v1", trust_pickle=trust)
        first = teacher.value(obs)
        teacher.value(-obs)
        assert teacher.value(obs) == first == pytest.approx(expected, abs=1e-5), trust

    from snapshotrl.algos.sac import SACConfig, train

    config = SACConfig(
        env_id="Pendulum-v1",
        total_timesteps=300,
        learning_starts=100,
        eval_every=300,
        batch_size=16,
        out=str(tmp_path / "run"),
        progress=False,
    )
    ours = load_teacher(train(config), env_id="Pendulum-v1")
    state = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    from snapshotrl.algos.sac import Actor, SoftQNetwork

    actor = Actor(3, 1, np.array([-2.0]), np.array([2.0]))
    actor.load_state_dict(state["actor"])
    critics = [SoftQNetwork(3, 1), SoftQNetwork(3, 1)]
    for critic, name in zip(critics, ("qf1", "qf2")):
        critic.load_state_dict(state[name])
    with torch.no_grad():
        action = actor.get_action(x)[2]
        expected = float(torch.min(critics[0](x, action), critics[1](x, action)))
    first = ours.value(obs)
    ours.value(-obs)
    assert ours.value(obs) == first == pytest.approx(expected, abs=1e-6)


def test_every_shipped_card_says_what_its_values_are():
    from snapshotrl.builtin import shipped
    from snapshotrl.teachers import VALUES

    for (env_id, algorithm), model in shipped().items():
        card = json.loads(model.with_suffix(".json").read_text())
        assert (card["env_id"], card["algorithm"]) == (env_id, algorithm)
        assert card["values"] == VALUES[algorithm], model.name


def test_train_says_when_builtin_falls_back_to_another_algorithms_teacher(
    tmp_path, capsys, monkeypatch
):
    from snapshotrl import builtin, experiment
    from snapshotrl.cli import main

    folder = tmp_path / "builtin_teachers"  # Hopper-v4 with its TD3 teacher alone, whatever ships
    folder.mkdir()
    for name in ("Hopper-v4-td3.pt", "Hopper-v4-td3.json"):
        shutil.copy(builtin._folder() / name, folder / name)
    monkeypatch.setattr(builtin, "_folder", lambda: folder)
    real_collect = experiment.collect  # one teacher episode is enough to see which teacher
    monkeypatch.setattr(
        experiment, "collect", lambda *a, **kw: real_collect(*a, **{**kw, "episodes": 1})
    )

    argv = ["train", "--env", "Hopper-v4", "--method", "s3rl", "--total-timesteps", "200"]
    argv += ["--set", "learning_starts=200", "--eval-every", "200", "--eval-episodes", "1"]
    argv += ["--no-progress", "--out", str(tmp_path)]
    assert main([*argv, "--algo", "sac"]) == 0
    assert (
        "teacher: builtin:td3 (no sac teacher is shipped for Hopper-v4" in capsys.readouterr().err
    )
    assert main([*argv, "--algo", "td3"]) == 0
    assert "teacher:" not in capsys.readouterr().err  # its own algorithm's: nothing to say


def test_teachers_of_several_levels_from_one_run(tmp_path, capsys):
    """keep_models keeps the model of every evaluation at its multiples; `teacher export --step`
    makes any of them a teacher, with a card that says where it came from."""
    from snapshotrl.algos.td3 import TD3Config, train
    from snapshotrl.cli import main

    config = TD3Config(
        total_timesteps=600,
        learning_starts=200,
        eval_every=100,
        eval_episodes=1,
        keep_models=200,
        batch_size=32,
        out=str(tmp_path / "run"),
        progress=False,
    )
    train(config)
    kept = sorted(p.name for p in (tmp_path / "run" / "models").iterdir())
    assert kept == ["model_0.pt", "model_200.pt", "model_400.pt", "model_600.pt"]
    with open(tmp_path / "run" / "evaluations.csv") as f:
        at_400 = next(r for r in f.read().splitlines() if r.startswith("400,")).split(",")[1]
    argv = ["teacher", "export", str(tmp_path / "run"), "--out", str(tmp_path / "t400.pt")]
    assert main([*argv, "--step", "400", "--episodes", "2"]) == 0
    card = json.loads((tmp_path / "t400.json").read_text())
    assert card["trained_with"].startswith("snapshotrl ")  # the code that made it
    # from scratch (no teacher behind it), with the settings it changed
    assert card["trained_as"] == "baseline [batch_size32, learning_starts200]"
    assert card["steps"] == 400 and card["selected"] == (
        f"the model at step 400 of the run, which scored {float(at_400):.1f} on its 1 "
        "evaluation episodes there"
    )
    assert load_teacher(tmp_path / "t400.pt", env_id="Hopper-v4").algorithm == "td3"
    saved = torch.load(tmp_path / "run" / "models" / "model_400.pt", weights_only=True)
    exported = torch.load(tmp_path / "t400.pt", weights_only=True)
    assert all(torch.equal(v, saved["actor"][k]) for k, v in exported["actor"].items())
    assert main([*argv, "--step", "300"]) == 2
    assert "kept no model at step 300; it kept: 0, 200, 400, 600" in capsys.readouterr().err


@pytest.mark.parametrize("algo", ["td3", "ppo"])
def test_keeping_models_leaves_the_learning_curve_alone(tmp_path, algo):
    """keep_models only writes files: the same run with and without it evaluates the same."""
    from snapshotrl.algos.ppo import PPOConfig
    from snapshotrl.algos.ppo import train as train_ppo
    from snapshotrl.algos.td3 import TD3Config
    from snapshotrl.algos.td3 import train as train_td3

    def curve(keep: int) -> list[str]:
        out = tmp_path / f"keep{keep}"
        common = dict(
            eval_every=100, eval_episodes=1, keep_models=keep, out=str(out), seed=4, progress=False
        )
        if algo == "td3":
            train_td3(TD3Config(total_timesteps=500, learning_starts=200, batch_size=32, **common))
        else:
            config = PPOConfig(total_timesteps=512, num_steps=128, num_minibatches=2, **common)
            train_ppo(config)
        rows = (out / "evaluations.csv").read_text().splitlines()
        return [",".join(row.split(",")[:5]) for row in rows]  # not the wall time

    kept = curve(200)
    assert len(kept) > 4 and kept == curve(0)
    assert (tmp_path / "keep200" / "models" / "model_200.pt").exists()


def test_a_card_says_when_its_model_was_a_students(tmp_path):
    """A teacher exported from a student's run says whose snapshots the student learned from."""
    from snapshotrl.runs import RunDir

    run = RunDir(tmp_path / "run")
    assert run.trained_as() == ""  # no config.json: nothing to say
    run.root.mkdir()
    run.config.write_text(json.dumps({"algorithm": "td3", "method": "srl"}))
    run.write_sources({"requested_teacher": "builtin", "teacher": "builtin:td3"})
    assert run.trained_as() == "srl, a student of builtin:td3"
    run.write_sources({"teacher": None, "snapshots": "teacher.npz"})  # from a dataset file
    assert run.trained_as() == "srl, a student of teacher.npz"
    run.sources.unlink()
    run.config.write_text(json.dumps({"algorithm": "td3", "method": "baseline+stt"}))
    assert run.trained_as() == "baseline+stt"
    # settings off their defaults say how it was trained, named as the report names variants
    run.config.write_text(json.dumps({"algorithm": "ppo", "method": "baseline", "gamma": 0.9999}))
    assert run.trained_as() == "baseline [gamma0.9999]"


def test_every_shipped_teacher_holds_its_networks_in_float32_and_nothing_more():
    """What the wheel carries per teacher: its networks' float32 weights and a few small
    settings, never a checkpoint's optimizer state or replay buffer (12 MB for Humanoid-v4's
    TD3, against a 2 MB model), and no float64 or float16 copy of a network (docs/experiments.md,
    "Package size": the teachers are shipped as they were trained)."""
    from snapshotrl.builtin import shipped

    for model in shipped().values():
        saved = torch.load(model, map_location="cpu", weights_only=True)
        parts = {k: v for k, v in saved.items() if isinstance(v, dict)}
        tensors = [
            t for part in parts.values() for t in part.values() if isinstance(t, torch.Tensor)
        ]
        # the networks' weights; a PPO teacher's normalisation statistics stay float64
        networks = [
            t
            for k, part in parts.items()
            if not k.endswith("_rms")
            for t in part.values()
            if isinstance(t, torch.Tensor)
        ]
        assert networks and {t.dtype for t in networks} == {torch.float32}, model.name
        assert not {"optimizer", "buffer", "replay_buffer", "rb"} & set(saved), model.name
        weights = sum(t.numel() * t.element_size() for t in tensors)
        assert model.stat().st_size < 1.05 * weights + 64_000, model.name


def test_every_teacher_card_in_results_has_its_model_committed():
    """A card under results/teachers/ describes a model beside it (same name, .pt): the model
    must be there and not ignored by git, or a fresh clone has the card and not the model."""
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cards = [
        path
        for path in (root / "results" / "teachers").rglob("*.json")
        if {"env_id", "algorithm", "values"} <= set(json.loads(path.read_text()))
    ]
    assert cards
    for card in cards:
        model = card.with_suffix(".pt")
        assert model.is_file(), f"{card.relative_to(root)} has no model beside it"
        if shutil.which("git") and (root / ".git").exists():
            ignored = subprocess.run(["git", "check-ignore", "-q", str(model)], cwd=root)
            assert ignored.returncode == 1, f"git ignores {model.relative_to(root)}"


def test_teacher_curves_place_a_part_where_its_model_left_off(tmp_path, capsys):
    from snapshotrl.cli import main
    from snapshotrl.report.training import training_curves

    def run(folder, init_from=""):
        folder.mkdir(parents=True)
        config = {"algorithm": "td3", "env_id": "Pendulum-v1", "init_from": init_from}
        (folder / "config.json").write_text(json.dumps(config))
        (folder / "evaluations.csv").write_text(
            "step,return_mean,return_std,episode_lengths,returns,wall_time,in_phase,teacher_steps\n"
            + "".join(f"{s},-{900 - s / 100},5,200,-1,{s / 100},0,0\n" for s in (0, 5000, 10000))
        )

    def card(model, steps):  # an exported model's card: the steps it had in all
        model.parent.mkdir(parents=True, exist_ok=True)
        record = {"steps": steps, "algorithm": "td3", "env_id": "Pendulum-v1"}
        model.with_suffix(".json").write_text(json.dumps(record))

    teachers = tmp_path / "teachers"
    run(teachers / "part1")
    card(teachers / "Pendulum-v1-td3-part1.pt", 10_000)
    # Trained elsewhere from that model (the path it was given no longer leads there): found
    # by its name under the folders drawn.
    run(teachers / "part2", init_from="runs/elsewhere/Pendulum-v1-td3-part1.pt")
    card(tmp_path / "kept" / "start.pt", 250_000)  # outside the folders, by the path given
    run(teachers / "from-kept", init_from=str(tmp_path / "kept" / "start.pt"))
    run(teachers / "lost-start", init_from="runs/gone.pt")  # no card anywhere
    (teachers / "others").mkdir()  # cards of the same name, other models': not this one's
    for name, record in (("gone", {"env_id": "Ant-v4"}), ("gone2", {"algorithm": "sac"})):
        record = {"steps": 7, "algorithm": "td3", "env_id": "Pendulum-v1", **record}
        (teachers / "others" / f"{name}.json").write_text(json.dumps(record))
    run(teachers / "lost-too", init_from="runs/gone2.pt")
    run(teachers / "odd-path", init_from="/")  # no file name to look for: not fatal
    (teachers / "broken").mkdir()
    (teachers / "broken" / "config.json").write_text("{")  # left out, not fatal
    (teachers / "broken" / "evaluations.csv").write_text("step\n")

    curves = {c.run.name: c for c in training_curves([teachers])}
    assert sorted(curves) == ["from-kept", "lost-start", "lost-too", "odd-path", "part1", "part2"]
    assert list(curves["part1"].steps_in_all) == [0, 5000, 10000]
    assert list(curves["part2"].steps_in_all) == [10_000, 15_000, 20_000]
    assert curves["from-kept"].start == 250_000
    assert (
        curves["lost-start"].start is curves["lost-too"].start is curves["odd-path"].start is None
    )
    assert len(training_curves([teachers, teachers / "part1"])) == 6  # each run once

    out = tmp_path / "curves.png"
    assert main(["teacher", "curves", str(teachers), "--out", str(tmp_path / "curves")]) == 0
    said = capsys.readouterr().out  # the file it wrote, named as matplotlib names it
    assert f"wrote {out}: 6 runs in 1 panel (td3 Pendulum-v1)" in said
    assert "card not found: lost-start" in said
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    (tmp_path / "empty").mkdir()
    for folder, message in (
        (tmp_path / "empty", "no run (config.json"),
        (tmp_path / "nope", "no such folder"),
    ):
        assert main(["teacher", "curves", str(folder), "--out", str(out)]) == 2
        assert message in capsys.readouterr().err
