"""Exact environment snapshots.

``capture(env)`` records everything a gymnasium env needs to continue from where it is now;
``restore(other_env, snap)`` puts another env built the same way into that state, so that
stepping both with the same actions gives bit-identical observations, rewards, ``terminated``
and ``truncated`` -- also across the next ``reset()``, because the env's RNG is restored too.

>>> import gymnasium as gym, snapshotrl
>>> env = gym.make("Hopper-v4")
>>> _ = env.reset(seed=0)
>>> snap = snapshotrl.capture(env)
>>> other = gym.make("Hopper-v4")
>>> obs, info = snapshotrl.restore(other, snap)
>>> action = env.action_space.sample()
>>> bool((env.step(action)[0] == other.step(action)[0]).all())
True

What a snapshot holds (``env`` is the whole wrapper stack ``gym.make`` returns):

* the simulator state. MuJoCo: ``mj_getState`` with the ``mjSTATE_INTEGRATION`` signature
  (looked up by name: its integer differs between MuJoCo versions), plus the derived arrays
  the env reads before it steps (Ant: ``xpos``; Humanoid: ``xipos``; ...). ``set_state(qpos,
  qvel)`` is not exact: it leaves ``qacc_warmstart`` behind. Classic-control envs: their small
  state array. Any other env can take part by offering ``get_snapshot_state``,
  ``set_snapshot_state`` and ``get_snapshot_observation`` (see :class:`SupportsSnapshot`).
* the observation the env last returned, which ``restore`` returns;
* wrapper state: ``TimeLimit``'s elapsed steps, ``OrderEnforcing``'s "has been reset",
  ``RecordEpisodeStatistics``'s running return and length;
* the env's ``np_random`` state, which only its next ``reset()`` reads;
* an :class:`EnvFingerprint`: what another env must match to receive the snapshot.

Exactness is promised within one simulator version on one machine architecture; restoring
elsewhere raises :class:`SnapshotMismatchError` saying what differs. Envs or wrappers
snapshotrl cannot copy exactly raise :class:`UnsupportedEnvError`; there is no approximate
fallback (``copy.deepcopy`` of a MuJoCo env rebuilds it at time 0).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import platform
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import (
    ClipAction,
    ClipReward,
    DtypeObservation,
    FilterObservation,
    FlattenObservation,
    OrderEnforcing,
    PassiveEnvChecker,
    RecordEpisodeStatistics,
    RescaleAction,
    RescaleObservation,
    ReshapeObservation,
    TimeLimit,
)

from ._rng import GeneratorState
from .errors import SnapshotError, SnapshotMismatchError, UnsupportedEnvError
from .simulators import DEFAULT_MUJOCO_DERIVED, MUJOCO_SIGNATURE, SupportsSnapshot, make_simulator  # noqa: F401

__all__ = [
    "EnvFingerprint",
    "Snapshot",
    "SupportsSnapshot",
    "capture",
    "check_restorable",
    "fingerprint",
    "observe",
    "register_stateless_wrapper",
    "restore",
    "time_limit",
]


# Wrappers that keep no state between steps (pure functions of their input), so a snapshot
# need not record anything for them. Exact types only: a subclass may add state.
# (TransformObservation/Action/Reward are left out: they wrap arbitrary functions, which may
# keep state. Declare yours with register_stateless_wrapper if they do not.)
_STATELESS_WRAPPERS: set[type] = {
    ClipAction,
    RescaleAction,
    ClipReward,
    DtypeObservation,
    FilterObservation,
    FlattenObservation,
    RescaleObservation,
    ReshapeObservation,
}

# Constructor arguments that only change rendering, never the dynamics.
_RENDER_KWARGS = {
    "render_mode",
    "width",
    "height",
    "camera_id",
    "camera_name",
    "default_camera_config",
    "visual_options",
    "max_geom",
}


@dataclass(frozen=True)
class EnvFingerprint:
    """What must be equal between the env a snapshot was taken in and the env it goes into."""

    env_id: str
    env_kwargs: str  # canonical JSON of the constructor kwargs, defaults filled in
    max_episode_steps: int | None  # of the TimeLimit wrapper; None without one
    simulator: str  # "mujoco", "classic_control", "protocol"
    state_layout: str  # e.g. "mjSTATE_INTEGRATION"
    state_size: int | None  # None where only the env knows (the protocol)
    derived_fields: tuple[str, ...]
    derived_size: int
    observation_shape: tuple[int, ...]
    observation_dtype: str
    # The observation wrappers in the stack, with their settings: the stored observation went
    # through them. Action and reward wrappers may differ (a student may clip or rescale its
    # actions where the teacher did not): the state a snapshot holds is the same.
    observation_wrappers: tuple[str, ...]
    simulator_version: str  # MuJoCo version (gymnasium's for classic control)
    machine: str  # CPU architecture: floating point results are exact only on the same one

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> EnvFingerprint:
        names = {f.name for f in dataclasses.fields(cls)}
        missing = names - set(data)
        if missing:
            raise ValueError(f"fingerprint lacks {sorted(missing)}")
        values = {k: data[k] for k in names}
        for key in ("derived_fields", "observation_shape", "observation_wrappers"):
            if not isinstance(values[key], (list, tuple)):
                raise ValueError(f"fingerprint field {key} is not a list")
            values[key] = tuple(values[key])
        for key, kinds in _FIELD_TYPES.items():
            if not isinstance(values[key], kinds) or isinstance(values[key], bool):
                raise ValueError(f"fingerprint field {key} has the wrong type")
        kwargs = json.loads(values["env_kwargs"])
        if not isinstance(kwargs, dict):
            raise ValueError("fingerprint field env_kwargs is not a JSON object")
        np.dtype(values["observation_dtype"])  # raises TypeError for an unknown dtype
        return cls(**values)

    def differences(self, env: EnvFingerprint) -> list[str]:
        """Human-readable lines, one per field in which ``env`` differs from this fingerprint."""
        lines = []
        for field in dataclasses.fields(self):
            mine, theirs = getattr(self, field.name), getattr(env, field.name)
            if mine == theirs:
                continue
            if field.name == "env_kwargs":
                lines.extend(_kwargs_differences(mine, theirs))
                continue
            label = _FIELD_LABELS.get(field.name, field.name.replace("_", " "))
            if field.name == "simulator_version":
                label = {"mujoco": "MuJoCo version", "classic_control": "gymnasium version"}.get(
                    self.simulator, label
                )
            lines.append(f"{label}: {mine!r} in the snapshot, {theirs!r} in the env")
        return lines


_FIELD_TYPES: dict[str, tuple[type, ...]] = {
    "env_id": (str,),
    "env_kwargs": (str,),
    "max_episode_steps": (int, type(None)),
    "simulator": (str,),
    "state_layout": (str,),
    "state_size": (int, type(None)),
    "derived_size": (int,),
    "observation_dtype": (str,),
    "simulator_version": (str,),
    "machine": (str,),
}

_FIELD_LABELS = {
    "env_id": "env id",
    "max_episode_steps": "time limit (max_episode_steps)",
    "state_size": "state size",
    "derived_fields": "derived MuJoCo arrays",
    "machine": "machine architecture",
}


def _kwargs_differences(mine: str, theirs: str) -> list[str]:
    a, b = json.loads(mine), json.loads(theirs)
    return [
        f"env kwarg {key}: {a.get(key, '<absent>')!r} in the snapshot, "
        f"{b.get(key, '<absent>')!r} in the env"
        for key in sorted(set(a) | set(b))
        if a.get(key, "<absent>") != b.get(key, "<absent>")
    ]


@dataclass(eq=False, slots=True)
class Snapshot:
    """Everything needed to continue an env exactly: small arrays and a few scalars.

    Made by :func:`capture` or taken from a :class:`~snapshotrl.SnapshotDataset`. Treat it as
    read-only. (It is not a frozen dataclass because freezing triples the cost of making one,
    and a capture should cost little next to an env step.)
    """

    fingerprint: EnvFingerprint  # shared by all snapshots of one env: costs a pointer each
    state: np.ndarray  # float64 simulator state
    derived: np.ndarray  # float64 derived arrays, concatenated (often empty)
    observation: np.ndarray  # what the env last returned; restore returns a copy
    elapsed_steps: int  # TimeLimit's counter; -1 without a TimeLimit
    rng_state: bytes  # the env's PCG64 np_random: 5 native-endian uint64 words
    episode_return: float  # RecordEpisodeStatistics' running return; nan without one
    episode_length: int  # RecordEpisodeStatistics' running length; -1 without one

    @property
    def nbytes(self) -> int:
        """Bytes of array data held (the shared fingerprint not counted)."""
        arrays = self.state.nbytes + self.derived.nbytes + self.observation.nbytes
        return arrays + len(self.rng_state) + 16  # + elapsed steps, episode return and length


# --------------------------------------------------------------------------------------
# The whole stack: simulator + wrappers, resolved once per env object.


def register_stateless_wrapper(wrapper_type: type[gym.Wrapper]) -> type[gym.Wrapper]:
    """Declare that ``wrapper_type`` keeps no state between steps, so snapshots may pass it.

    If it is an ``ObservationWrapper``, its ``observation()`` must be a pure function: it is
    applied to the env's observation when a snapshot is captured. Usable as a decorator.
    """
    if not (isinstance(wrapper_type, type) and issubclass(wrapper_type, gym.Wrapper)):
        raise TypeError(f"expected a gymnasium.Wrapper subclass, got {wrapper_type!r}")
    _STATELESS_WRAPPERS.add(wrapper_type)
    return wrapper_type


class _EnvAdapter:
    def __init__(self, env: gym.Env) -> None:
        if isinstance(env, gym.vector.VectorEnv):
            raise UnsupportedEnvError(
                f"capture/restore take a single env, got the vector env {type(env).__name__}; "
                "snapshot its sub-envs (e.g. SyncVectorEnv.envs[i]) one by one."
            )
        if not isinstance(env, gym.Env):
            raise TypeError(f"expected a gymnasium.Env, got {type(env).__name__}")
        self.name = _env_name(env)
        self.time_limit: TimeLimit | None = None
        self.episode_stats: RecordEpisodeStatistics | None = None
        self.order_enforcing: list[OrderEnforcing] = []
        self.env_checkers: list[PassiveEnvChecker] = []
        self.monitors: list[gym.Wrapper] = []  # Stable-Baselines3's Monitor: episode statistics too
        observation_wrappers: list[gym.ObservationWrapper] = []
        layer = env
        while isinstance(layer, gym.Wrapper):
            kind = type(layer)
            if kind is TimeLimit or kind is RecordEpisodeStatistics:
                attr = "time_limit" if kind is TimeLimit else "episode_stats"
                if getattr(self, attr) is not None:
                    raise UnsupportedEnvError(f"{self.name}: the stack holds {kind.__name__} twice")
                setattr(self, attr, layer)
            elif kind is OrderEnforcing:
                self.order_enforcing.append(layer)
            elif kind is PassiveEnvChecker:
                self.env_checkers.append(layer)
            elif is_sb3_monitor(kind):
                self.monitors.append(layer)
            elif kind in _STATELESS_WRAPPERS:
                if isinstance(layer, gym.ObservationWrapper):
                    observation_wrappers.insert(0, layer)  # applied inner to outer
            else:
                raise UnsupportedEnvError(
                    f"{self.name}: snapshotrl cannot tell what state the wrapper "
                    f"{kind.__module__}.{kind.__qualname__} keeps, so a snapshot could not "
                    "restore it exactly. If it keeps none, declare it with "
                    "snapshotrl.register_stateless_wrapper(" + kind.__name__ + "); otherwise "
                    "take snapshots of the env inside it (wrapper.env)."
                )
            layer = layer.env
        self.unwrapped = layer
        self.observation_wrappers = observation_wrappers
        self.simulator = make_simulator(layer, self.name)
        self.fingerprint = _make_fingerprint(env, self)
        self.verified: EnvFingerprint | None = None  # last fingerprint found equal to ours
        self._rng: GeneratorState | None = None

    def __reduce__(self):
        # A copied or pickled env rebuilds its adapter on first use: this one points into the
        # original's memory (MjData views, RNG bytes).
        return (type(None), ())

    def rng(self) -> GeneratorState:
        rng = self._rng
        # reset(seed=...) replaces the generator object; `np_random` makes one if there is none.
        if rng is None or rng.generator is not self.unwrapped._np_random:
            rng = self._rng = GeneratorState(self.unwrapped.np_random, self.name)
        return rng

    def observation(self) -> Any:
        obs = self.simulator.observation()
        for wrapper in self.observation_wrappers:
            obs = wrapper.observation(obs)
        return obs

    def check(self, fp: EnvFingerprint) -> None:
        differences = fp.differences(self.fingerprint)
        if differences:
            raise SnapshotMismatchError(
                f"this snapshot of {fp.env_id} cannot be restored into {self.name}:\n  "
                + "\n  ".join(differences)
            )
        self.verified = fp


_ATTRIBUTE = "_snapshotrl_adapter"


def _adapter(env: gym.Env) -> _EnvAdapter:
    # Kept in the env's own __dict__ (not looked up through the wrapper chain), so it lives
    # and dies with the env; a global table would keep every env alive through its adapter.
    adapter = env.__dict__.get(_ATTRIBUTE)
    if adapter is None or not adapter.simulator.is_current():
        adapter = _EnvAdapter(env)
        setattr(env, _ATTRIBUTE, adapter)
    return adapter


def is_sb3_monitor(kind: type) -> bool:
    """Stable-Baselines3's ``Monitor`` (told by name: SB3 need not be installed)."""
    return kind.__name__ == "Monitor" and kind.__module__ == "stable_baselines3.common.monitor"


