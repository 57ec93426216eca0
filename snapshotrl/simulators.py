"""Simulator adapters: read and write the exact state of an unwrapped env.

One adapter per kind of env: MuJoCo (``mj_getState`` / ``mj_setState`` with the
``mjSTATE_INTEGRATION`` signature, plus the derived arrays an env reads before it steps),
classic control (the small ``state`` array and a few scalars), and any env that implements
:class:`SupportsSnapshot` itself. ``snapshot.py`` adds the wrappers' state and the RNG.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

from .errors import UnsupportedEnvError

MUJOCO_SIGNATURE = "mjSTATE_INTEGRATION"

# MjData arrays that are *derived* from the state (MuJoCo recomputes them in the next step)
# but that an env may read before it steps: restoring only the state would leave them stale.
_ANT_HUMANOID_DERIVED = ("xpos", "xipos", "cinert", "cvel", "qfrc_actuator", "cfrc_ext")
_KNOWN_DERIVED: dict[str, tuple[str, ...]] = {}
for _version in ("v4", "v5"):
    for _module, _cls, _fields in (
        ("hopper", "HopperEnv", ()),
        ("walker2d", "Walker2dEnv", ()),
        ("half_cheetah", "HalfCheetahEnv", ()),
        ("swimmer", "SwimmerEnv", ()),
        ("ant", "AntEnv", _ANT_HUMANOID_DERIVED),
        ("humanoid", "HumanoidEnv", _ANT_HUMANOID_DERIVED),
        ("humanoidstandup", "HumanoidStandupEnv", _ANT_HUMANOID_DERIVED),
    ):
        _KNOWN_DERIVED[f"gymnasium.envs.mujoco.{_module}_{_version}.{_cls}"] = _fields
# For MuJoCo envs we have not read the code of: everything mj_step / mj_rnePostConstraint
# compute that an env is likely to read. Bigger snapshots, but exact for more envs. An env
# class can name its own list in a `snapshot_derived_fields` attribute.
DEFAULT_MUJOCO_DERIVED = (
    "xpos",
    "xquat",
    "xmat",
    "xipos",
    "ximat",
    "xanchor",
    "xaxis",
    "geom_xpos",
    "geom_xmat",
    "site_xpos",
    "site_xmat",
    "subtree_com",
    "cinert",
    "cvel",
    "cacc",
    "cfrc_int",
    "cfrc_ext",
    "qfrc_actuator",
    "qfrc_bias",
    "qfrc_passive",
    "qfrc_constraint",
    "qacc",
    "actuator_force",
    "actuator_length",
    "actuator_velocity",
    "ten_length",
    "ten_velocity",
    "sensordata",
)


@runtime_checkable
class SupportsSnapshot(Protocol):
    """What an env (its ``unwrapped``) offers to be snapshotted when snapshotrl has no adapter.

    ``get_snapshot_state`` returns a 1-D array of fixed size that ``set_snapshot_state`` turns
    back into exactly the same simulator state (it is stored as float64, so integers are exact
    up to 2**53). ``get_snapshot_observation`` returns the observation the env last returned.
    State the env keeps in ``np_random`` need not be included: snapshotrl restores it.

    >>> import numpy as np, gymnasium as gym, snapshotrl
    >>> class Counter(gym.Env):
    ...     observation_space = gym.spaces.Box(0, np.inf, (1,))
    ...     action_space = gym.spaces.Discrete(2)
    ...     def reset(self, *, seed=None, options=None):
    ...         super().reset(seed=seed)
    ...         self.count = 0.0
    ...         return self.get_snapshot_observation(), {}
    ...     def step(self, action):
    ...         self.count += float(action)
    ...         return self.get_snapshot_observation(), 1.0, False, False, {}
    ...     def get_snapshot_state(self):
    ...         return np.array([self.count])
    ...     def set_snapshot_state(self, state):
    ...         self.count = float(state[0])
    ...     def get_snapshot_observation(self):
    ...         return np.array([self.count], dtype=np.float32)
    >>> env = Counter(); _ = env.reset(seed=0); _ = env.step(1)
    >>> snapshotrl.restore(Counter(), snapshotrl.capture(env))[0]
    array([1.], dtype=float32)
    """

    def get_snapshot_state(self) -> np.ndarray: ...

    def set_snapshot_state(self, state: np.ndarray) -> None: ...

    def get_snapshot_observation(self) -> Any: ...


class _MujocoSimulator:
    simulator = "mujoco"
    state_layout = MUJOCO_SIGNATURE

    def __init__(self, env: gym.Env, fields: tuple[str, ...]) -> None:
        import mujoco

        self._mujoco = mujoco
        self.env = env
        self.model, self.data = env.model, env.data
        self.simulator_version = mujoco.__version__
        self.signature = int(getattr(mujoco.mjtState, MUJOCO_SIGNATURE))
        self.state_size = int(mujoco.mj_stateSize(self.model, self.signature))
        self.derived_fields = fields
        # Flat views into MjData's memory, made once: attribute access costs more than a copy.
        self._views = [getattr(self.data, name).reshape(-1) for name in fields]
        bounds = np.cumsum([0] + [v.size for v in self._views])
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self.derived_size = int(bounds[-1])
        self._no_derived = np.empty(0)
        self._span, self._index = self._gather_index()

    def _gather_index(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        """One float64 view over MjData's buffer and the positions of the derived fields in it.

        All these fields live in MjData's single buffer, so one fancy-indexed read (or write)
        replaces one copy per field: 1.3 µs instead of 2.7 (capture) and 3.4 (restore) on
        Humanoid. If the fields do not sit in one 8-byte-aligned stretch of at most
        ``nbuffer`` bytes, we keep the per-field copies.
        """
        views = [v for v in self._views if v.size]  # an empty field may point anywhere
        if not views:
            return None, None
        starts = [v.__array_interface__["data"][0] for v in views]
        low = min(starts)
        high = max(start + v.nbytes for start, v in zip(starts, views))
        if high - low > self.data.nbuffer or any((start - low) % 8 for start in starts):
            return None, None
        span = np.ctypeslib.as_array((ctypes.c_double * ((high - low) // 8)).from_address(low))
        index = np.concatenate(
            [np.arange((s - low) // 8, (s - low) // 8 + v.size) for s, v in zip(starts, views)]
        )
        if not np.array_equal(span[index], np.concatenate(self._views), equal_nan=True):
            return None, None
        return span, index

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        state = np.empty(self.state_size)
        self._mujoco.mj_getState(self.model, self.data, state, self.signature)
        if self._span is not None:
            return state, self._span[self._index]
        return state, np.concatenate(self._views) if self._views else self._no_derived

    def set_state(self, state: np.ndarray, derived: np.ndarray) -> None:
        self._mujoco.mj_setState(self.model, self.data, state, self.signature)
        if self._span is not None:
            self._span[self._index] = derived
        else:
            for view, part in zip(self._views, self._slices):
                view[:] = derived[part]

    def observation(self) -> Any:
        return self.env._get_obs()

    def is_current(self) -> bool:
        """False once the env has swapped its MjModel or MjData (e.g. domain randomisation)."""
        return self.env.data is self.data and self.env.model is self.model


@dataclass(frozen=True)
class _ClassicSpec:
    size: int  # length of env.state
    scalars: tuple[tuple[str, type], ...]  # scalar attributes that may be None
    observe: Callable[[Any], Any]


def _classic_specs() -> dict[type, _ClassicSpec]:
    from gymnasium.envs.classic_control import (
        AcrobotEnv,
        CartPoleEnv,
        Continuous_MountainCarEnv,
        MountainCarEnv,
        PendulumEnv,
    )

    as_float32 = lambda env: np.array(env.state, dtype=np.float32)  # noqa: E731
    return {
        CartPoleEnv: _ClassicSpec(4, (("steps_beyond_terminated", int),), as_float32),
        PendulumEnv: _ClassicSpec(2, (("last_u", float),), lambda env: env._get_obs()),
        MountainCarEnv: _ClassicSpec(2, (), as_float32),
        Continuous_MountainCarEnv: _ClassicSpec(2, (), as_float32),
        AcrobotEnv: _ClassicSpec(4, (), lambda env: env._get_ob()),
    }


class _ClassicSimulator:
    """Classic-control envs: ``env.state`` (float32 or float64) plus a few scalars."""

    def is_current(self) -> bool:
        return True

    simulator = "classic_control"
    state_layout = "state+dtype+scalars"
    derived_fields: tuple[str, ...] = ()
    derived_size = 0

    def __init__(self, env: gym.Env, spec: _ClassicSpec) -> None:
        self.env, self.spec = env, spec
        self.state_size = spec.size + 1 + 2 * len(spec.scalars)
        self.simulator_version = gym.__version__
        self._no_derived = np.empty(0)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        values = np.asarray(self.env.state)
        # The envs switch between float32 and float64 state (Acrobot's reset gives float32,
        # its step float64); the dtype changes the arithmetic, so it is part of the state.
        dtype_code = 1.0 if values.dtype == np.float32 else 0.0
        scalars = []
        for name, _ in self.spec.scalars:  # each as (is set, value): None must stay None
            value = getattr(self.env, name)
            scalars += [0.0, 0.0] if value is None else [1.0, float(value)]
        return np.array([*values.astype(np.float64), dtype_code, *scalars]), self._no_derived

    def set_state(self, state: np.ndarray, derived: np.ndarray) -> None:
        n = self.spec.size
        self.env.state = np.array(state[:n], dtype=np.float32 if state[n] == 1.0 else np.float64)
        for k, (name, kind) in enumerate(self.spec.scalars):
            is_set, value = state[n + 1 + 2 * k], state[n + 2 + 2 * k]
            setattr(self.env, name, kind(value) if is_set else None)

    def observation(self) -> Any:
        return self.spec.observe(self.env)


class _ProtocolSimulator:
    """An env that implements :class:`SupportsSnapshot` itself."""

    def is_current(self) -> bool:
        return True

    simulator = "protocol"
    state_layout = "get_snapshot_state"
    state_size = None
    derived_fields: tuple[str, ...] = ()
    derived_size = 0
    simulator_version = ""

    def __init__(self, env: SupportsSnapshot) -> None:
        self.env = env
        self._no_derived = np.empty(0)

    def get_state(self) -> tuple[np.ndarray, np.ndarray]:
        state = np.array(self.env.get_snapshot_state(), dtype=np.float64).reshape(-1)
        return state, self._no_derived

    def set_state(self, state: np.ndarray, derived: np.ndarray) -> None:
        self.env.set_snapshot_state(state.copy())

    def observation(self) -> Any:
        return self.env.get_snapshot_observation()


def _is_mujoco(env: gym.Env) -> bool:
    data = getattr(env, "data", None)
    return type(data).__name__ == "MjData" and type(data).__module__.startswith("mujoco")


def _is_stock_mujoco(cls: type) -> bool:
    """One of gymnasium's own MuJoCo env classes, not a subclass: all its state is in MjData."""
    return cls.__module__.startswith("gymnasium.envs.mujoco.") and cls.__module__.endswith(
        ("_v4", "_v5")
    )


