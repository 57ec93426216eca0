"""collect / SnapshotDataset / save / load / verify, and every bad input they refuse."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import bits, first_difference, random_actions, rollout

import snapshotrl
from snapshotrl.demo import LinearPolicy


@pytest.fixture(scope="module")
def hopper_dataset():
    env = gym.make("Hopper-v4")
    policy = LinearPolicy(env, seed=0)
    dataset = snapshotrl.collect(
        env, policy, episodes=4, every=10, seed=3, value_fn=lambda obs: float(obs[0])
    )
    return dataset, policy


def test_collect_keeps_every_nth_step_of_each_episode(hopper_dataset):
    ds, _ = hopper_dataset
    assert len(ds.episode_returns) == 4
    for episode, length in enumerate(ds.episode_lengths):
        steps = ds.step_index[ds.episode_index == episode]
        assert list(steps) == list(range(0, length, 10))  # step 0 once, never the final state
    assert ds.values.shape == (len(ds),) and np.isfinite(ds.values).all()
    assert np.array_equal(ds.values, ds.observations[:, 0])
    assert ds.observations.shape == (len(ds), 11)
    first_of_each = ds.step_index == 0
    assert (ds.return_so_far[first_of_each] == 0).all() and (
        ds.return_so_far[~first_of_each] > 0
    ).all()


def test_metadata_says_what_and_how(hopper_dataset):
    ds, _ = hopper_dataset
    meta = ds.metadata
    assert meta["env_id"] == ds.env_id == "Hopper-v4"
    assert meta["env_kwargs"]["terminate_when_unhealthy"] is True
    assert meta["state_signature"] == "mjSTATE_INTEGRATION"
    assert meta["versions"]["mujoco"] == ds.fingerprint.simulator_version
    assert meta["versions"]["gymnasium"] == gym.__version__
    assert meta["collection"] | {"created": None} == {
        "policy": "LinearPolicy",
        "value_fn": "hopper_dataset.<locals>.<lambda>",
        "episodes": 4,
        "every": 10,
        "seed": 3,
        "created": None,
    }


def test_collect_is_reproducible_with_a_random_policy():
    def make():
        env = gym.make("HalfCheetah-v5", max_episode_steps=60)
        return snapshotrl.collect(
            env, lambda obs: env.action_space.sample(), episodes=2, every=7, seed=11
        )

    a, b = make(), make()
    assert bits(a._arrays["states"]) == bits(b._arrays["states"]) and a.values is None


def test_collect_accepts_an_env_id():
    ds = snapshotrl.collect("CartPole-v1", lambda obs: int(obs[2] > 0), episodes=2, every=5)
    assert ds.env_id == "CartPole-v1" and ds.observations.dtype == np.float32


def test_save_load_round_trip(tmp_path, hopper_dataset):
    ds, _ = hopper_dataset
    path = tmp_path / "hopper.snapshots"  # any name: nothing is appended
    ds.save(path)
    assert path.exists() and not list(tmp_path.glob("*.tmp"))
    loaded = snapshotrl.SnapshotDataset.load(path)
    assert len(loaded) == len(ds) and loaded.metadata == ds.metadata
    assert loaded.fingerprint == ds.fingerprint
    for name, array in ds._arrays.items():
        assert (
            bits(loaded._arrays[name]) == bits(array) and loaded._arrays[name].dtype == array.dtype
        )
    assert bits(loaded.values) == bits(ds.values)
    with np.load(path, allow_pickle=False) as archive:  # plain arrays only: nothing to unpickle
        assert all(archive[name].dtype != object for name in archive.files)


def test_a_loaded_snapshot_continues_like_the_collected_one(tmp_path, hopper_dataset):
    ds, _ = hopper_dataset
    ds.save(tmp_path / "d.npz")
    loaded = snapshotrl.SnapshotDataset.load(tmp_path / "d.npz")
    i = len(ds) // 2
    a, b = gym.make("Hopper-v4"), gym.make("Hopper-v4")
    assert bits(ds.restore(a, i)[0]) == bits(loaded.restore(b, i)[0]) == bits(ds.observations[i])
    actions = random_actions(a, 110, seed=0)
    assert first_difference(rollout(a, actions), rollout(b, actions)) is None


def test_verify_replays_the_dataset_exactly(hopper_dataset):
    ds, policy = hopper_dataset
    report = snapshotrl.verify(ds, gym.make("Hopper-v4"), policy)
    assert report.exact and report.checked == len(ds)
    assert report.steps == ds.episode_lengths.sum()  # replays cover every step once


def test_verify_notices_a_wrong_snapshot(hopper_dataset):
    ds, policy = hopper_dataset
    states = ds._arrays["states"].copy()
    states[1, 3] += 1e-12  # one qpos, a hair off
    tampered = snapshotrl.SnapshotDataset(
        ds.fingerprint, {**ds._arrays, "states": states}, ds.values, ds.metadata
    )
    report = snapshotrl.verify(tampered, gym.make("Hopper-v4"), policy, indices=[0, 1])
    assert not report.exact
    assert any("snapshot 0" in m and "state differs" in m for m in report.mismatches)


def test_verify_through_the_time_limit():
    env = gym.make("Swimmer-v5", max_episode_steps=45)
    policy = LinearPolicy(env, seed=1, gain=1.0)
    ds = snapshotrl.collect(env, policy, episodes=2, every=10)
    assert list(ds.episode_lengths) == [45, 45] and not ds.episode_terminated.any()
    assert snapshotrl.verify(ds, gym.make("Swimmer-v5", max_episode_steps=45), policy).exact


def test_indexing(hopper_dataset):
    ds, _ = hopper_dataset
    assert bits(ds[-1].state) == bits(ds[len(ds) - 1].state)
    assert len(list(ds)) == len(ds)
    with pytest.raises(IndexError):
        ds[len(ds)]
    with pytest.raises(TypeError):
        ds[1.0]
    with pytest.raises(ValueError):
        ds[0].state[0] = 1.0  # rows of the dataset are read-only


# --- refusing bad input ----------------------------------------------------------------


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_values_are_refused_at_collection(bad):
    with pytest.raises(ValueError, match="value_fn returned .* must be finite"):
        snapshotrl.collect(
            "Pendulum-v1", lambda obs: np.zeros(1), episodes=1, value_fn=lambda obs: bad
        )


@pytest.mark.parametrize(
    "kwargs", [{"episodes": 0}, {"every": 0}, {"every": -3}, {"episodes": 2.5}, {"every": True}]
)
def test_bad_counts_are_refused(kwargs):
    with pytest.raises(ValueError, match="must be a positive integer"):
        snapshotrl.collect("Pendulum-v1", lambda obs: np.zeros(1), **kwargs)


def test_an_unstable_simulation_is_refused():
    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    env.unwrapped.max_speed = np.inf
    env.unwrapped.dt = 1e300  # the state overflows to inf on the first step
    with pytest.raises(ValueError, match="NaN or infinite"):
        snapshotrl.collect(env, lambda obs: np.ones(1), episodes=1, every=1)


def test_non_finite_rewards_are_refused_at_collection():
    env = gym.wrappers.TransformReward(gym.make("Pendulum-v1"), lambda r: float("nan"))
    snapshotrl.register_stateless_wrapper(gym.wrappers.TransformReward)
    try:
        with pytest.raises(ValueError, match="reward nan; returns must be finite"):
            snapshotrl.collect(env, lambda obs: np.zeros(1), episodes=1)
    finally:
        from snapshotrl.snapshot import _STATELESS_WRAPPERS

        _STATELESS_WRAPPERS.discard(gym.wrappers.TransformReward)


def test_verify_reports_a_wrong_rng_state(hopper_dataset):
    ds, policy = hopper_dataset
    rng = ds._arrays["rng_states"].copy()
    rng[1, 0] ^= 1
    tampered = snapshotrl.SnapshotDataset(
        ds.fingerprint, {**ds._arrays, "rng_states": rng}, ds.values, ds.metadata
    )
    report = snapshotrl.verify(tampered, gym.make("Hopper-v4"), policy, indices=[0])
    assert report.mismatches == [
        "snapshot 0 (episode 0, step 0): the env's RNG state differs 10 steps later"
    ]


def test_unsupported_env_fails_before_rolling_out():
    calls = []
    with pytest.raises(snapshotrl.UnsupportedEnvError):
        snapshotrl.collect("FrozenLake-v1", lambda obs: calls.append(obs) or 0, episodes=1)
    assert not calls


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: gym.make("Hopper-v5"), "env id"),
        (lambda: gym.make("Hopper-v4", terminate_when_unhealthy=False), "terminate_when_unhealthy"),
    ],
)
def test_dataset_refuses_a_mismatching_env(hopper_dataset, make, message):
    ds, _ = hopper_dataset
    with pytest.raises(snapshotrl.SnapshotMismatchError, match=message):
        ds.check_compatible(make())
    with pytest.raises(snapshotrl.SnapshotMismatchError, match=message):
        ds.restore(make(), 0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"state_size": 61}, "state size: 61 in the snapshot, 58 in the env"),
        ({"simulator_version": "3.1.6"}, "MuJoCo version: '3.1.6' in the snapshot"),
        ({"machine": "arm64"}, "machine architecture: 'arm64'"),
    ],
)
def test_file_from_another_build_is_refused_on_restore(tmp_path, hopper_dataset, change, message):
    ds, _ = hopper_dataset
    path = tmp_path / "other.npz"
    ds.save(path)
    with np.load(path) as archive:
        contents = {name: archive[name] for name in archive.files}
    header = json.loads(str(contents["header"]))
    header["fingerprint"].update(change)
    contents["header"] = np.array(json.dumps(header))
    if "state_size" in change:
        contents["states"] = np.zeros((len(ds), change["state_size"]))
    np.savez(path, **contents)
    other = snapshotrl.SnapshotDataset.load(path)
    with pytest.raises(snapshotrl.SnapshotMismatchError, match=message):
        other.restore(gym.make("Hopper-v4"), 0)


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize(
    "damage",
    [
        "truncated",
        "flipped",
        "empty",
        "text",
        "foreign_npz",
        "pickle_npz",
        "bad_header",
        "wrong_shape",
        "newer_format",
        "missing_entry",
        "unknown_dtype",
        "nested_header",
        "bad_kwargs",
        "list_metadata",
        "no_snapshots",
    ],
)
def test_bad_files_raise_a_clear_error(tmp_path, hopper_dataset, damage):
    ds, _ = hopper_dataset
    good = tmp_path / "good.npz"
    ds.save(good)
    raw = good.read_bytes()
    path = tmp_path / "bad.npz"
    if damage == "truncated":
        _write(path, raw[: len(raw) // 2])
    elif damage == "flipped":
        middle = len(raw) // 2
        _write(path, raw[:middle] + bytes([raw[middle] ^ 0xFF]) + raw[middle + 1 :])
    elif damage == "empty":
        _write(path, b"")
    elif damage == "text":
        _write(path, b"step,return\n0,1.0\n")
    elif damage == "foreign_npz":
        np.savez(path, weights=np.ones(3))
    elif damage == "pickle_npz":
        np.savez(path, header=np.array([{"format": "snapshotrl.SnapshotDataset"}], dtype=object))
    else:
        with np.load(good) as archive:
            contents = {name: archive[name] for name in archive.files}
        header = json.loads(str(contents["header"]))
        if damage == "bad_header":
            contents["header"] = np.array("{not json")
        elif damage == "wrong_shape":
            contents["observations"] = contents["observations"][:, :5]
        elif damage == "newer_format":
            header["format_version"] = 99
            contents["header"] = np.array(json.dumps(header))
        elif damage == "missing_entry":
            del contents["rng_states"]
        elif damage == "nested_header":
            contents["header"] = np.array("[" * 100_000 + "]" * 100_000)
        elif damage == "no_snapshots":
            for name in contents:
                if name not in (
                    "header",
                    "episode_returns",
                    "episode_lengths",
                    "episode_terminated",
                ):
                    contents[name] = contents[name][:0]
        else:
            change = {
                "unknown_dtype": ("fingerprint", "observation_dtype", "foo"),
                "bad_kwargs": ("fingerprint", "env_kwargs", "[1, 2]"),
                "list_metadata": (None, "metadata", [1, 2]),
            }[damage]
            (header[change[0]] if change[0] else header)[change[1]] = change[2]
            contents["header"] = np.array(json.dumps(header))
        np.savez(path, **contents)
    with pytest.raises(snapshotrl.DatasetFileError) as error:
        snapshotrl.SnapshotDataset.load(path)
    assert str(path) in str(error.value)
    if damage == "newer_format":
        assert "newer snapshotrl" in str(error.value)
    if damage == "missing_entry":
        assert "rng_states" in str(error.value)


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="no snapshot dataset"):
        snapshotrl.SnapshotDataset.load(tmp_path / "nothing.npz")


def test_a_crash_while_saving_leaves_nothing_behind(tmp_path, hopper_dataset, monkeypatch):
    ds, _ = hopper_dataset
    path = tmp_path / "d.npz"
    ds.save(path)
    before = path.read_bytes()

    def explode(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez_compressed", explode)
    with pytest.raises(KeyboardInterrupt):
        ds.save(path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["d.npz"]


def test_fingerprint_round_trips_through_a_dict(hopper_dataset):
    ds, _ = hopper_dataset
    fp = ds.fingerprint
    assert snapshotrl.EnvFingerprint.from_dict(json.loads(json.dumps(fp.to_dict()))) == fp
    assert dataclasses.replace(fp, env_id="x") != fp