def _env_name(env: gym.Env) -> str:
    spec = getattr(env.unwrapped, "spec", None)
    if spec is not None:
        return spec.id
    cls = type(env.unwrapped)
    return f"{cls.__module__}:{cls.__qualname__}"


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return repr(value)


def _describe_wrapper(wrapper: gym.Wrapper) -> str:
    """``Name({settings})``: a wrapper's type and constructor arguments, as they change results."""
    kwargs = dict(getattr(wrapper, "_saved_kwargs", None) or {})
    kwargs.pop("env", None)
    for key, value in kwargs.items():
        if callable(value):  # a function's repr holds its address: compare by name instead
            kwargs[key] = (
                f"{getattr(value, '__module__', '')}.{getattr(value, '__qualname__', repr(value))}"
            )
    return f"{type(wrapper).__name__}({json.dumps(kwargs, sort_keys=True, default=_jsonable)})"


def _constructor_kwargs(env: gym.Env) -> dict[str, Any]:
    """The kwargs the env was built with, defaults filled in, rendering options left out."""
    spec = getattr(env, "spec", None)
    if spec is not None and spec.kwargs is not None:
        given = dict(spec.kwargs)
    else:
        given = dict(getattr(env, "_ezpickle_kwargs", None) or {})
    try:
        bound = inspect.signature(type(env).__init__).bind_partial(None, **given)
    except (TypeError, ValueError):
        return {k: v for k, v in given.items() if k not in _RENDER_KWARGS}
    bound.apply_defaults()
    resolved: dict[str, Any] = {}
    for name, value in list(bound.arguments.items())[1:]:  # [0] is self
        kind = bound.signature.parameters[name].kind
        if kind is inspect.Parameter.VAR_KEYWORD:
            resolved.update(value)
        elif kind is not inspect.Parameter.VAR_POSITIONAL:
            resolved[name] = value
    return {k: v for k, v in resolved.items() if k not in _RENDER_KWARGS}


