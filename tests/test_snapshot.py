"""capture/restore: bit-exact continuation, and clear errors for what cannot be exact."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from conftest import (
    CLASSIC_IDS,
    MUJOCO_IDS,
    advance,
    bits,
    first_difference,
    random_actions,
    rollout,
)

import snapshotrl
from snapshotrl import simulators
from snapshotrl import snapshot as snapshot_module

CONTINUATION = 120  # steps compared after each restore (the spec asks for at least 100)


def check_continuation(env_id: str, seed: int, warmup: int, **make_kwargs) -> list:
    """Capture env A mid-run; restore into a fresh env, a reused env, and A itself; compare."""
    env = gym.make(env_id, **make_kwargs)
    obs_at_capture = advance(env, warmup, seed)
    snap = snapshotrl.capture(env)
    actions = random_actions(env, CONTINUATION, seed + 777)
    reference = rollout(env, actions)

    fresh = gym.make(env_id, **make_kwargs)
    reused = gym.make(env_id, **make_kwargs)
    advance(reused, 7 + seed, seed + 1000)  # mid-episode, elsewhere
    for name, target in (("fresh", fresh), ("reused", reused), ("original", env)):
        obs, info = snapshotrl.restore(target, snap)
        assert bits(obs) == bits(obs_at_capture), f"{name}: restore returned another observation"
        assert isinstance(info, dict)
        difference = first_difference(reference, rollout(target, actions))
        assert difference is None, f"{env_id} seed {seed}, {name} env: {difference}"
    return reference


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("env_id", MUJOCO_IDS)
def test_mujoco_continuation_is_bit_exact(env_id, seed):
    check_continuation(env_id, seed, warmup=5 + 17 * seed)


@pytest.mark.parametrize("env_id", ["Hopper-v4", "Hopper-v5", "Walker2d-v4", "Humanoid-v5"])
def test_exact_through_termination_and_the_next_reset(env_id):
    reference = check_continuation(env_id, seed=3, warmup=10)
    assert any(entry[2] is True for entry in reference if len(entry) == 4), "no episode terminated"


@pytest.mark.parametrize("env_id", ["HalfCheetah-v4", "Swimmer-v5"])
def test_exact_through_the_default_time_limit(env_id):
    reference = check_continuation(env_id, seed=0, warmup=950)  # the limit is 1000
    assert [entry[3] for entry in reference if len(entry) == 4].count(True) == 1


def test_exact_through_a_short_time_limit():
    reference = check_continuation("Hopper-v5", seed=1, warmup=3, max_episode_steps=20)
    assert any(entry[3] is True for entry in reference if len(entry) == 4)


@pytest.mark.parametrize("env_id", ["Reacher-v5", "InvertedDoublePendulum-v5", "Pusher-v5"])
def test_other_mujoco_envs_use_the_broad_derived_set(env_id):
    check_continuation(env_id, seed=0, warmup=20)
    fields = snapshotrl.fingerprint(gym.make(env_id)).derived_fields
    assert "xpos" in fields and "cfrc_ext" in fields


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("env_id", CLASSIC_IDS)
def test_classic_control_continuation_is_bit_exact(env_id, seed):
    check_continuation(env_id, seed, warmup=3 + 11 * seed)


def test_acrobot_keeps_the_float32_state_of_a_fresh_reset():
    # Acrobot's reset makes a float32 state and its step a float64 one: both must survive.
    check_continuation("Acrobot-v1", seed=4, warmup=0)


def test_humanoid_needs_its_derived_arrays(monkeypatch):
    """Without xipos & co. the first reward after a restore is wrong: the extra data matters."""
    key = "gymnasium.envs.mujoco.humanoid_v4.HumanoidEnv"
    monkeypatch.setitem(simulators._KNOWN_DERIVED, key, ())
    env = gym.make("Humanoid-v4")
    advance(env, 10, seed=0)
    snap = snapshotrl.capture(env)
    actions = random_actions(env, 5, seed=1)
    reference = rollout(env, actions)
    target = gym.make("Humanoid-v4")
    snapshotrl.restore(target, snap)
    assert first_difference(reference, rollout(target, actions)) is not None


def test_set_state_with_qpos_qvel_alone_is_not_exact():
    """The reason for mj_getState: the obvious set_state(qpos, qvel) diverges (docs/design.md)."""
    diverged = 0
    for seed in range(5):
        env = gym.make("Walker2d-v4")
        advance(env, 30, seed)
        qpos, qvel = env.unwrapped.data.qpos.copy(), env.unwrapped.data.qvel.copy()
        actions = random_actions(env, 50, seed)
        reference = [bits(env.step(a)[0]) for a in actions]
        target = gym.make("Walker2d-v4")
        target.reset(seed=99)
        target.unwrapped.set_state(qpos, qvel)
        diverged += reference != [bits(target.step(a)[0]) for a in actions]
    assert diverged > 0


def test_restore_rng_false_keeps_the_targets_own_resets(hopper):
    advance(hopper, 5, seed=0)
    snap = snapshotrl.capture(hopper)
    a, b = gym.make("Hopper-v4"), gym.make("Hopper-v4")
    a.reset(seed=10)
    b.reset(seed=11)
    snapshotrl.restore(a, snap, restore_rng=False)
    snapshotrl.restore(b, snap, restore_rng=False)
    assert bits(a.reset()[0]) != bits(b.reset()[0])
    snapshotrl.restore(a, snap)
    snapshotrl.restore(b, snap)
    assert bits(a.reset()[0]) == bits(b.reset()[0])


def test_rng_state_round_trips_after_32_bit_draws(hopper):
    hopper.reset(seed=0)
    hopper.unwrapped.np_random.integers(0, 10, size=3, dtype=np.uint32)  # sets has_uint32
    snap = snapshotrl.capture(hopper)
    target = gym.make("Hopper-v4")
    snapshotrl.restore(target, snap)
    assert (
        target.unwrapped.np_random.bit_generator.state
        == hopper.unwrapped.np_random.bit_generator.state
    )


def test_rng_dict_fallback_encodes_like_the_fast_path(hopper):
    from snapshotrl._rng import GeneratorState, _decode, _encode

    hopper.reset(seed=5)
    fast = GeneratorState(hopper.unwrapped.np_random, "test")
    assert fast.fast, "the fast path should be active on this numpy"
    state = hopper.unwrapped.np_random.bit_generator.state
    assert fast.get() == _encode(state) and _decode(fast.get()) == state


def test_episode_statistics_counters_are_restored():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("HalfCheetah-v5"))
    advance(env, 40, seed=0)
    snap = snapshotrl.capture(env)
    assert snap.episode_length == 40
    target = gym.wrappers.RecordEpisodeStatistics(gym.make("HalfCheetah-v5"))
    snapshotrl.restore(target, snap)
    actions = random_actions(env, 960, seed=1)
    infos = []
    for stack in (env, target):
        for action in actions:
            *_, terminated, truncated, info = stack.step(action)
            if terminated or truncated:
                infos.append((info["episode"]["r"], info["episode"]["l"]))
                break
    assert infos[0] == infos[1] and infos[0][1] == 1000


def test_snapshot_without_episode_statistics_starts_them_at_zero(hopper):
    advance(hopper, 5, seed=0)
    snap = snapshotrl.capture(hopper)
    target = gym.wrappers.RecordEpisodeStatistics(gym.make("Hopper-v4"))
    snapshotrl.restore(target, snap)
    assert (target.episode_returns, target.episode_lengths) == (0.0, 0)


def test_stateless_wrappers_pass_and_observation_wrappers_apply():
    def make():
        env = gym.wrappers.RescaleAction(gym.make("Ant-v5"), -0.5, 0.5)
        return gym.wrappers.DtypeObservation(env, np.float32)

    env = make()
    obs = advance(env, 12, seed=0)
    snap = snapshotrl.capture(env)
    assert snap.observation.dtype == np.float32 and bits(snap.observation) == bits(obs)
    actions = random_actions(env, 30, seed=2)
    reference = rollout(env, actions)
    target = make()
    snapshotrl.restore(target, snap)
    assert first_difference(reference, rollout(target, actions)) is None


def test_passing_the_observation_skips_recomputing_it(hopper):
    obs = advance(hopper, 4, seed=0)
    assert bits(snapshotrl.capture(hopper, observation=obs).observation) == bits(obs)


def test_protocol_env_round_trip():
    class Walk(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        action_space = gym.spaces.Box(-1, 1, (1,), np.float64)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.position, self.steps = self.np_random.normal(), 0
            return self.get_snapshot_observation(), {}

        def step(self, action):
            self.position += float(action[0]) + 0.1 * self.np_random.normal()
            self.steps += 1
            return self.get_snapshot_observation(), -abs(self.position), self.steps >= 15, False, {}

        def get_snapshot_state(self):
            return np.array([self.position, self.steps])

        def set_snapshot_state(self, state):
            self.position, self.steps = float(state[0]), int(state[1])

        def get_snapshot_observation(self):
            return np.array([self.position, self.steps], dtype=np.float64)

    env = Walk()
    advance(env, 6, seed=0)
    snap = snapshotrl.capture(env)
    actions = random_actions(env, 40, seed=3)
    reference = rollout(env, actions)  # its noise comes from np_random: restored too
    target = Walk()
    snapshotrl.restore(target, snap)
    assert first_difference(reference, rollout(target, actions)) is None
    assert snap.fingerprint.simulator == "protocol"


def test_copying_a_captured_env_gives_the_copy_its_own_adapter(hopper):
    advance(hopper, 3, seed=0)
    snapshotrl.capture(hopper)
    for clone in (copy.deepcopy(hopper), pickle.loads(pickle.dumps(hopper))):
        advance(clone, 5, seed=1)  # (copies are rebuilt by EzPickle: no spec, time 0)
        snap = snapshotrl.capture(clone)
        rollout(clone, random_actions(clone, 3, seed=0))
        snapshotrl.restore(clone, snap)
        assert bits(snapshotrl.capture(clone).state) == bits(snap.state)
        assert bits(snapshotrl.capture(hopper).state) != bits(snap.state)


def test_snapshots_are_small_plain_data(hopper):
    advance(hopper, 3, seed=0)
    snap = snapshotrl.capture(hopper)
    assert snap.state.dtype == np.float64 and snap.state.shape == (snap.fingerprint.state_size,)
    assert isinstance(snap.rng_state, bytes) and len(snap.rng_state) == 40
    assert snap.nbytes < 1024


# --- what cannot be exact gets a clear error -------------------------------------------------


def test_unsupported_env_names_itself_and_the_protocol():
    env = gym.make("FrozenLake-v1")
    env.reset(seed=0)
    with pytest.raises(snapshotrl.UnsupportedEnvError, match=r"FrozenLake-v1.*get_snapshot_state"):
        snapshotrl.capture(env)


def test_unknown_wrapper_is_refused_until_declared_stateless(hopper):
    class Mystery(gym.Wrapper):
        pass

    env = Mystery(hopper)
    env.reset(seed=0)
    with pytest.raises(snapshotrl.UnsupportedEnvError, match="Mystery.*register_stateless_wrapper"):
        snapshotrl.capture(env)
    snapshotrl.register_stateless_wrapper(Mystery)
    try:
        snapshotrl.capture(Mystery(hopper))
    finally:
        snapshot_module._STATELESS_WRAPPERS.discard(Mystery)


def test_stateful_gymnasium_wrappers_are_refused(hopper):
    env = gym.wrappers.NormalizeObservation(hopper)
    env.reset(seed=0)
    with pytest.raises(snapshotrl.UnsupportedEnvError, match="NormalizeObservation"):
        snapshotrl.capture(env)


def test_vector_env_is_refused():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("Hopper-v4")])
    with pytest.raises(snapshotrl.UnsupportedEnvError, match="vector env"):
        snapshotrl.capture(envs)


def test_capture_before_reset_is_refused(hopper):
    with pytest.raises(snapshotrl.SnapshotError, match="reset the env"):
        snapshotrl.capture(hopper)


@pytest.mark.parametrize(
    ("target", "message"),
    [
        (lambda: gym.make("Hopper-v5"), r"env id: 'Hopper-v4' in the snapshot, 'Hopper-v5'"),
        (
            lambda: gym.make("Hopper-v4", terminate_when_unhealthy=False),
            "env kwarg terminate_when_unhealthy: True in the snapshot, False in the env",
        ),
        (lambda: gym.make("Hopper-v4", max_episode_steps=500), "time limit"),
        (lambda: gym.make("Walker2d-v4"), "state size: 58 in the snapshot, 91"),
        (
            lambda: gym.wrappers.FlattenObservation(gym.make("Hopper-v4")),
            "observation wrappers: ()",
        ),
    ],
)
def test_restoring_into_a_different_env_says_what_differs(hopper, target, message):
    advance(hopper, 2, seed=0)
    snap = snapshotrl.capture(hopper)
    with pytest.raises(snapshotrl.SnapshotMismatchError, match=message):
        snapshotrl.restore(target(), snap)


def test_default_kwargs_given_explicitly_are_not_a_difference(hopper):
    advance(hopper, 2, seed=0)
    snap = snapshotrl.capture(hopper)
    snapshotrl.restore(gym.make("Hopper-v4", terminate_when_unhealthy=True), snap)
    snapshotrl.restore(gym.make("Hopper-v4", render_mode="rgb_array"), snap)  # rendering only


def test_per_field_copies_are_exact_too(monkeypatch):
    """The fallback used where the one-view gather of derived arrays is not possible."""
    monkeypatch.setattr(simulators._MujocoSimulator, "_gather_index", lambda self: (None, None))
    check_continuation("Humanoid-v5", seed=5, warmup=8)


def test_observation_wrapper_settings_are_part_of_the_fingerprint():
    def make(low):
        return gym.wrappers.RescaleObservation(gym.make("Pendulum-v1"), low, 1.0)

    env = make(-1.0)
    env.reset(seed=0)
    snap = snapshotrl.capture(env)
    with pytest.raises(snapshotrl.SnapshotMismatchError, match="RescaleObservation"):
        snapshotrl.restore(make(-0.5), snap)
    snapshotrl.restore(make(-1.0), snap)


def test_action_wrappers_may_differ_between_teacher_and_student(hopper):
    advance(hopper, 3, seed=0)
    snap = snapshotrl.capture(hopper)  # no action wrapper
    student = gym.wrappers.ClipAction(gym.wrappers.RescaleAction(gym.make("Hopper-v4"), -2.0, 2.0))
    obs, _ = snapshotrl.restore(student, snap)
    assert bits(obs) == bits(snap.observation)


def test_mujoco_env_classes_outside_gymnasium_must_opt_in():
    from gymnasium.envs.mujoco.hopper_v5 import HopperEnv

    class HopperWithGoal(HopperEnv):  # keeps episode state (a goal) that MjData does not hold
        def reset_model(self):
            self.goal = self.np_random.uniform(-1, 1)
            return super().reset_model()

    env = HopperWithGoal()
    env.reset(seed=0)
    with pytest.raises(
        snapshotrl.UnsupportedEnvError, match="HopperWithGoal.*snapshot_derived_fields"
    ):
        snapshotrl.capture(env)

    class PlainHopper(HopperEnv):
        snapshot_derived_fields = ()  # the promise: nothing outside MjData

    env = PlainHopper()
    advance(env, 4, seed=0)
    snap = snapshotrl.capture(env)
    actions = random_actions(env, 30, seed=0)
    reference = rollout(env, actions)
    target = PlainHopper()
    snapshotrl.restore(target, snap)
    assert first_difference(reference, rollout(target, actions)) is None


def test_a_replaced_mjdata_is_noticed(hopper):
    import mujoco

    advance(hopper, 3, seed=0)
    snapshotrl.capture(hopper)
    unwrapped = hopper.unwrapped
    unwrapped.data = mujoco.MjData(unwrapped.model)  # e.g. domain randomisation rebuilding it
    unwrapped.data.qpos[:] = 0.25
    assert np.all(snapshotrl.capture(hopper).state[1 : 1 + unwrapped.model.nq] == 0.25)


def test_transform_wrappers_are_not_assumed_stateless(hopper):
    env = gym.wrappers.TransformReward(hopper, lambda r: 2 * r)
    env.reset(seed=0)
    with pytest.raises(snapshotrl.UnsupportedEnvError, match="TransformReward"):
        snapshotrl.capture(env)
