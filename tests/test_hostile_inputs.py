"""Hostile and careless input: no code runs from a teacher file, nothing trains on a damaged
dataset, no run directory is clobbered or left unusable, every mistake is one line."""

from __future__ import annotations

import base64
import io
import json
import os
import pickle
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import snapshotrl
from snapshotrl.cli import main
from snapshotrl.demo import LinearPolicy
from snapshotrl.errors import DatasetFileError
from snapshotrl.runs import RunDir
from snapshotrl.teachers import TeacherError, load_teacher

torch = pytest.importorskip("torch")


class Payload:
    """Unpickling this creates the marker file: the proof that a file ran code."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def marker(tmp_path):
    path = tmp_path / "code-ran"
    yield path
    assert not path.exists(), "a teacher or dataset file ran code"


@pytest.fixture(scope="module")
def hopper_dataset(tmp_path_factory):
    env = gym.make("Hopper-v4")
    ds = snapshotrl.collect(
        env, LinearPolicy(env, seed=0), episodes=2, every=10, value_fn=lambda o: float(o[0])
    )
    path = tmp_path_factory.mktemp("ds") / "hopper.npz"
    ds.save(path)
    return path


def rewritten(path: Path, out: Path, **changes) -> Path:
    """A copy of a dataset file with some arrays changed (each a function of the old array)."""
    with np.load(path, allow_pickle=False) as archive:
        contents = {name: archive[name] for name in archive.files}
    for name, change in changes.items():
        contents[name] = change(contents[name].copy())
    np.savez_compressed(out, **contents)
    return out


# --------------------------------------------------------------------------------------
# Teacher files never run code


def test_a_pickle_payload_in_our_model_format_is_refused(tmp_path, marker):
    path = tmp_path / "evil.pt"
    torch.save({"algorithm": "td3", "actor": Payload(marker)}, path)
    with pytest.raises(TeacherError):
        load_teacher(path, env_id="Hopper-v4")


def test_a_pickle_payload_in_a_cleanrl_file_is_refused(tmp_path, marker):
    path = tmp_path / "evil.cleanrl_model"
    torch.save((Payload(marker), {}, {}), path)
    with pytest.raises(TeacherError):
        load_teacher(path, env_id="Hopper-v4")


def sb3_zip(tmp_path: Path, algo: str = "TD3") -> Path:
    sb3 = pytest.importorskip("stable_baselines3")
    model = getattr(sb3, algo)("MlpPolicy", gym.make("Pendulum-v1"), device="cpu", seed=0)
    model.save(tmp_path / f"{algo}.zip")
    return tmp_path / f"{algo}.zip"


def with_entry(path: Path, out: Path, name: str, data: bytes) -> Path:
    with zipfile.ZipFile(path) as source, zipfile.ZipFile(out, "w") as target:
        for item in source.namelist():
            target.writestr(item, data if item == name else source.read(item))
    return out


def test_an_sb3_zip_is_read_without_unpickling_its_data(tmp_path, marker):
    path = sb3_zip(tmp_path)
    with zipfile.ZipFile(path) as archive:
        data = json.loads(archive.read("data"))
    for key in ("policy_class", "observation_space", "action_space", "lr_schedule"):
        if isinstance(data.get(key), dict):  # every pickled entry carries the payload
            data[key][":serialized:"] = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    evil = with_entry(path, tmp_path / "evil.zip", "data", json.dumps(data).encode())
    teacher = load_teacher(evil, env_id="Pendulum-v1")  # it loads, and nothing ran
    assert teacher.algorithm == "td3" and teacher.policy(np.zeros(3, np.float32)).shape == (1,)
    assert (
        main(
            [
                "sweep",
                "--env",
                "Pendulum-v1",
                "--method",
                "s3rl",
                "--teacher",
                str(evil),
                "--dry-run",
                "--out",
                str(tmp_path / "runs"),
            ]
        )
        == 0
    )


def test_an_sb3_zip_whose_weights_are_a_pickle_payload_is_refused(tmp_path, marker):
    buffer = io.BytesIO()
    torch.save({"actor.mu.0.weight": Payload(marker)}, buffer)
    evil = with_entry(sb3_zip(tmp_path), tmp_path / "evil.zip", "policy.pth", buffer.getvalue())
    with pytest.raises(TeacherError, match="no plain weights"):
        load_teacher(evil, env_id="Pendulum-v1")


@pytest.mark.parametrize("damage", ["garbage", "missing"])
def test_an_sb3_zip_with_a_garbage_or_missing_policy_is_one_line(tmp_path, capsys, damage):
    path = sb3_zip(tmp_path)
    bad = tmp_path / "bad.zip"
    if damage == "garbage":
        with_entry(path, bad, "policy.pth", b"\x00not a torch file")
    else:
        with zipfile.ZipFile(path) as source, zipfile.ZipFile(bad, "w") as target:
            for item in source.namelist():
                if item != "policy.pth":
                    target.writestr(item, source.read(item))
    argv = [
        "collect",
        "--env",
        "Pendulum-v1",
        "--teacher",
        str(bad),
        "--out",
        str(tmp_path / "ds.npz"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_an_sb3_zip_we_cannot_read_safely_names_the_opt_in(tmp_path):
    path = sb3_zip(tmp_path)
    with zipfile.ZipFile(path) as archive:
        state = torch.load(io.BytesIO(archive.read("policy.pth")), weights_only=True)
    buffer = io.BytesIO()
    torch.save({f"custom.{k}": v for k, v in state.items()}, buffer)  # a policy of its own
    custom = with_entry(path, tmp_path / "custom.zip", "policy.pth", buffer.getvalue())
    with pytest.raises(TeacherError, match="--trust-pickle"):
        load_teacher(custom, env_id="Pendulum-v1")


@pytest.mark.parametrize("algo", ["TD3", "SAC", "PPO", "DDPG", "A2C"])
def test_sb3_teachers_read_safely_act_as_sb3_does(tmp_path, algo):
    path = sb3_zip(tmp_path, algo)
    model = getattr(pytest.importorskip("stable_baselines3"), algo).load(path, device="cpu")
    teacher = load_teacher(path, env_id="Pendulum-v1")
    # DDPG's policy is TD3's network (one critic), A2C's is PPO's: read as those
    assert teacher.algorithm == {"DDPG": "td3", "A2C": "ppo"}.get(algo, algo.lower())
    for obs in np.random.default_rng(0).uniform(-1, 1, (10, 3)).astype(np.float32):
        np.testing.assert_allclose(
            teacher.policy(obs), model.predict(obs, deterministic=True)[0], atol=1e-6
        )


# --------------------------------------------------------------------------------------
# Datasets are checked at the door


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"observations": lambda a: np.full_like(a, np.nan)}, "'observations' holds NaN"),
        ({"states": lambda a: a + 1e300}, "an unstable simulation"),
        ({"elapsed_steps": lambda a: a - 10_000}, "'elapsed_steps' holds negative counts"),
        ({"values": lambda a: np.full_like(a, np.inf)}, "'values' holds NaN or infinite"),
    ],
    ids=["nan-observations", "huge-states", "negative-elapsed", "infinite-values"],
)
def test_a_dataset_with_impossible_numbers_is_refused(
    tmp_path, capsys, hopper_dataset, changes, message
):
    bad = rewritten(hopper_dataset, tmp_path / "bad.npz", **changes)
    with pytest.raises(DatasetFileError, match=message):
        snapshotrl.SnapshotDataset.load(bad)
    assert main(["inspect", str(bad)]) == 2
    argv = [
        "train",
        "--env",
        "Hopper-v4",
        "--method",
        "srl",
        "--snapshots",
        str(bad),
        "--total-timesteps",
        "100",
        "--out",
        str(tmp_path / "runs"),
    ]
    assert main(argv) == 2
    assert message.split("'")[1 if "'" in message else 0] in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_dataset_whose_observations_do_not_match_its_states_is_refused_at_first_use(
    tmp_path, hopper_dataset
):
    bad = rewritten(hopper_dataset, tmp_path / "bad.npz", observations=lambda a: a + 0.5)
    ds = snapshotrl.SnapshotDataset.load(bad)  # each array is well-formed
    env = snapshotrl.SnapshotReset(gym.make("Hopper-v4"), ds, phase_steps=100, seed=0)
    with pytest.raises(DatasetFileError, match="does not hold together"):
        env.reset(seed=0)


def test_damaged_dataset_files_give_a_dataset_or_a_dataset_file_error(tmp_path, hopper_dataset):
    """A few hundred random byte flips and truncations: never another exception, never a hang."""
    good = hopper_dataset.read_bytes()
    rng = np.random.default_rng(0)
    outcomes = {"loaded": 0, "refused": 0}
    for trial in range(300):
        data = bytearray(good)
        if trial % 3 == 0:
            data = data[: int(rng.integers(0, len(data)))]
        else:
            for _ in range(int(rng.integers(1, 8))):
                data[int(rng.integers(0, len(data)))] ^= 1 << int(rng.integers(0, 8))
        path = tmp_path / f"damaged{trial % 5}.npz"
        path.write_bytes(bytes(data))
        try:
            snapshotrl.SnapshotDataset.load(path)
            outcomes["loaded"] += 1
        except DatasetFileError:
            outcomes["refused"] += 1
    assert outcomes["refused"] > 100, outcomes


def test_dataset_files_honour_the_umask(tmp_path, hopper_dataset):
    ds = snapshotrl.SnapshotDataset.load(hopper_dataset)
    old = os.umask(0o022)
    try:
        ds.save(tmp_path / "shared.npz")
    finally:
        os.umask(old)
    assert (tmp_path / "shared.npz").stat().st_mode & 0o777 == 0o644


# --------------------------------------------------------------------------------------
# A run starts atomically, or not at all


def test_a_refused_start_leaves_nothing_and_the_right_command_then_works(
    tmp_path, capsys, hopper_dataset
):
    out = tmp_path / "runs"
    wrong = [
        "train",
        "--env",
        "Walker2d-v4",
        "--method",
        "srl",
        "--snapshots",
        str(hopper_dataset),
        "--total-timesteps",
        "100",
        "--eval-every",
        "100",
        "--out",
        str(out),
    ]
    assert main(wrong) == 2
    assert not out.exists() or not any(out.iterdir())
    capsys.readouterr()
    walker = gym.make("Walker2d-v4")
    ds = snapshotrl.collect(walker, LinearPolicy(walker, seed=0), episodes=1, every=20)
    ds.save(tmp_path / "walker.npz")
    right = [a if a != str(hopper_dataset) else str(tmp_path / "walker.npz") for a in wrong]
    assert main(right) == 0, capsys.readouterr().err
    assert RunDir(out / "Walker2d-v4__td3__srl__seed1__snapshots-walker").finished()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--env", "CartPole-v1", "--method", "baseline"], "needs a continuous (Box) action space"),
        (["--env", "Pendulum-v1", "--method", "baseline", "--device", "cuda:7"], "device 'cuda:7'"),
        (
            ["--env", "Pendulum-v1", "--method", "baseline", "--device", "toaster"],
            "not a torch device",
        ),
    ],
)
def test_runs_that_cannot_start_leave_no_directory(tmp_path, capsys, argv, message):
    if "cuda" in message and torch.cuda.device_count() > 7:
        pytest.skip("this machine has that GPU")
    assert main(["train", *argv, "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_the_lock_is_taken_before_anything_is_written(tmp_path, hopper_dataset):
    run = RunDir(tmp_path / "runs" / "Hopper-v4__td3__srl__seed1")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from snapshotrl.runs import RunDir; "
            f"lock = RunDir({str(run.root)!r}).lock(); print('locked', flush=True); time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        from snapshotrl.experiment import run as start

        with pytest.raises(FileExistsError, match="another process"):
            start(
                "td3",
                {"env_id": "Hopper-v4", "method": "srl", "total_timesteps": 100},
                snapshots=str(hopper_dataset),
                out=str(tmp_path / "runs"),
            )
        assert not run.snapshots.exists() and not run.sources.exists() and not run.exists()
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("command", ["train", "collect"])
def test_an_output_that_is_a_file_or_read_only_is_one_line(tmp_path, capsys, command):
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    outs = [a_file]
    read_only = tmp_path / "read-only"
    read_only.mkdir()
    read_only.chmod(0o500)
    if not os.access(read_only, os.W_OK):  # (root can write anywhere)
        outs.append(read_only / "x")
    for out in outs:
        if command == "train":
            argv = ["train", "--env", "Pendulum-v1", "--method", "baseline", "--out", str(out)]
        else:
            argv = [
                "collect",
                "--env",
                "Hopper-v4",
                "--teacher",
                "builtin",
                "--out",
                str(out / "ds.npz"),
            ]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("snapshotrl: error:") and "Traceback" not in err, err


def test_collect_checks_its_output_before_collecting(tmp_path, capsys, monkeypatch):
    import snapshotrl.dataset as dataset_module

    monkeypatch.setattr(dataset_module, "collect", lambda *a, **k: pytest.fail("collected first"))
    assert (
        main(["collect", "--env", "Hopper-v4", "--teacher", "builtin", "--out", str(tmp_path)]) == 2
    )
    assert "is a directory" in capsys.readouterr().err


def test_a_full_disk_leaves_no_temporary_file(tmp_path, monkeypatch):
    from snapshotrl.algos import checkpoint

    def full(obj, path):
        Path(path).write_bytes(b"half")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(checkpoint.torch, "save", full)
    with pytest.raises(OSError, match="No space"):
        checkpoint.save_atomic({"x": 1}, tmp_path / "checkpoint.pt")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------
# Sweeps and tags


def test_a_dry_run_opens_each_dataset_and_checks_it_against_its_env(
    tmp_path, capsys, hopper_dataset
):
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(hopper_dataset.read_bytes()[:500])
    for snapshots, env, problem in (
        (hopper_dataset, "Walker2d-v4", "cannot be restored into"),
        (truncated, "Hopper-v4", "not a readable snapshot dataset"),
    ):
        argv = [
            "sweep",
            "--env",
            env,
            "--method",
            "srl",
            "--set",
            f"snapshots={snapshots}",
            "--dry-run",
            "--out",
            str(tmp_path / "runs"),
        ]
        assert main(argv) == 1
        assert problem in capsys.readouterr().out


def test_variant_tags_keep_the_sign():
    from snapshotrl.sweep import variant_tag

    assert variant_tag("td3", {"method": "baseline", "learning_rate": -1.0}) == "learning_rate-1.0"
    assert variant_tag("td3", {"method": "baseline", "learning_rate": 1.0}) == "learning_rate1.0"


def test_kmeans_refuses_values_its_squares_would_overflow():
    from snapshotrl.sampling import kmeans_1d

    with pytest.raises(ValueError, match="cannot be clustered"):
        kmeans_1d(np.array([1.0, 1e200, 2.0]), 2)


def test_an_sb3_sac_with_one_critic_and_a_model_for_another_env_are_handled(tmp_path):
    sb3 = pytest.importorskip("stable_baselines3")
    one = sb3.SAC(
        "MlpPolicy", gym.make("Pendulum-v1"), device="cpu", seed=0, policy_kwargs={"n_critics": 1}
    )
    one.save(tmp_path / "one.zip")
    teacher = load_teacher(tmp_path / "one.zip", env_id="Pendulum-v1")
    assert np.isfinite(teacher.value(np.zeros(3, np.float32)))
    with pytest.raises(
        TeacherError, match="observations"
    ):  # Pendulum's zip on MountainCarContinuous
        load_teacher(tmp_path / "one.zip", env_id="MountainCarContinuous-v0")


class NoisyCounter(gym.Env):
    """An env of its own: no time limit, ends after 5 steps, and an observation it remembers
    (with noise) rather than computes from its state."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (1,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.count = 0.0
        return self._observe(), {}

    def step(self, action):
        self.count += 1.0
        return self._observe(), 1.0, self.count >= 5, False, {}

    def _observe(self):
        self.last = np.array([self.count + self.np_random.normal(0, 0.1)], dtype=np.float32)
        return self.last

    def get_snapshot_state(self):
        return np.array([self.count])

    def set_snapshot_state(self, state):
        self.count = float(state[0])

    def get_snapshot_observation(self):
        return self.last