def _make_fingerprint(env: gym.Env, adapter: _EnvAdapter) -> EnvFingerprint:
    simulator = adapter.simulator
    space = env.observation_space
    kwargs = json.loads(json.dumps(_constructor_kwargs(adapter.unwrapped), default=_jsonable))
    return EnvFingerprint(
        env_id=adapter.name,
        env_kwargs=json.dumps(kwargs, sort_keys=True),
        max_episode_steps=None
        if adapter.time_limit is None
        else adapter.time_limit._max_episode_steps,
        simulator=simulator.simulator,
        state_layout=simulator.state_layout,
        state_size=simulator.state_size,
        derived_fields=simulator.derived_fields,
        derived_size=simulator.derived_size,
        observation_shape=tuple(space.shape or ()),
        observation_dtype=str(np.dtype(space.dtype)) if space.dtype is not None else "object",
        observation_wrappers=tuple(_describe_wrapper(w) for w in adapter.observation_wrappers),
        simulator_version=simulator.simulator_version,
        machine=platform.machine(),
    )


def fingerprint(env: gym.Env) -> EnvFingerprint:
    """The :class:`EnvFingerprint` of ``env``: what a snapshot restored into it must match."""
    return _adapter(env).fingerprint


def check_restorable(env: gym.Env, fp: EnvFingerprint) -> None:
    """Raise :class:`~snapshotrl.SnapshotMismatchError`, listing every difference, unless
    snapshots with fingerprint ``fp`` can be restored into ``env``."""
    _adapter(env).check(fp)


