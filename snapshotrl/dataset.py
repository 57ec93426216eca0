"""Snapshot datasets: many snapshots of one env, with the teacher's values, in one file.

>>> import gymnasium as gym, numpy as np, snapshotrl
>>> env = gym.make("Pendulum-v1")
>>> ds = snapshotrl.collect(env, lambda obs: np.zeros(1), episodes=2, every=50,
...                         value_fn=lambda obs: float(obs[0]))
>>> len(ds), ds.values.shape, ds.observations.shape
(8, (8,), (8, 3))
>>> ds.save("/tmp/pendulum_doctest.npz")
>>> len(snapshotrl.SnapshotDataset.load("/tmp/pendulum_doctest.npz"))
8

The file is a compressed ``.npz`` of plain numeric arrays and one JSON string; it is read with
``allow_pickle=False``, so loading a file never runs code from it.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Callable, Iterator
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from . import __version__
from ._rng import RNG_WORDS
from .checks import check_count
from .errors import DatasetFileError, SnapshotError
from .snapshot import EnvFingerprint, Snapshot, capture, check_restorable, fingerprint, restore

__all__ = ["SnapshotDataset", "check_output_path", "collect"]

FORMAT = "snapshotrl.SnapshotDataset"
FORMAT_VERSION = 1

# name -> (dtype, trailing shape or None when it comes from the fingerprint); one row per snapshot
_PER_SNAPSHOT = {
    "states": np.float64,
    "derived": np.float64,
    "observations": None,  # the env's observation dtype
    "elapsed_steps": np.int64,
    "rng_states": np.uint64,
    "stats_returns": np.float64,
    "stats_lengths": np.int64,
    "episode_index": np.int64,
    "step_index": np.int64,
    "return_so_far": np.float64,
}
_PER_EPISODE = {
    "episode_returns": np.float64,
    "episode_lengths": np.int64,
    "episode_terminated": bool,
}


def _versions() -> dict[str, str]:
    versions = {
        "snapshotrl": __version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    mujoco = sys.modules.get("mujoco")
    if mujoco is not None:
        versions["mujoco"] = mujoco.__version__
    return versions


class SnapshotDataset:
    """Snapshots of one env as stacked arrays, with where each came from and its teacher value.

    ``ds[i]`` is a :class:`~snapshotrl.Snapshot` (views, no copies); ``ds.values`` the teacher
    values (``None`` if none were given), ``ds.observations`` the observations, and
    ``ds.episode_index`` / ``ds.step_index`` / ``ds.return_so_far`` where in the teacher's
    episodes each snapshot was taken. ``ds.metadata`` holds the env id and kwargs, versions,
    the state signature and how the data was collected.
    """

    def __init__(
        self,
        fingerprint: EnvFingerprint,
        arrays: dict[str, np.ndarray],
        values: np.ndarray | None,
        metadata: dict[str, Any],
    ) -> None:
        self.fingerprint = fingerprint
        self._arrays = arrays
        for array in arrays.values():
            array.flags.writeable = False  # snapshots are views of these rows
        if values is not None:
            values.flags.writeable = False
        self.values = values
        self.metadata = metadata

    # -- reading -------------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self._arrays["states"])

    def __getitem__(self, index: int) -> Snapshot:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"dataset indices are ints, got {type(index).__name__}")
        n = len(self)
        if not -n <= index < n:
            raise IndexError(f"snapshot index {index} out of range for {n} snapshots")
        a = self._arrays
        return Snapshot(
            fingerprint=self.fingerprint,
            state=a["states"][index],
            derived=a["derived"][index],
            observation=a["observations"][index],
            elapsed_steps=int(a["elapsed_steps"][index]),
            rng_state=a["rng_states"][index].tobytes(),
            episode_return=float(a["stats_returns"][index]),
            episode_length=int(a["stats_lengths"][index]),
        )

    def __iter__(self) -> Iterator[Snapshot]:
        return (self[i] for i in range(len(self)))

    def __repr__(self) -> str:
        return (
            f"SnapshotDataset({self.env_id}, {len(self)} snapshots from "
            f"{len(self.episode_returns)} episodes, values={'yes' if self.values is not None else 'no'})"
        )

    @property
    def env_id(self) -> str:
        return self.fingerprint.env_id

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return json.loads(self.fingerprint.env_kwargs)

    @property
    def observations(self) -> np.ndarray:
        return self._arrays["observations"]

    @property
    def episode_index(self) -> np.ndarray:
        return self._arrays["episode_index"]

    @property
    def step_index(self) -> np.ndarray:
        return self._arrays["step_index"]

    @property
    def return_so_far(self) -> np.ndarray:
        return self._arrays["return_so_far"]

    @property
    def episode_returns(self) -> np.ndarray:
        """The full return of each collected episode (the teacher's score)."""
        return self._arrays["episode_returns"]

    @property
    def episode_lengths(self) -> np.ndarray:
        return self._arrays["episode_lengths"]

    @property
    def episode_terminated(self) -> np.ndarray:
        return self._arrays["episode_terminated"]

    @property
    def nbytes(self) -> int:
        """Bytes of array data in memory."""
        values = 0 if self.values is None else self.values.nbytes
        return sum(a.nbytes for a in self._arrays.values()) + values

    # -- using ---------------------------------------------------------------------------

    def check_compatible(self, env: gym.Env) -> None:
        """Raise :class:`~snapshotrl.SnapshotMismatchError` unless ``env`` can take these snapshots."""
        check_restorable(env, self.fingerprint)

    def restore(self, env: gym.Env, index: int, **kwargs: Any) -> tuple[Any, dict]:
        """``snapshotrl.restore(env, self[index])``."""
        return restore(env, self[index], **kwargs)

    # -- files ---------------------------------------------------------------------------

    def save(self, path: str | os.PathLike) -> None:
        """Write the dataset to ``path`` (a compressed ``.npz``; the name is kept as given).

        The file is written to a temporary name first and moved into place, so a crash never
        leaves a half-written dataset behind.
        """
        path = Path(path)
        check_output_path(path)
        _validated(
            dict(self._arrays), self.fingerprint, self.values
        )  # never write what load refuses
        header = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "fingerprint": self.fingerprint.to_dict(),
            "metadata": self.metadata,
        }
        arrays = dict(self._arrays)
        if self.values is not None:
            arrays["values"] = self.values
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, header=np.array(json.dumps(header)), **arrays)
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes it 0600; honour the umask like open()
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path: str | os.PathLike) -> SnapshotDataset:
        """Read a dataset written by :meth:`save`. No code in the file is ever run.

        Raises:
            FileNotFoundError: no such file.
            DatasetFileError: the file is truncated, corrupted, or not a snapshotrl dataset.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no snapshot dataset at {path}")
        try:
            with np.load(path, allow_pickle=False) as archive:
                contents = {name: archive[name] for name in archive.files}
        except Exception as error:  # zipfile, zlib, numpy format errors: all mean "bad file"
            raise DatasetFileError(
                f"{path} is not a readable snapshot dataset ({type(error).__name__}: {error}); "
                "it may be truncated or corrupted"
            ) from None
        try:
            return cls._from_contents(contents)
        except DatasetFileError as error:
            raise DatasetFileError(f"{path}: {error}") from None

    @classmethod
    def _from_contents(cls, contents: dict[str, np.ndarray]) -> SnapshotDataset:
        if "header" not in contents:
            raise DatasetFileError("not a snapshotrl dataset (it has no 'header' entry)")
        try:
            header = json.loads(str(contents.pop("header")))
            if header.get("format") != FORMAT:
                raise DatasetFileError(
                    f"not a snapshotrl dataset (format {header.get('format')!r})"
                )
            if header.get("format_version", 0) > FORMAT_VERSION:
                raise DatasetFileError(
                    f"written in dataset format {header['format_version']} by a newer snapshotrl "
                    f"(this one, {__version__}, reads format {FORMAT_VERSION}); upgrade snapshotrl"
                )
            fingerprint = EnvFingerprint.from_dict(header["fingerprint"])
            metadata = header["metadata"]
            if not isinstance(metadata, dict):
                raise TypeError("metadata is not a JSON object")
        except DatasetFileError:
            raise
        except (ValueError, KeyError, TypeError, AttributeError, RecursionError) as error:
            raise DatasetFileError(
                f"its header is damaged ({type(error).__name__}: {error})"
            ) from None
        values = contents.pop("values", None)
        arrays = _validated(contents, fingerprint, values)
        return cls(fingerprint, arrays, values, metadata)


MUJOCO_MAX_VALUE = 1e10  # mjMAXVAL: MuJoCo warns and resets a state beyond it


def check_output_path(path: str | os.PathLike) -> None:
    """Refuse, before any work, a dataset path that cannot be written: a directory, or in a
    folder that does not exist or cannot be written to."""
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(
            f"{path} is a directory: give the dataset file to write, e.g. {path / 'snapshots.npz'}"
        )
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"cannot write {path}: no folder {folder}")
    if not os.access(folder, os.W_OK):
        raise PermissionError(f"cannot write {path}: the folder {folder} is not writable")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _validated(
    contents: dict[str, np.ndarray], fp: EnvFingerprint, values: np.ndarray | None
) -> dict[str, np.ndarray]:
    """Check every array's presence, dtype and shape, so a bad file fails here, clearly."""
    missing = [name for name in [*_PER_SNAPSHOT, *_PER_EPISODE] if name not in contents]
    if missing:
        raise DatasetFileError(f"entries missing: {', '.join(missing)}")
    n = len(contents["states"]) if contents["states"].ndim else -1
    n_episodes = len(contents["episode_returns"]) if contents["episode_returns"].ndim else -1
    trailing = {
        "states": (fp.state_size,) if fp.state_size is not None else None,
        "derived": (fp.derived_size,),
        "observations": fp.observation_shape,
        "rng_states": (RNG_WORDS,),
    }
    expected_dtype = dict(_PER_SNAPSHOT, observations=np.dtype(fp.observation_dtype))
    arrays = {}
    for name, dtype in [*expected_dtype.items(), *_PER_EPISODE.items()]:
        array = contents[name]
        rows = n if name in _PER_SNAPSHOT else n_episodes
        shape = trailing.get(name, ())
        if array.dtype != np.dtype(dtype):
            raise DatasetFileError(f"'{name}' has dtype {array.dtype}, expected {np.dtype(dtype)}")
        if (
            array.ndim == 0
            or len(array) != rows
            or (shape is not None and array.shape[1:] != shape)
        ):
            want = (
                f"({rows}, {', '.join(map(str, shape))})" if shape is not None else f"({rows}, ...)"
            )
            raise DatasetFileError(f"'{name}' has shape {array.shape}, expected {want}")
        arrays[name] = array
    if n == 0:
        raise DatasetFileError("it holds no snapshots")
    if fp.state_size is None and arrays["states"].ndim != 2:
        raise DatasetFileError(f"'states' has shape {arrays['states'].shape}, expected 2-D")
    if values is not None and (values.dtype != np.float64 or values.shape != (n,)):
        raise DatasetFileError(
            f"'values' has shape {values.shape} {values.dtype}, expected ({n},) float64"
        )
    finite = [
        "states",
        "derived",
        "return_so_far",
        "episode_returns",
    ]  # stats_returns: NaN = no stats
    if arrays["observations"].dtype.kind == "f":
        finite.append("observations")
    for name in finite:
        if not np.isfinite(arrays[name]).all():
            raise DatasetFileError(f"'{name}' holds NaN or infinite numbers")
    if values is not None and not np.isfinite(values).all():
        raise DatasetFileError("'values' holds NaN or infinite numbers")
    if np.isinf(arrays["stats_returns"]).any():
        raise DatasetFileError("'stats_returns' holds infinite numbers")
    if fp.simulator == "mujoco" and np.abs(arrays["states"]).max(initial=0.0) > MUJOCO_MAX_VALUE:
        # MuJoCo itself calls a simulation with such numbers unstable (and resets it).
        raise DatasetFileError(
            f"'states' holds numbers beyond {MUJOCO_MAX_VALUE:g}: an unstable simulation"
        )
    for name in ("step_index", "episode_lengths"):  # stats_lengths: -1 = no stats
        if arrays[name].min(initial=0) < 0:
            raise DatasetFileError(f"'{name}' holds negative counts")
    limit, elapsed = fp.max_episode_steps, arrays["elapsed_steps"]
    if limit is None and (elapsed != -1).any():  # -1: no TimeLimit to count steps
        raise DatasetFileError("'elapsed_steps' holds counts, but the env has no time limit")
    if limit is not None and elapsed.min(initial=0) < 0:
        raise DatasetFileError("'elapsed_steps' holds negative counts")
    if limit is not None and elapsed.max(initial=0) >= limit:
        raise DatasetFileError(
            f"'elapsed_steps' reaches the time limit ({limit}): no step could follow"
        )
    episodes = arrays["episode_index"]
    if n and (episodes.min() < 0 or episodes.max() >= n_episodes):
        raise DatasetFileError("'episode_index' refers to episodes the file does not have")
    return arrays


