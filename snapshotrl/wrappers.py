"""``SnapshotReset``: S3RL (and SnapshotRL, and their ablations) as an environment wrapper.

The learning algorithm is not touched: during the first ``phase_steps`` environment steps,
each ``reset()`` puts the env into a snapshot of a state the teacher visited (chosen with
Status Classification), and episodes are cut short after ``truncate`` steps (Student
Trajectory Truncation); after the phase the wrapper steps aside (weaning).
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, SupportsFloat

import gymnasium as gym
import numpy as np

from .checks import check_count
from .dataset import SnapshotDataset
from .errors import DatasetFileError
from .sampling import ClusterSampler, UniformSampler, kmeans_1d
from .snapshot import is_sb3_monitor, observe, restore, time_limit

__all__ = [
    "ABLATION",
    "METHODS",
    "EpisodeStart",
    "JumpStart",
    "SnapshotReset",
    "make_vector_env",
    "method_settings",
    "phase_shares",
]

# The methods of the paper's ablation, by the names used everywhere (CLI, files, plots) ...
# ``srl-paper`` is SRL as the paper's code ran it: a fresh time limit from each snapshot.
ABLATION = ("baseline", "baseline+stt", "srl", "srl-paper", "srl+sc", "srl+stt", "s3rl")
# ... S3RL with some plain starts mixed into the phase, or with snapshot starts only when the
# student stalls (both beyond the paper), and Jump-Start RL, the closest related idea.
METHODS = (*ABLATION, "s3rl+mix", "s3rl+stall", "jsrl")


def method_settings(
    method: str,
    clusters: int = 6,
    truncate: int = 100,
    mix: tuple[float, float] = (0.0, 1.0),
    stall_window: int = 5,
) -> dict[str, Any] | None:
    """How a method builds its training env: the :class:`SnapshotReset` arguments, or
    ``{"jump_start": True}`` for ``jsrl`` (a :class:`JumpStart` wrapper), or ``None`` for no
    wrapper at all.

    >>> method_settings("s3rl")
    {'snapshots': True, 'clusters': 6, 'truncate': 100}
    >>> method_settings("baseline+stt", truncate=50)
    {'snapshots': False, 'clusters': None, 'truncate': 50}
    >>> method_settings("srl-paper")
    {'snapshots': True, 'clusters': None, 'truncate': None, 'fresh_time_limit': True}
    >>> method_settings("s3rl+mix", mix=(0.5, 0.5))["plain_reset_prob"]
    (0.5, 0.5)
    >>> method_settings("s3rl+stall")["stall_window"]
    5
    >>> method_settings("jsrl")
    {'jump_start': True}
    """
    table = {
        "baseline": None,
        "baseline+stt": {"snapshots": False, "clusters": None, "truncate": truncate},
        "srl": {"snapshots": True, "clusters": None, "truncate": None},
        "srl-paper": {
            "snapshots": True,
            "clusters": None,
            "truncate": None,
            "fresh_time_limit": True,
        },
        "srl+sc": {"snapshots": True, "clusters": clusters, "truncate": None},
        "srl+stt": {"snapshots": True, "clusters": None, "truncate": truncate},
        "s3rl": {"snapshots": True, "clusters": clusters, "truncate": truncate},
        "s3rl+mix": {
            "snapshots": True,
            "clusters": clusters,
            "truncate": truncate,
            "plain_reset_prob": tuple(mix),
        },
        "s3rl+stall": {
            "snapshots": True,
            "clusters": clusters,
            "truncate": truncate,
            "stall_window": stall_window,
        },
        "jsrl": {"jump_start": True},
    }
    if method not in table:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    return table[method]


_SAMPLER_SALT = 0x5EED5A4D  # so the sampler's stream differs from the env's for the same seed
_MIX_SALT = 0x313C5A17  # and the plain-start coin's from both


def plain_reset_probability(
    plain_reset_prob: float | tuple[float, float], step: int, phase_steps: int
) -> float:
    """The chance that a reset ``step`` steps into the phase is a plain one: a constant ``p``,
    or ``(p0, p1)`` going linearly from ``p0`` at the phase's start to ``p1`` at its end.

    >>> plain_reset_probability(0.3, 500, 1000), plain_reset_probability((0.0, 1.0), 250, 1000)
    (0.3, 0.25)
    """
    if isinstance(plain_reset_prob, (int, float)):
        return float(plain_reset_prob)
    p0, p1 = plain_reset_prob
    fraction = min(step / phase_steps, 1.0) if phase_steps else 1.0
    return float(p0 + (p1 - p0) * fraction)


def _check_plain_reset_prob(value: Any) -> float | tuple[float, float]:
    ends = (value,) if isinstance(value, (int, float)) and not isinstance(value, bool) else value
    try:
        ok = len(ends) in (1, 2) and all(
            isinstance(p, (int, float)) and not isinstance(p, bool) and 0 <= p <= 1 for p in ends
        )
    except TypeError:
        ok = False
    if not ok:
        raise ValueError(
            f"plain_reset_prob must be a probability p or a pair (p0, p1) of them, got {value!r}"
        )
    return float(ends[0]) if len(ends) == 1 else (float(ends[0]), float(ends[1]))


class EpisodeStart(NamedTuple):
    """One entry of :attr:`SnapshotReset.starts`: how an episode began."""

    step: int  # steps taken through the wrapper before this episode
    snapshot: int  # dataset index it was restored from; -1 for a plain reset
    cluster: int  # its value cluster; -1 for a plain reset or uniform sampling


def phase_split(starts: Sequence[EpisodeStart], phase_steps: int, total_steps: int) -> dict:
    """How the phase's steps went: the episodes that started in it from a snapshot and with a
    plain reset, and the steps each kind took before the phase ended (``total_steps``: the
    steps taken so far, so a phase still on counts up to now).

    >>> starts = [EpisodeStart(0, -1, -1), EpisodeStart(30, 4, 1), EpisodeStart(40, -1, -1)]
    >>> phase_split(starts, phase_steps=50, total_steps=80)
    {'snapshot_starts': 1, 'plain_starts': 2, 'snapshot_steps': 10, 'plain_steps': 40}
    """
    split = {"snapshot_starts": 0, "plain_starts": 0, "snapshot_steps": 0, "plain_steps": 0}
    end = min(int(phase_steps), int(total_steps))
    for start, after in zip(starts, [*starts[1:], None]):
        if start.step >= end:
            break
        kind = "plain" if start.snapshot == -1 else "snapshot"
        split[f"{kind}_starts"] += 1
        split[f"{kind}_steps"] += min(end if after is None else after.step, end) - start.step
    return split


class PhaseEpisode:
    """The running episode of a wrapper that changes how episodes start (:class:`SnapshotReset`,
    :class:`JumpStart`): its return and length since its start, and, when it ends, the
    ``info["phase_episode"]`` record that keeps it apart from real episodes.

    >>> episode = PhaseEpisode()
    >>> episode.step(1.5); episode.step(2.0)
    >>> info = {"episode": {"r": 9.0, "l": 7}}   # an inner RecordEpisodeStatistics' view
    >>> episode.report(info, index=3)
    >>> info
    {'phase_episode': {'r': 3.5, 'l': 2, 'index': 3, 'inner': {'r': 9.0, 'l': 7}}}
    """

    def __init__(self) -> None:
        self.steps, self.total = 0, 0.0

    def start(self) -> None:
        self.steps, self.total = 0, 0.0

    def step(self, reward: SupportsFloat) -> None:
        self.steps += 1
        self.total += float(reward)

    def report(self, info: dict[str, Any], **extra: Any) -> None:
        """Put the ended episode in ``info["phase_episode"]`` (with ``extra``), and move an inner
        ``RecordEpisodeStatistics``' ``info["episode"]`` inside it: ``info["episode"]`` only
        ever describes real episodes."""
        inner = info.pop("episode", None)
        info["phase_episode"] = {
            "r": self.total,
            "l": self.steps,
            **extra,
            **({"inner": inner} if inner is not None else {}),
        }

    def state_dict(self) -> dict[str, Any]:
        return {"episode_steps": self.steps, "episode_return": self.total}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.steps, self.total = int(state["episode_steps"]), float(state["episode_return"])


class StallGate:
    """Whether the next reset of the phase starts from a snapshot (``s3rl+stall``): only when
    the student has stopped improving from the env's own starts.

    After each plain episode the mean return of the last ``window`` plain episodes is compared
    with the mean of the ``window`` before them. Not higher: the student has stalled, and the
    next resets are snapshot starts until they have taken as many steps as that plain episode
    did (the snapshot episode running then goes on to its end). Until ``2 * window`` plain
    episodes have ended, and whenever the student is still improving, resets are plain.

    >>> gate = StallGate(window=2)
    >>> for r in (1.0, 2.0, 3.0, 4.0):
    ...     gate.plain_episode_ended(r, length=10)
    >>> gate.snapshot_next()   # 3.5 after 1.5: improving
    False
    >>> gate.plain_episode_ended(0.0, length=10)
    >>> gate.snapshot_next()   # 2.0 after 2.5: stalled
    True
    >>> for _ in range(10):
    ...     gate.snapshot_step()
    >>> gate.snapshot_next()   # the stall's 10 steps are spent
    False
    """

    def __init__(self, window: int) -> None:
        check_count("stall_window", window, 1)
        self.window = int(window)
        self.returns: list[float] = []  # of the last 2 * window plain episodes, oldest first
        self.budget = 0  # snapshot steps left before the next plain start

    def snapshot_next(self) -> bool:
        return self.budget > 0

    def plain_episode_ended(self, episode_return: float, length: int) -> None:
        self.returns = [*self.returns, float(episode_return)][-2 * self.window :]
        if len(self.returns) == 2 * self.window:
            before, recent = self.returns[: self.window], self.returns[self.window :]
            if np.mean(recent) <= np.mean(before):
                self.budget = int(length)

    def snapshot_step(self) -> None:
        self.budget = max(self.budget - 1, 0)

    def state_dict(self) -> dict[str, Any]:
        return {"returns": list(self.returns), "budget": self.budget}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.returns = [float(r) for r in state["returns"]]
        self.budget = int(state["budget"])


def _warn_if_counted_outside(caller: Any) -> None:
    """Warn (once per wrapper) when an episode-statistics wrapper sits *outside* SnapshotReset:
    it would count the short phase episodes as if they were real (SB3 puts its ``Monitor``
    around a plain env it is given)."""
    outer = type(caller.f_locals.get("self", None)) if caller is not None else type(None)
    counts = issubclass(outer, gym.wrappers.RecordEpisodeStatistics) or is_sb3_monitor(outer)
    if counts:
        warnings.warn(
            f"{outer.__name__} is outside SnapshotReset, so it counts the short snapshot-phase "
            "episodes as real ones (SB3's ep_rew_mean mixes them in). Put it inside: "
            "SnapshotReset(Monitor(gym.make(...)), ds), or build the envs with "
            "snapshotrl.sb3.make_vec_env(...)",
            stacklevel=3,
        )


def _check_consistent(stored: Any, recomputed: Any, index: int) -> None:
    """Refuse a snapshot whose stored observation is not what its state gives: an altered or
    damaged dataset (its arrays may each be well-formed), found on its first use."""
    if not isinstance(stored, np.ndarray) or not isinstance(recomputed, np.ndarray):
        return  # dict or tuple observations: nothing cheap to compare
    if stored.shape != recomputed.shape or not np.allclose(
        stored, recomputed, rtol=1e-6, atol=1e-6
    ):
        raise DatasetFileError(
            f"snapshot {index} of the dataset does not hold together: its stored observation is not "
            "what its simulator state gives (a damaged or altered file); collect the dataset again"
        )


class SnapshotReset(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Start episodes from a teacher's snapshots for the first ``phase_steps`` steps.

    ==============  ============================================  ==============================
    method          arguments                                     episodes during the phase
    ==============  ============================================  ==============================
    ``s3rl``        ``dataset, clusters=6, truncate=100``         snapshot starts, by cluster, T=100
    ``srl+stt``     ``dataset, clusters=None, truncate=100``      snapshot starts, uniform, T=100
    ``srl+sc``      ``dataset, clusters=6, truncate=None``        snapshot starts, by cluster
    ``srl``         ``dataset, clusters=None, truncate=None``     snapshot starts, uniform
    ``srl-paper``   ``dataset, clusters=None, truncate=None,``    snapshot starts, uniform, a
                    ``fresh_time_limit=True``                     whole time limit from each
    ``baseline+stt`` ``None, truncate=100``                       plain resets, T=100
    ==============  ============================================  ==============================

    * **Sampling.** With ``clusters=K`` the dataset's teacher values are split into K clusters
      by exact 1-D k-means; a reset draws a cluster uniformly, then a snapshot in it uniformly.
      ``clusters=None`` draws uniformly among all snapshots. ``reset()``'s ``info["snapshot"]``
      says which snapshot (``index``, ``cluster``, teacher ``value``, the teacher's ``episode``
      and ``step``).
    * **Truncation (STT).** An episode that starts during the phase is truncated
      (``truncated=True``, never ``terminated``) after exactly ``truncate`` steps, unless it
      terminates first; a snapshot from late in the teacher's episode still gets its
      ``truncate`` steps (the time limit's count is moved back as far as needed, never
      forward). ``truncate=None`` keeps the env's own horizon *counted from the start of the
      teacher's episode*: a snapshot taken at step 600 of a 1000-step env leaves 400 steps, so
      no episode runs longer than the unwrapped env allows. ``fresh_time_limit=True`` counts
      the time limit afresh from each snapshot instead, as the paper's code did (a snapshot at
      step 600 gets 1000 more steps): method ``srl-paper``, the paper's SRL.
    * **Mixed starts** (``plain_reset_prob``, method ``s3rl+mix``; beyond the paper). During
      the phase a reset is a plain one with probability ``p``: a constant, or ``(p0, p1)``
      rising linearly over the phase (a gradual weaning instead of a switch). Such an episode
      is a real one: the env's own start and time limit, no STT cut, reported in
      ``info["episode"]`` as after the phase. ``EpisodeStart.snapshot`` is -1 for it.
    * **Snapshot starts on stalls** (``stall_window=n``, method ``s3rl+stall``; beyond the
      paper, adaptive). During the phase resets are plain (real episodes, as with mixing)
      while the student's plain returns are still rising, and snapshot starts for about as
      many steps as a plain episode after one that shows a stall: see :class:`StallGate`.
    * **Weaning.** Steps taken through this wrapper are counted; a phase episode (from a
      snapshot, or cut by STT) running when the count reaches ``phase_steps`` is truncated at
      that step (a plain start of the phase, a real episode, runs to its own end), and from
      then on the wrapper is transparent: plain resets, the env's own time limit, nothing
      else changed.
      ``phase_steps=0`` makes it transparent from the start.
    * **Separate statistics.** An episode that starts during the phase (from a snapshot, or
      a plain start cut by STT in ``baseline+stt``) is not a real episode: when it ends, its
      return and length since its start are in ``info["phase_episode"]``, with the snapshot's
      ``index`` (-1 for a plain start) and the teacher's return up to the snapshot
      (``teacher_return``). If an inner ``RecordEpisodeStatistics`` wrote ``info["episode"]``
      for it, that entry is moved to ``info["phase_episode"]["inner"]``, so ``info["episode"]``
      only ever describes real episodes. Put ``RecordEpisodeStatistics`` *inside* this wrapper,
      not outside: outside, it would count phase episodes as if they were real. With
      Stable-Baselines3, put its ``Monitor`` inside (``SnapshotReset(Monitor(gym.make(...)),
      ds)``) or use :func:`snapshotrl.sb3.make_vec_env`: given an env without one, SB3 adds a
      ``Monitor`` outside the wrapper, whose ``ep_rew_mean`` would mix the short phase episodes
      in; the first ``reset()`` warns when it comes from a statistics wrapper outside.
    * **Vector envs.** Use one wrapper per sub-env (each samples its own snapshots);
      :func:`make_vector_env` builds them and splits ``phase_steps`` over the sub-envs so that
      together they take exactly ``phase_steps`` steps in the phase.

    The env's own RNG is left alone by snapshot starts (``restore_rng=False``), so the plain
    resets after the phase are as random as without the wrapper. ``reset(seed=s)`` seeds the
    env and the snapshot sampler.

    >>> import gymnasium as gym, numpy as np, snapshotrl
    >>> ds = snapshotrl.collect("Pendulum-v1", lambda obs: np.zeros(1), episodes=2, every=20,
    ...                         value_fn=lambda obs: float(obs[0]))
    >>> env = snapshotrl.SnapshotReset(gym.make("Pendulum-v1"), ds, clusters=2, truncate=5,
    ...                                phase_steps=10, seed=0)
    >>> obs, info = env.reset(seed=0)
    >>> sorted(info["snapshot"])
    ['cluster', 'episode', 'index', 'step', 'value']
    >>> for t in range(5):
    ...     obs, reward, terminated, truncated, info = env.step(np.zeros(1))
    >>> truncated, info["phase_episode"]["l"]
    (True, 5)
    >>> [start.snapshot >= 0 for start in env.starts]
    [True]
    """

    def __init__(
        self,
        env: gym.Env,
        dataset: SnapshotDataset | None,
        *,
        clusters: int | None = 6,
        truncate: int | None = 100,
        phase_steps: int = 100_000,
        seed: int | None = None,
        fresh_time_limit: bool = False,
        plain_reset_prob: float | tuple[float, float] = 0.0,
        stall_window: int | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            dataset=dataset,
            clusters=clusters,
            truncate=truncate,
            phase_steps=phase_steps,
            seed=seed,
            fresh_time_limit=fresh_time_limit,
            plain_reset_prob=plain_reset_prob,
            stall_window=stall_window,
            _disable_deepcopy=True,
        )
        gym.Wrapper.__init__(self, env)
        if dataset is not None and not isinstance(dataset, SnapshotDataset):
            raise TypeError(
                f"dataset must be a snapshotrl.SnapshotDataset or None, got {type(dataset).__name__}"
            )
        if truncate is not None:
            check_count("truncate", truncate, 1)
        check_count("phase_steps", phase_steps, 0)
        if seed is not None:
            check_count("seed", seed, 0)
        if clusters is not None:
            check_count("clusters", clusters, 1)
        self.dataset = dataset
        self.truncate = truncate
        self.fresh_time_limit = bool(fresh_time_limit)
        self.plain_reset_prob = _check_plain_reset_prob(plain_reset_prob)
        self._mixing = self.plain_reset_prob not in (0.0, (0.0, 0.0))
        if self._mixing and dataset is None:
            raise ValueError(
                "plain_reset_prob mixes plain starts into snapshot starts: give a dataset"
            )
        self.stall_window = stall_window
        self._gate = None if stall_window is None else StallGate(stall_window)
        if self._gate is not None and dataset is None:
            raise ValueError(
                "stall_window chooses between plain and snapshot starts: give a dataset"
            )
        if self._gate is not None and self._mixing:
            raise ValueError(
                "stall_window and plain_reset_prob are two ways to choose plain starts: give one"
            )
        self._plain_in_phase = False  # the running episode is a plain start of the phase
        self.phase_steps = int(phase_steps)
        self.clusters = clusters if dataset is not None else None
        self.labels: np.ndarray | None = None  # cluster of each snapshot
        if dataset is not None:
            if len(dataset) == 0:
                raise ValueError("the snapshot dataset is empty")
            dataset.check_compatible(env)  # another env or other kwargs fail here, not later
            if clusters is not None:
                if dataset.values is None:
                    raise ValueError(
                        "clusters needs teacher values, and this dataset has none: collect it "
                        "with value_fn=..., or pass clusters=None for uniform sampling"
                    )
                self.labels, _ = kmeans_1d(dataset.values, clusters)
        self._seed = seed
        self._sampler = self._make_sampler(seed)
        self._mix_rng = self._make_mix_rng(seed)
        self.total_steps = 0  # steps taken through this wrapper
        self.starts: list[EpisodeStart] = []
        self._episode = PhaseEpisode()
        self._caller_checked = False  # whether the first reset's caller was looked at
        self._phase_episode = False  # started in the phase, from a snapshot or to be truncated
        self._snapshot = -1  # dataset index this episode started from, or -1

    def state_dict(self) -> dict[str, Any]:
        """The wrapper's own state (counters, sampler RNG, current episode), for checkpoints.

        The env inside is snapshotted separately with :func:`snapshotrl.capture`.
        """
        return {
            "total_steps": self.total_steps,
            "starts": [list(s) for s in self.starts],
            **self._episode.state_dict(),
            "phase_episode": self._phase_episode,
            "snapshot": self._snapshot,
            "sampler_rng": None if self._sampler is None else self._sampler.rng.bit_generator.state,
            "mix_rng": None if self._mix_rng is None else self._mix_rng.bit_generator.state,
            "stall": None if self._gate is None else self._gate.state_dict(),
            "plain_in_phase": self._plain_in_phase,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.total_steps = int(state["total_steps"])
        self.starts = [EpisodeStart(*s) for s in state["starts"]]
        self._episode.load_state_dict(state)
        self._phase_episode = bool(state["phase_episode"])
        self._snapshot = int(state["snapshot"])
        if self._sampler is not None and state["sampler_rng"] is not None:
            self._sampler.rng.bit_generator.state = state["sampler_rng"]
        if self._mix_rng is not None and state.get("mix_rng") is not None:
            self._mix_rng.bit_generator.state = state["mix_rng"]
        if self._gate is not None and state.get("stall") is not None:
            self._gate.load_state_dict(state["stall"])
        self._plain_in_phase = bool(state.get("plain_in_phase", False))

    @property
    def in_phase(self) -> bool:
        """Whether the snapshot phase is still on (``total_steps < phase_steps``)."""
        return self.total_steps < self.phase_steps

    def phase_split(self) -> dict[str, int]:
        """The phase's episodes and steps so far, from a snapshot and plain: see
        :func:`phase_split`. What a run of a snapshot method records in its ``done.json``."""
        return phase_split(self.starts, self.phase_steps, self.total_steps)

    @property
    def in_phase_episode(self) -> bool:
        """Whether the running episode is a phase episode (from a snapshot, or cut by STT): one
        reported in ``info["phase_episode"]`` when it ends, not as a real episode."""
        return self._phase_episode

    def _make_sampler(self, seed: Any) -> UniformSampler | ClusterSampler | None:
        if self.dataset is None:
            return None
        rng_seed = None if seed is None else [int(s) for s in np.atleast_1d(seed)] + [_SAMPLER_SALT]
        if self.labels is None:
            return UniformSampler(len(self.dataset), seed=rng_seed)
        return ClusterSampler(self.labels, seed=rng_seed)

    def _make_mix_rng(self, seed: Any) -> np.random.Generator | None:
        if not self._mixing:
            return None  # nothing drawn: runs without mixing keep their streams
        rng_seed = None if seed is None else [int(s) for s in np.atleast_1d(seed)] + [_MIX_SALT]
        return np.random.default_rng(rng_seed)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        if not self._caller_checked:
            self._caller_checked = True
            _warn_if_counted_outside(sys._getframe(1))
        self._episode.start()
        in_phase = self.in_phase
        if seed is not None and in_phase and self.dataset is not None:
            both = [seed] if self._seed is None else [seed, self._seed]
            self._sampler = self._make_sampler(both)  # seeded with the env, as a plain reset
            self._mix_rng = self._make_mix_rng(both)
        if self._gate is not None:
            plain = in_phase and not self._gate.snapshot_next()
        else:
            plain = (
                in_phase
                and self._mixing
                and self._mix_rng.random()
                < plain_reset_probability(self.plain_reset_prob, self.total_steps, self.phase_steps)
            )
        self._plain_in_phase = plain
        self._phase_episode = (
            in_phase and not plain and (self.dataset is not None or self.truncate is not None)
        )
        if not in_phase or self.dataset is None or plain:
            self._snapshot = -1
            self.starts.append(EpisodeStart(self.total_steps, -1, -1))
            return self.env.reset(seed=seed, options=options)

        if seed is not None:  # seed the env's RNG as a plain reset would
            self.env.reset(seed=seed, options=options)
        index = self._sampler.sample()
        self._snapshot = index
        cluster = -1 if self.labels is None else int(self.labels[index])
        self.starts.append(EpisodeStart(self.total_steps, index, cluster))
        obs, info = restore(
            self.env, self.dataset[index], restore_rng=False, restore_statistics=False
        )
        _check_consistent(obs, observe(self.env), index)
        limit = time_limit(self.env)
        if self.fresh_time_limit and limit is not None:  # the whole limit from the snapshot
            limit._elapsed_steps = 0
        elif self.truncate is not None and limit is not None:  # leave room for T steps
            room = max(limit._max_episode_steps - self.truncate, 0)
            limit._elapsed_steps = min(limit._elapsed_steps, room)
        ds = self.dataset
        info["snapshot"] = {
            "index": index,
            "cluster": cluster,
            "value": float(ds.values[index]) if ds.values is not None else float("nan"),
            "episode": int(ds.episode_index[index]),
            "step": int(ds.step_index[index]),
        }
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.total_steps += 1
        self._episode.step(reward)
        if self._gate is not None and self.total_steps <= self.phase_steps:
            if self._phase_episode:
                self._gate.snapshot_step()
            elif self._plain_in_phase and (terminated or truncated):
                self._gate.plain_episode_ended(self._episode.total, self._episode.steps)
        if self._phase_episode and not terminated:
            # STT, and the end of the phase: no phase episode runs past phase_steps.
            if self.total_steps == self.phase_steps or (
                self.truncate is not None and self._episode.steps >= self.truncate
            ):
                truncated = True
        if (terminated or truncated) and self._phase_episode:
            index = self._snapshot
            teacher_return = float(self.dataset.return_so_far[index]) if index >= 0 else 0.0
            self._episode.report(info, index=index, teacher_return=teacher_return)
        return obs, reward, terminated, truncated, info


class JumpStart(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Jump-Start RL (Uchendu et al., 2023): the teacher acts for the first ``h`` steps of each
    episode, the student from there on, and ``h`` shrinks on a curriculum.

    The snapshot methods start the student *in* states the teacher visited; JSRL gets there by
    letting the teacher play. This wrapper plays the teacher's part inside ``reset()``:

    * **Teacher samples.** JSRL puts the roll-in's transitions in the student's replay buffer.
      With ``teacher_samples=True`` (the default) ``reset()``'s
      ``info["jump_start"]["transitions"]`` lists them, ``(obs, action, reward, next_obs,
      terminated, truncated)`` each, for an off-policy learner to add (snapshotrl's TD3 and SAC
      do; PPO, on-policy, leaves them out, as JSRL's on-policy variant does).
      ``teacher_samples=False`` keeps them from the learner: JSRL without teacher samples.
    * **Curriculum.** The roll-in starts at ``horizon`` steps (default: half the env's time
      limit) and shrinks over ``stages`` stages to ``horizon / stages``; at stage ``i``
      (0-based) the teacher plays ``round(horizon * (1 - i / stages))`` steps. When to move on:

      - ``curriculum="return"`` (JSRL's rule): call :meth:`observe_return` with the return of
        the combined policy (teacher for ``h`` steps, then the student) after each evaluation;
        the curriculum moves to the next stage when that return reaches the best one so far
        less ``tolerance`` of it (``best - tolerance * |best|``). snapshotrl's trainers do this
        at every evaluation once learning has started.
      - ``curriculum="steps"`` (the default here, since it needs no evaluation): the phase is
        cut into ``stages`` equal parts of student steps, one stage each.

      Either way the roll-ins stop when the student has taken ``phase_steps`` steps (the same
      weaning point as :class:`SnapshotReset`'s), or when the last stage is passed.
    * **Counting.** The teacher's steps are not the student's: :attr:`total_steps` and the
      phase count student steps only, as a trainer does; :attr:`teacher_steps` counts the
      teacher's (every roll-in step, also of roll-ins that ended in a fall), for reports that
      count all env steps. The roll-in runs through the env's time limit, so after ``h``
      teacher steps a 1000-step episode leaves the student ``1000 - h``. ``reset()``'s
      ``info["jump_start"]`` says how many steps the teacher played (``steps``) and what it
      earned (``teacher_return``).
    * **Separate statistics.** As with :class:`SnapshotReset`, an episode with a roll-in is not
      a real episode: when it ends, ``info["phase_episode"]`` holds the student's return
      and length (``r``, ``l``), ``teacher_return`` and ``teacher_steps``, and an inner
      ``RecordEpisodeStatistics``' ``info["episode"]`` (teacher and student together) is moved
      to ``info["phase_episode"]["inner"]``. The episode running when the phase ends is
      truncated there.
    * If the episode ends during the roll-in (the teacher fell), the env is reset again and
      the student starts that episode from the plain reset.

    >>> import gymnasium as gym, numpy as np, snapshotrl
    >>> env = snapshotrl.JumpStart(gym.make("Pendulum-v1"), lambda obs: np.zeros(1),
    ...                            horizon=50, stages=5, phase_steps=400)
    >>> obs, info = env.reset(seed=0)
    >>> info["jump_start"]["steps"], len(info["jump_start"]["transitions"]), env.teacher_steps
    (50, 50, 50)
    >>> env.rollin_steps(80), env.rollin_steps(399), env.rollin_steps(400)
    (40, 10, 0)
    >>> by_return = snapshotrl.JumpStart(gym.make("Pendulum-v1"), lambda obs: np.zeros(1),
    ...                                  horizon=50, stages=5, curriculum="return")
    >>> [by_return.observe_return(r) for r in (-900.0, -1200.0, -920.0)], by_return.rollin_steps()
    ([False, False, True], 40)
    """

    def __init__(
        self,
        env: gym.Env,
        teacher: Callable[[Any], Any],
        *,
        horizon: int | None = None,
        stages: int = 10,
        phase_steps: int = 100_000,
        curriculum: str = "steps",
        tolerance: float = 0.05,
        teacher_samples: bool = True,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            teacher=teacher,
            horizon=horizon,
            stages=stages,
            phase_steps=phase_steps,
            curriculum=curriculum,
            tolerance=tolerance,
            teacher_samples=teacher_samples,
            _disable_deepcopy=True,
        )
        gym.Wrapper.__init__(self, env)
        if not callable(teacher):
            raise TypeError(
                f"teacher must be a policy, a function obs -> action; got {type(teacher).__name__}"
            )
        limit = env.spec.max_episode_steps if env.spec is not None else None
        if horizon is None:
            if not limit:
                raise ValueError(
                    "the env has no time limit to take a default horizon from: pass horizon=..."
                )
            horizon = default_jsrl_horizon(limit)
        check_count("horizon", horizon, 1)
        if limit and horizon >= limit:
            raise ValueError(
                f"horizon {horizon} leaves the student no steps of a {limit}-step episode"
            )
        check_count("stages", stages, 1)
        check_count("phase_steps", phase_steps, 0)
        if curriculum not in CURRICULA:
            raise ValueError(
                f"curriculum must be one of {', '.join(CURRICULA)}, got {curriculum!r}"
            )
        if not (isinstance(tolerance, (int, float)) and 0 <= tolerance < 1):
            raise ValueError(f"tolerance must be a number in [0, 1), got {tolerance!r}")
        self.teacher = teacher
        self.horizon = int(horizon)
        self.stages = int(stages)
        self.phase_steps = int(phase_steps)
        self.curriculum = curriculum
        self.tolerance = float(tolerance)
        self.teacher_samples = bool(teacher_samples)
        self.total_steps = 0  # student steps taken through this wrapper
        self.teacher_steps = 0  # teacher steps, all roll-ins together
        self.stage = 0  # the return curriculum's stage (the step curriculum computes its own)
        self.best_return: float | None = None  # the best combined return observed so far
        self._episode = PhaseEpisode()  # the student's part of it
        self._rollin = 0  # the roll-in of the current episode
        self._teacher_return = 0.0

    @property
    def in_phase(self) -> bool:
        return self.total_steps < self.phase_steps

    @property
    def in_phase_episode(self) -> bool:
        """Whether the running episode began with the teacher's roll-in: one reported in
        ``info["phase_episode"]`` when it ends, not as a real episode."""
        return self._rollin > 0

    def rollin_steps(self, total_steps: int | None = None) -> int:
        """How many steps the teacher plays in an episode that starts after ``total_steps``
        student steps (default: now), at the curriculum's current stage."""
        step = self.total_steps if total_steps is None else total_steps
        if step >= self.phase_steps:
            return 0
        stage = step * self.stages // self.phase_steps if self.curriculum == "steps" else self.stage
        if stage >= self.stages:
            return 0
        return round(self.horizon * (1 - stage / self.stages))

    def observe_return(self, value: float) -> bool:
        """JSRL's curriculum rule, for ``curriculum="return"``: given the combined policy's
        evaluation return at the current stage, move to the next stage if it reaches the best
        return so far less ``tolerance`` of it. Returns whether it moved. The first return
        observed only sets the best."""
        if self.curriculum != "return":
            raise ValueError('observe_return drives curriculum="return"; this one is by steps')
        value = float(value)
        moved = False
        if self.best_return is not None and self.stage < self.stages:
            if value >= self.best_return - self.tolerance * abs(self.best_return):
                self.stage += 1
                moved = True
        if self.best_return is None or value > self.best_return:
            self.best_return = value
        return moved

    def state_dict(self) -> dict[str, Any]:
        """The wrapper's counters, curriculum and current episode, for checkpoints (the env
        inside is snapshotted separately)."""
        return {
            "total_steps": self.total_steps,
            **self._episode.state_dict(),
            "rollin": self._rollin,
            "teacher_return": self._teacher_return,
            "teacher_steps_total": self.teacher_steps,
            "stage": self.stage,
            "best_return": self.best_return,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.total_steps = int(state["total_steps"])
        self._episode.load_state_dict(state)
        self._rollin = int(state.get("rollin", state.get("teacher_steps", 0)))
        self._teacher_return = float(state["teacher_return"])
        self.teacher_steps = int(state.get("teacher_steps_total", 0))
        self.stage = int(state.get("stage", 0))
        best = state.get("best_return")
        self.best_return = None if best is None else float(best)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict]:
        self._episode.start()
        self._rollin, self._teacher_return = 0, 0.0
        obs, info = self.env.reset(seed=seed, options=options)
        transitions: list[tuple] = []
        for _ in range(self.rollin_steps()):
            action = self.teacher(obs)
            next_obs, reward, terminated, truncated, info = self.env.step(action)
            self.teacher_steps += 1
            if self.teacher_samples:
                stored = np.array(action, dtype=np.float64)
                if isinstance(self.action_space, gym.spaces.Box):  # what the env acted on
                    stored = np.clip(stored, self.action_space.low, self.action_space.high)
                transitions.append((obs, stored, float(reward), next_obs, terminated, truncated))
            obs = next_obs
            self._rollin += 1
            self._teacher_return += float(reward)
            if terminated or truncated:  # the episode ended in the roll-in: a plain start
                self._rollin, self._teacher_return = 0, 0.0
                obs, info = self.env.reset()
                break
        info["jump_start"] = {"steps": self._rollin, "teacher_return": self._teacher_return}
        if self.teacher_samples:
            info["jump_start"]["transitions"] = transitions
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.total_steps += 1
        self._episode.step(reward)
        jumped = self.in_phase_episode
        if jumped and not terminated and self.total_steps == self.phase_steps:
            truncated = True  # no episode with a roll-in runs past the phase
        if (terminated or truncated) and jumped:
            self._episode.report(
                info, teacher_steps=self._rollin, teacher_return=self._teacher_return
            )
        return obs, reward, terminated, truncated, info


CURRICULA = ("return", "steps")  # JumpStart's: JSRL's return threshold, or a schedule in steps


def default_jsrl_horizon(time_limit: int) -> int:
    """JumpStart's roll-in at the start of its curriculum when none is given: half the episode."""
    return max(time_limit // 2, 1)


def phase_shares(phase_steps: int, num_envs: int) -> list[int]:
    """How ``num_envs`` sub-envs split a phase of ``phase_steps`` steps between them: equal
    shares, the first ``phase_steps % num_envs`` one step more, so that together they take
    exactly ``phase_steps``.

    >>> phase_shares(10, 4)
    [3, 3, 2, 2]
    """
    check_count("num_envs", num_envs, 1)
    check_count("phase_steps", phase_steps, 0)
    return [
        phase_steps // num_envs + (1 if i < phase_steps % num_envs else 0) for i in range(num_envs)
    ]


def make_vector_env(
    make_env: Callable[[], gym.Env] | str,
    num_envs: int,
    dataset: SnapshotDataset | None,
    *,
    vectorization: str = "sync",
    vectorization_mode: str | None = None,
    autoreset_mode: str | gym.vector.AutoresetMode = gym.vector.AutoresetMode.NEXT_STEP,
    phase_steps: int = 100_000,
    seed: int | None = None,
    **wrapper_kwargs: Any,
) -> gym.vector.VectorEnv:
    """A vector env of ``num_envs`` sub-envs, each inside its own :class:`SnapshotReset`.

    The phase is counted over all sub-envs together: sub-env ``i`` gets ``phase_steps //
    num_envs`` steps of it (the first ``phase_steps % num_envs`` sub-envs one more), so the
    sub-envs take exactly ``phase_steps`` steps in the phase between them. Each stops when its
    own share is used up. (A NEXT_STEP autoreset step only resets, so it takes no env step and
    is not counted.) Sub-env ``i`` samples with seed ``seed + i`` (or fresh entropy).

    Args:
        make_env: an env id, or a function that builds the (unwrapped by SnapshotReset) env.
        vectorization: ``"sync"`` (SyncVectorEnv) or ``"async"`` (AsyncVectorEnv);
            ``vectorization_mode`` is the same, by the name ``gym.make_vec`` gives it.
        wrapper_kwargs: ``clusters``, ``truncate``, ``fresh_time_limit``,
            ``plain_reset_prob``, ``stall_window``, as for :class:`SnapshotReset` (a mixing
            schedule runs over each sub-env's own share of the phase; each sub-env watches its
            own plain episodes for stalls).
    """
    if vectorization_mode is not None:  # Gymnasium's own name for it (gym.make_vec)
        vectorization = str(getattr(vectorization_mode, "value", vectorization_mode))
    if vectorization not in ("sync", "async"):
        raise ValueError(f"vectorization must be 'sync' or 'async', got {vectorization!r}")
    build = (lambda: gym.make(make_env)) if isinstance(make_env, str) else make_env

    shares = phase_shares(phase_steps, num_envs)

    def sub_env(i: int) -> Callable[[], gym.Env]:
        sub_seed = None if seed is None else seed + i
        return lambda: SnapshotReset(
            build(), dataset, phase_steps=shares[i], seed=sub_seed, **wrapper_kwargs
        )

    vector_cls = gym.vector.SyncVectorEnv if vectorization == "sync" else gym.vector.AsyncVectorEnv
    return vector_cls([sub_env(i) for i in range(num_envs)], autoreset_mode=autoreset_mode)