def observe(env: gym.Env) -> Any:
    """The observation ``env``'s current simulator state gives, computed afresh (through any
    stateless observation wrappers): what a restored snapshot's stored observation must be.
    None for an env of its own (:class:`SupportsSnapshot`), whose ``get_snapshot_observation``
    may return what it last returned rather than compute it."""
    adapter = _adapter(env)
    if adapter.simulator.simulator == "protocol":
        return None
    return adapter.observation()


def time_limit(env: gym.Env) -> TimeLimit | None:
    """The ``TimeLimit`` wrapper in ``env``'s stack (whose elapsed steps a snapshot holds), if any."""
    return _adapter(env).time_limit


# --------------------------------------------------------------------------------------
# The public pair.


def capture(env: gym.Env, *, observation: Any = None) -> Snapshot:
    """Record everything ``env`` needs to continue exactly from its current state.

    Args:
        env: a single env, e.g. what ``gym.make`` returns (the whole wrapper stack). It must
            have been reset.
        observation: the observation ``env`` last returned, if the caller has it at hand. It
            saves recomputing it (about 10 µs on Hopper); it is not checked, so pass exactly
            what ``reset``/``step`` returned or nothing.
    """
    adapter = _adapter(env)
    for wrapper in adapter.order_enforcing:
        if not wrapper._has_reset:
            raise SnapshotError(f"{adapter.name}: reset the env before capturing a snapshot")
    state, derived = adapter.simulator.get_state()
    obs = adapter.observation() if observation is None else observation
    stats = adapter.episode_stats
    time_limit = adapter.time_limit
    if stats is None and adapter.monitors:  # SB3's Monitor keeps the episode's rewards
        rewards = adapter.monitors[0].rewards
        episode_return, episode_length = float(sum(rewards)), len(rewards)
    else:
        episode_return = math.nan if stats is None else float(stats.episode_returns)
        episode_length = -1 if stats is None else int(stats.episode_lengths)
    return Snapshot(  # positional: measurably cheaper than keywords on this hot path
        adapter.fingerprint,
        state,
        derived,
        np.array(obs),  # a copy: envs may reuse their buffers
        -1 if time_limit is None else int(time_limit._elapsed_steps or 0),
        adapter.rng().get(),
        episode_return,
        episode_length,
    )