def make_simulator(env: gym.Env, name: str):
    """The adapter that reads and writes the state of ``env`` (an unwrapped env)."""
    if isinstance(env, SupportsSnapshot):
        return _ProtocolSimulator(env)
    if _is_mujoco(env):
        cls = type(env)
        # An env class outside gymnasium may keep episode state in Python attributes (a goal,
        # a counter) that MjData does not hold: it must say that it does not, by naming the
        # derived arrays it reads, or we would restore it silently wrong.
        fields = getattr(env, "snapshot_derived_fields", None)
        if fields is None and not _is_stock_mujoco(cls):
            raise UnsupportedEnvError(
                f"{name} ({cls.__module__}.{cls.__qualname__}) is a MuJoCo env that snapshotrl "
                "does not know: it may keep episode state outside MjData. If it keeps none, set "
                "the class attribute snapshot_derived_fields to the MjData arrays it reads "
                "before stepping (e.g. ('xpos',), or snapshotrl.snapshot.DEFAULT_MUJOCO_DERIVED "
                "to be safe); otherwise implement get_snapshot_state(), set_snapshot_state(state) "
                "and get_snapshot_observation() (see snapshotrl.SupportsSnapshot)."
            )
        if fields is None:
            fields = _KNOWN_DERIVED.get(f"{cls.__module__}.{cls.__qualname__}")
        if fields is None:
            fields = tuple(f for f in DEFAULT_MUJOCO_DERIVED if hasattr(env.data, f))
        return _MujocoSimulator(env, tuple(fields))
    spec = _classic_specs().get(type(env))
    if spec is not None:
        return _ClassicSimulator(env, spec)
    cls = type(env)
    raise UnsupportedEnvError(
        f"snapshotrl cannot snapshot {name} ({cls.__module__}.{cls.__qualname__}) exactly: it is "
        "neither a MuJoCo env (gymnasium.envs.mujoco) nor one with a built-in adapter (CartPole, "
        "Pendulum, MountainCar, MountainCarContinuous, Acrobot). To add support, give the env "
        "class get_snapshot_state(), set_snapshot_state(state) and get_snapshot_observation() "
        "methods (see snapshotrl.SupportsSnapshot). snapshotrl never falls back to an "
        "approximate copy such as copy.deepcopy(env)."
    )