def test_a_dataset_of_an_env_of_its_own_without_a_time_limit_works(tmp_path):
    ds = snapshotrl.collect(
        NoisyCounter(), lambda o: np.zeros(1), episodes=3, every=1, value_fn=lambda o: float(o[0])
    )
    ds.save(tmp_path / "counter.npz")
    ds = snapshotrl.SnapshotDataset.load(tmp_path / "counter.npz")
    assert all(ds[i].elapsed_steps == -1 for i in range(len(ds)))  # no TimeLimit: not counted
    env = snapshotrl.SnapshotReset(
        NoisyCounter(), ds, clusters=2, truncate=3, phase_steps=20, seed=0
    )
    env.reset(seed=0)  # its observation is not recomputed from the state: not compared
    for _ in range(10):
        _, _, terminated, truncated, _ = env.step(np.zeros(1))
        if terminated or truncated:
            env.reset()


@pytest.mark.parametrize(
    "text, message",
    [
        ("nonsense", "not a references file (Expecting value"),
        ("[1]", "not a references file: it should map env ids to entries"),
        ('{"Hopper-v4": 5}', "Hopper-v4's entry should be an object"),
        ('{"Hopper-v4": {"teacher": "x"}}', "Hopper-v4's teacher should be a number, got 'x'"),
        ('{"Hopper-v4": {"random": NaN, "teacher": 1.0}}', "Hopper-v4's random should be a number"),
        ('{"Hopper-v4": {"tD3": {"teacher": 1.0}}}', "Hopper-v4's 'tD3' is not an algorithm"),
        ('{"Hopper-v4": {"ppo": {"teacher": "x"}}}', "Hopper-v4's ppo teacher should be a number"),
        ('{"Hopper-v4": {"ppo": 250.0}}', "Hopper-v4's ppo should be an object like"),
        ('{"Hopper-v4": {"teacher_how": {"a": 1}}}', "Hopper-v4's teacher_how should be a string"),
    ],
)
def test_a_broken_references_file_is_one_line(tmp_path, capsys, text, message):
    from snapshotrl import report

    path = tmp_path / "refs.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=re.escape(message)):
        report.reference_scores(["Hopper-v4"], path)
    assert path.read_text() == text  # left as it was