# --------------------------------------------------------------------------------------
# Collecting.


def _name_of(fn: Any) -> str | None:
    if fn is None:
        return None
    return getattr(fn, "__qualname__", None) or type(fn).__qualname__


def _all_finite(array: np.ndarray) -> bool:
    return array.dtype.kind not in "fc" or bool(np.isfinite(array).all())


def collect(
    env: gym.Env | str,
    policy: Callable[[Any], Any],
    *,
    episodes: int = 10,
    every: int = 10,
    value_fn: Callable[[Any], float] | None = None,
    seed: int = 0,
    progress: bool = False,
) -> SnapshotDataset:
    """Roll ``policy`` out and keep a snapshot of the env every ``every`` steps.

    Each episode contributes the states at steps 0, ``every``, ``2 * every``, ... that the
    episode continues from (a state in which it terminated or was truncated is not kept: a
    student could not step from it). ``value_fn(obs)`` gives the teacher's value of each kept
    state. The first episode starts from ``env.reset(seed=seed)``, the next ones from plain
    resets, and ``env.action_space`` is seeded with ``seed`` too, so a random policy that
    samples from it is reproducible.

    Args:
        env: an env (e.g. ``gym.make("Hopper-v4")``) or an env id.
        policy: ``policy(obs) -> action``.
        episodes: number of episodes to roll out.
        every: keep a snapshot every this many steps.
        value_fn: ``value_fn(obs) -> float``, the teacher's value; must be finite.
        seed: seed of the first reset and of the action space.
        progress: show a progress bar (needs ``tqdm``).

    Raises:
        ValueError: ``episodes`` or ``every`` is not a positive integer, or ``value_fn``, the
            observation or the simulator state is NaN or infinite.
    """
    episodes = check_count("episodes", episodes, 1)
    every = check_count("every", every, 1)
    if isinstance(env, str):
        with gym.make(env) as made:
            return collect(
                made,
                policy,
                episodes=episodes,
                every=every,
                value_fn=value_fn,
                seed=seed,
                progress=progress,
            )
    fp = fingerprint(env)  # fails now, not after the first episode
    if fp.observation_dtype == "object":
        raise SnapshotError(f"{fp.env_id}: datasets need array observations (a Box space)")
    snapshots: list[Snapshot] = []
    rows: dict[str, list] = {"episode_index": [], "step_index": [], "return_so_far": []}
    values: list[float] = []
    totals: dict[str, list] = {name: [] for name in _PER_EPISODE}
    env.action_space.seed(seed)
    bar = _progress_bar(episodes, fp.env_id) if progress else None
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None)
        step, episode_return = 0, 0.0
        while True:
            if step % every == 0:
                snap = capture(env, observation=obs)
                where = f"episode {episode}, step {step}"
                if not (
                    _all_finite(snap.observation)
                    and np.isfinite(snap.state).all()
                    and np.isfinite(snap.derived).all()
                ):
                    raise ValueError(
                        f"{where}: the observation or simulator state is NaN or "
                        "infinite (the simulation became unstable)"
                    )
                if value_fn is not None:
                    value = float(value_fn(obs))
                    if not math.isfinite(value):
                        raise ValueError(
                            f"{where}: value_fn returned {value}; teacher values must be finite"
                        )
                    values.append(value)
                snapshots.append(snap)
                rows["episode_index"].append(episode)
                rows["step_index"].append(step)
                rows["return_so_far"].append(episode_return)
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            if not math.isfinite(float(reward)):
                raise ValueError(
                    f"episode {episode}, step {step}: the env returned the reward "
                    f"{reward}; returns must be finite"
                )
            episode_return += float(reward)
            step += 1
            if terminated or truncated:
                break
        totals["episode_returns"].append(episode_return)
        totals["episode_lengths"].append(step)
        totals["episode_terminated"].append(bool(terminated))
        if bar is not None:
            bar.update(1)
            bar.set_postfix(snapshots=len(snapshots), last_return=f"{episode_return:.1f}")
    if bar is not None:
        bar.close()

    arrays = {
        "states": np.stack([s.state for s in snapshots]),
        "derived": np.stack([s.derived for s in snapshots]),
        "observations": np.stack([s.observation for s in snapshots]).astype(
            np.dtype(fp.observation_dtype), copy=False
        ),
        "elapsed_steps": np.array([s.elapsed_steps for s in snapshots], dtype=np.int64),
        "rng_states": np.frombuffer(
            b"".join(s.rng_state for s in snapshots), dtype=np.uint64
        ).reshape(len(snapshots), RNG_WORDS),
        "stats_returns": np.array([s.episode_return for s in snapshots], dtype=np.float64),
        "stats_lengths": np.array([s.episode_length for s in snapshots], dtype=np.int64),
    }
    for name, column in [*rows.items(), *totals.items()]:
        arrays[name] = np.array(column, dtype=_PER_SNAPSHOT.get(name) or _PER_EPISODE[name])
    metadata = {
        "env_id": fp.env_id,
        "env_kwargs": json.loads(fp.env_kwargs),
        "state_signature": fp.state_layout,
        "versions": _versions(),
        "collection": {
            "policy": _name_of(policy),
            "value_fn": _name_of(value_fn),
            "episodes": episodes,
            "every": every,
            "seed": seed,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        },
    }
    value_array = np.array(values, dtype=np.float64) if value_fn is not None else None
    return SnapshotDataset(fp, arrays, value_array, metadata)


def _progress_bar(total: int, label: str):
    """A bar on a terminal; off one (a log file, a pipe), a plain line per tenth of the episodes
    rather than a stream of carriage returns."""
    if not sys.stderr.isatty():
        return _Lines(total, f"collect {label}")
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=f"collect {label}", unit="episode")


class _Lines:
    """What collect needs of a progress bar, as a line now and then."""

    def __init__(self, total: int, label: str) -> None:
        self.total, self.label, self.done, self.postfix = total, label, 0, ""
        self.every = max(total // 10, 1)

    def update(self, n: int) -> None:
        self.done += n

    def set_postfix(self, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())
        if self.done % self.every == 0 or self.done == self.total:
            print(
                f"{self.label}: {self.done}/{self.total} episodes, {self.postfix}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        pass