def restore(
    env: gym.Env, snap: Snapshot, *, restore_rng: bool = True, restore_statistics: bool = True
) -> tuple[Any, dict]:
    """Put ``env`` into the state ``snap`` was captured in and return its observation.

    ``env`` may be fresh (never reset) or mid-episode; afterwards it steps exactly as the
    captured env would have. ``restore_rng=False`` keeps ``env``'s own ``np_random``, so its
    later resets differ from the captured env's (useful when many episodes start from one
    snapshot). ``RecordEpisodeStatistics`` (and Stable-Baselines3's ``Monitor``) takes the
    snapshot's running return and length (or starts from zero if the captured env had none, or
    with ``restore_statistics=False``); its clock starts at the restore.

    Raises:
        SnapshotMismatchError: ``env`` differs from the captured env (id, kwargs, time limit,
            state size, MuJoCo version, ...); the message lists every difference.
    """
    adapter = _adapter(env)
    if snap.fingerprint is not adapter.verified:
        adapter.check(snap.fingerprint)
    adapter.simulator.set_state(snap.state, snap.derived)
    if adapter.time_limit is not None:
        adapter.time_limit._elapsed_steps = snap.elapsed_steps
    for wrapper in adapter.order_enforcing:
        wrapper._has_reset = True
    stats = adapter.episode_stats
    if stats is not None:
        tracked = restore_statistics and snap.episode_length >= 0
        stats.episode_returns = snap.episode_return if tracked else 0.0
        stats.episode_lengths = snap.episode_length if tracked else 0
        stats.episode_start_time = time.perf_counter()
    for monitor in adapter.monitors:
        tracked = restore_statistics and snap.episode_length > 0
        # The running sum and count are what Monitor reports at the episode's end.
        monitor.rewards = (
            [snap.episode_return] + [0.0] * (snap.episode_length - 1) if tracked else []
        )
        monitor.needs_reset = False
    if restore_rng:
        adapter.rng().set(snap.rng_state)
    obs, info = snap.observation.copy(), {}
    for checker in adapter.env_checkers:
        if not checker.checked_step:  # its first step compares against what reset returned
            checker._previous_data = (obs, info)
    return obs, info
