"""A sweep: a grid of ``snapshotrl train`` runs over env x algo x method x seed (x K, T, phase
length, teacher, any setting), executed on Ray. Declared in a small TOML file (a list makes a
setting an axis; ``[[grid]]`` tables make one sweep of several grids) or on the command line::

    # sweeps/reproduction.toml
    out = "results/reproduction"
    env = ["Hopper-v4", "Walker2d-v4", "HalfCheetah-v4"]
    method = ["baseline", "s3rl"]
    seed = [1, 2, 3]
    total_timesteps = 300_000

Each cell is one ``snapshotrl train`` run (one torch thread) in
``out/<env>__<algo>__<method>__seed<seed>[__<tag>]``, the tag naming every setting the method
uses that is off its default (:func:`variant_tag`). Finished runs are skipped, killed ones
resume, a failing one is reported without stopping the others, and one that cannot start is
refused before Ray starts: running a sweep again is always safe. The whole story:
docs/experiments.md.
"""

from __future__ import annotations

import contextlib
import difflib
import itertools
import json
import math
import os
import re
import statistics
import sys
import time
import traceback
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from . import builtin
from .algos import config as algo_config
from .algos.config import ALGORITHMS, METHOD, check_settings, config_type
from .errors import MissingDependencyError
from .runs import (
    CONFIG,
    SOURCE_FILE_KEYS,
    RunDir,
    conflicting_settings,
    cpu_model,
    cpu_name,
    run_name,
)
from .wrappers import METHODS, default_jsrl_horizon, method_settings

__all__ = ["Cell", "load_sweep", "grid", "preflight", "run_sweep"]

# Sweep keys that are not run settings (what a run learns from), and the short names some run
# settings have. What kind each run setting is (and so whether it makes a tag) is said once, on
# the config dataclasses (algos/config.py).
SWEEP_KEYS = ("out", "teacher", "snapshots")
ALIASES = {"env": "env_id"}
# The method settings, and the sources that, like them, only some methods use.
METHOD_PARAMETERS = set().union(
    *(algo_config.names_of_kind(config_type(algo), METHOD) for algo in ALGORITHMS)
) | {"teacher", "snapshots"}


RUN_DEFAULTS = algo_config.defaults(algo_config.RunConfig)


def _uses(method: str, chosen: dict[str, Any] | None = None, algo: str | None = None) -> set[str]:
    """The method settings ``method`` reads (the others would change nothing), given the
    ``chosen`` settings (jsrl's tolerance is read by its return curriculum only) and the
    algorithm (PPO, on-policy, never takes jsrl's teacher samples)."""
    settings = method_settings(method)
    if settings is None:
        return set()
    if settings.get("jump_start"):
        used = {"phase_steps", "phase_normalisation", "jsrl_horizon", "jsrl_stages"}
        used |= {"jsrl_curriculum", "teacher"}
        if algo is None or algo in algo_config.TEACHER_SAMPLES:
            used.add("jsrl_teacher_samples")
        if (chosen or {}).get("jsrl_curriculum", RUN_DEFAULTS["jsrl_curriculum"]) == "return":
            used.add("jsrl_tolerance")
        return used
    used = {"phase_steps", "phase_normalisation"}  # every method but the baseline has a phase
    if settings["snapshots"]:
        used |= {"teacher", "snapshots"}
    if settings["clusters"] is not None:
        used.add("clusters")
    if settings["truncate"] is not None:
        used.add("truncate")
    if "plain_reset_prob" in settings:
        used |= {"mix_from", "mix_to"}
    if "stall_window" in settings:
        used.add("stall_window")
    return used


def _unused(algo: str, settings: dict[str, Any]) -> set[str]:
    """The method settings and sources that the method of ``settings`` does not read."""
    method = settings.get("method", defaults_of(algo)["method"])
    return METHOD_PARAMETERS - _uses(method, settings, algo)


def ignored_settings(algo: str, settings: dict[str, Any]) -> list[str]:
    """The method settings in ``settings`` that its method does not read, off their defaults
    (``clusters`` of a baseline, ``phase_normalisation`` of a PPO baseline): they change
    nothing, so a run is made with their defaults and lands in the same directory as the run
    without them.

    >>> ignored_settings("td3", {"method": "baseline", "clusters": 3, "truncate": 100})
    ['clusters']
    >>> ignored_settings("ppo", {"method": "baseline", "phase_normalisation": "frozen"})
    ['phase_normalisation']
    """
    defaults = defaults_of(algo)
    unused = _unused(algo, settings) & set(settings) & set(defaults)
    return sorted(k for k in unused if settings[k] != defaults[k])


def default_horizon_as_default(settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` with jsrl's default roll-in, if spelt out (``jsrl_horizon`` = half the
    env's time limit), given as the default 0: the same run, recorded the same way.

    >>> default_horizon_as_default({"env_id": "Hopper-v4", "jsrl_horizon": 500})["jsrl_horizon"]
    0
    """
    horizon = settings.get("jsrl_horizon")
    if horizon and horizon == _default_horizon(settings["env_id"], settings.get("env_kwargs")):
        return {**settings, "jsrl_horizon": 0}
    return settings


@dataclass(frozen=True)
class Cell:
    """One run of a sweep."""

    algo: str
    settings: dict[str, Any]  # the algorithm config's fields (env_id, method, seed, ...)
    teacher: str | None = "builtin"
    snapshots: str | None = None
    tag: str = ""

    @property
    def name(self) -> str:
        s = self.settings
        return run_name(s["env_id"], self.algo, s["method"], s["seed"], self.tag)

    def key(self) -> str:
        """The run's identity: its whole config (a setting left out is its default)."""
        settings = {**defaults_of(self.algo), **self.settings}
        # builtin:<its own algorithm> is the cell plain builtin is (one directory, one run)
        teacher = builtin.BUILTIN if _default_teacher(self.teacher, self.algo) else self.teacher
        return json.dumps(
            [self.algo, settings, teacher, self.snapshots], sort_keys=True, default=str
        )


def load_sweep(path: str | os.PathLike) -> dict[str, Any]:
    """The settings of a sweep file (TOML), with a clear error for a file that is not one."""
    try:
        with open(path, "rb") as f:
            spec = tomllib.load(f)
    except FileNotFoundError:
        raise FileNotFoundError(f"no sweep file at {path}") from None
    except OSError as error:
        raise ValueError(f"cannot read the sweep file {path}: {error.strerror}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path} is not valid TOML: {error}") from None
    return spec


def _as_list(value: Any) -> list[Any]:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _slug(value: Any) -> str:
    """A setting's value as a piece of a directory name; a teacher file by its name (and its
    folder's, for the usual model.pt / best_model.pt)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return str(value)  # with its sign: learning_rate-1 is not learning_rate1
    text = str(value)
    if isinstance(value, str) and (
        "/" in value or value.endswith((".pt", ".zip", ".cleanrl_model", ".npz"))
    ):
        path = Path(value.removeprefix("hf://"))
        text = (
            f"{path.parent.name}-{path.stem}"
            if path.stem in GENERIC_STEMS and path.parent.name
            else path.stem
        )
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-") or "x"


GENERIC_STEMS = {"model", "best_model", "teacher", "checkpoint", "snapshots"}


def defaults_of(algo: str) -> dict[str, Any]:
    """The default settings of an algorithm's config."""
    return algo_config.defaults(config_type(algo))


def _tag_part(name: str, value: Any) -> str:
    """One setting in a variant tag: ``K3``, ``curriculum-steps``; a switch by its name, or
    ``no-`` and its name when off (``no-teacher-samples``)."""
    if isinstance(value, bool):
        return name if value else f"no-{name}"
    return f"{name}{_slug(value)}"


def variant_tag(
    algo: str, settings: dict[str, Any], teacher: str | None = None, snapshots: str | None = None
) -> str:
    """What makes a run a variant of its method: every setting the method uses that differs from
    the algorithm's default (``K3``, ``T50``, ``learning_rate0.001``), and a teacher other than
    the built-in one. The sweep names directories with it; the report groups runs by it.

    >>> variant_tag("td3", {"method": "s3rl", "clusters": 3, "learning_rate": 3e-4, "seed": 4})
    'K3'
    >>> variant_tag("td3", {"method": "baseline", "clusters": 3}, teacher="runs/weak/model.pt")
    ''
    """
    config = config_type(algo)
    defaults = algo_config.defaults(config)
    tagged = algo_config.names_of_kind(config, METHOD, algo_config.HYPER)
    if "env_id" in settings:  # the default roll-in spelt out (--jsrl-horizon 500) is no variant
        settings = default_horizon_as_default(settings)
    unused = _unused(algo, settings)
    parts = [
        _tag_part(algo_config.tag_name(config, k), v)
        for k, v in sorted(settings.items())
        if k in tagged and k not in unused and v != defaults[k]
    ]
    if "teacher" not in unused and not _default_teacher(teacher, algo):
        parts.append(f"teacher-{_slug(teacher)}")
    if "snapshots" not in unused and snapshots is not None:
        parts.append(f"snapshots-{_slug(snapshots)}")
    return "__".join(parts)


def tag_parts(tag: str) -> list[str]:
    """The settings a variant tag names, one part each (:func:`variant_tag` joins them with
    ``__``): ``tag_parts("K3__T50") == ["K3", "T50"]``."""
    return [part for part in tag.split("__") if part]


def _default_teacher(teacher: str | None, algo: str) -> bool:
    """Whether ``teacher`` is no teacher, plain ``builtin``, or ``builtin:<algo>``, the student's
    own algorithm's: one a tag leaves out. The rule does not look at which teachers are
    shipped, so a name never changes when one more is (a PPO student that ``builtin`` gave
    TD3's teacher, before PPO had one, is told apart by the sweep's and the report's checks of
    what the run recorded, not by its name)."""
    return teacher is None or teacher in (builtin.BUILTIN, f"{builtin.BUILTIN}:{algo}")


def grid(spec: dict[str, Any]) -> list[Cell]:
    """The cells of a sweep spec, in a stable order, each once.

    >>> cells = grid({"env": "Hopper-v4", "method": ["baseline", "s3rl"], "seed": [1, 2], "clusters": [3, 6]})
    >>> [c.name for c in cells]  # doctest: +NORMALIZE_WHITESPACE
    ['Hopper-v4__td3__baseline__seed1', 'Hopper-v4__td3__s3rl__seed1__K3', 'Hopper-v4__td3__s3rl__seed1',
     'Hopper-v4__td3__baseline__seed2', 'Hopper-v4__td3__s3rl__seed2__K3', 'Hopper-v4__td3__s3rl__seed2']
    """
    if "grid" in spec:
        return _union_of_grids(spec)
    spec = {ALIASES.get(k, k): v for k, v in spec.items() if k != "out"}
    unknown_methods = [m for m in _as_list(spec.get("method", "s3rl")) if m not in METHODS]
    if unknown_methods:
        raise ValueError(
            f"unknown method {unknown_methods[0]!r}; choose among {', '.join(METHODS)}"
        )
    algos = _as_list(spec.pop("algo", "td3"))
    for algo in algos:
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {algo!r}; choose among {', '.join(ALGORITHMS)}")
    if "env_id" not in spec:
        near = [k for k in spec if difflib.get_close_matches(k, ["env", "env_id"], n=1)]
        raise ValueError(
            "a sweep needs env = [...] (env ids)"
            + (f"; {near[0]!r} is not a setting" if near else "")
        )
    fine_tuning = sorted({"init_from", "init_buffer"} & set(spec))
    if fine_tuning:  # a run of them is a teacher's part, named and reported as none of a sweep's
        raise ValueError(
            f"{fine_tuning[0]}: a sweep runs students from scratch; go on from a model with "
            "`snapshotrl teacher train --init-from MODEL --init-buffer SAMPLE`"
        )
    spec.setdefault("method", "s3rl")
    spec.setdefault("seed", 1)
    teacher_given = "teacher" in spec
    spec.setdefault("teacher", "builtin")
    # A list makes an axis; env_kwargs is a table (dict), or a list of them.
    axes = {k: _as_list(v) for k, v in spec.items()}
    for key, values in axes.items():
        if not values:
            raise ValueError(f"{key} = [] leaves the sweep empty")
    # env outermost, then seed, then method: the first runs to finish are whole comparisons
    # (baseline and method on the same seed), so a sweep stopped half-way is still useful.
    order = ["env_id", "seed", "method"] + sorted(set(axes) - {"env_id", "method", "seed"})

    cells: list[Cell] = []
    seen: set[str] = set()
    for algo in algos:
        config = config_type(algo)
        defaults = algo_config.defaults(config)
        unknown = sorted(set(axes) - set(defaults) - set(SWEEP_KEYS))
        if unknown:
            known = sorted(set(defaults) | set(SWEEP_KEYS) | set(ALIASES))
            close = difflib.get_close_matches(unknown[0], known, n=1)
            raise ValueError(
                f"{algo} has no setting {', '.join(unknown)}"
                + (f" (did you mean {close[0]}?)" if close else "")
                + f"; its settings (the fields of {config.__name__}): {', '.join(known)}"
            )
        for values in itertools.product(*(axes[k] for k in order)):
            chosen = dict(zip(order, values))
            unused = _unused(algo, chosen)
            teacher = None if "teacher" in unused else chosen.get("teacher")
            snapshots = None if "snapshots" in unused else chosen.get("snapshots")
            if snapshots is not None and not teacher_given:
                teacher = (
                    None  # the dataset is the teacher's part: an env need not have a built-in one
                )
            chosen.pop("teacher", None)
            chosen.pop("snapshots", None)
            for key in unused & set(chosen):  # what the method ignores cannot make another run
                chosen[key] = defaults[key]
            chosen.setdefault("threads", 1)  # one torch thread per run: Ray gives each run a core
            chosen.setdefault("progress", False)
            chosen = check_settings(config, algo, chosen)  # bad values fail here, not in each run
            chosen = default_horizon_as_default(chosen)  # the default run, done once
            # Settings off their defaults name the variant (so K=6 of a K sweep *is* the
            # default s3rl run, done once).
            cell = Cell(
                algo, chosen, teacher, snapshots, variant_tag(algo, chosen, teacher, snapshots)
            )
            if cell.key() not in seen:
                seen.add(cell.key())
                cells.append(cell)
    return _unique_names(cells)


def _default_horizon(env_id: str, env_kwargs: dict[str, Any] | None = None) -> int | None:
    """JumpStart's default roll-in on ``env_id``: half its time limit (None if it has none)."""
    import gymnasium as gym

    try:
        limit = _time_limit(env_id, env_kwargs)
    except gym.error.Error:  # an unknown env: preflight says so
        return None
    return default_jsrl_horizon(limit) if limit else None


def _time_limit(env_id: str, env_kwargs: dict[str, Any] | None) -> int | None:
    """The episode length the run's env will have: env_kwargs' max_episode_steps, or the spec's."""
    import gymnasium as gym

    return (env_kwargs or {}).get("max_episode_steps") or gym.spec(env_id).max_episode_steps


def _unique_names(cells: list[Cell]) -> list[Cell]:
    """``cells``, once no two of them would share a run directory."""
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"two cells of the sweep would share the directory {duplicate}")
    return cells


def _union_of_grids(spec: dict[str, Any]) -> list[Cell]:
    """``[[grid]]`` tables: one grid each, on top of the file's other settings, run as one sweep
    (each run once). A one-at-a-time sweep — K at the default T, then T at the default K —
    instead of the full product::

        method = "s3rl"
        [[grid]]
        clusters = [2, 4, 6, 10]
        [[grid]]
        truncate = [50, 100, 200]
    """
    base = {k: v for k, v in spec.items() if k != "grid"}
    parts = spec["grid"]
    if (
        not isinstance(parts, list)
        or not parts
        or not all(isinstance(part, dict) for part in parts)
    ):
        raise ValueError("grid must be a list of tables ([[grid]] in TOML), each a grid of its own")
    for part in parts:
        if "out" in part or "grid" in part:
            raise ValueError(
                "a [[grid]] table cannot set out or hold another grid: one sweep, one out"
            )
    cells: list[Cell] = []
    seen: set[str] = set()
    for part in parts:
        for cell in grid({**base, **part}):
            if cell.key() not in seen:
                seen.add(cell.key())
                cells.append(cell)
    # Env, then seed, across the grids too: a sweep stopped half-way has every variant on seed 1.
    envs = list(dict.fromkeys(c.settings["env_id"] for c in cells))
    cells.sort(key=lambda c: (envs.index(c.settings["env_id"]), c.settings["seed"]))
    return _unique_names(cells)


# --------------------------------------------------------------------------------------
# Running a sweep


def conflicts(cell: Cell, out: str | os.PathLike) -> list[str]:
    """The settings in which the run already in the cell's directory differs from the cell."""
    run = RunDir(Path(out) / cell.name)
    if not run.exists():
        return []
    previous = run.read_config()
    if previous is None:
        return ["config.json (unreadable)"]
    config = config_type(cell.algo)
    wanted = algo_config.record(config(**cell.settings), cell.algo)
    differ = conflicting_settings(previous, wanted, config)  # the rule a resume follows (runs.py)
    # What it learned from: directory names show only a teacher's file name, so two teachers
    # called model.pt in folders of the same name would otherwise pass for one.
    sources = run.read_sources() if run.sources.exists() else None
    if sources is not None:
        # A dataset, now or when the run started, stands in for the teacher (as in experiment.run).
        from_dataset = cell.snapshots is not None or sources.get("snapshots") is not None
        teacher_used = "teacher" in _uses(cell.settings["method"]) and not from_dataset
        if teacher_used and not _same_teacher(sources, cell):
            differ.append("teacher")
        if not _same_source(
            sources.get("snapshots"), cell.snapshots, sources.get(SOURCE_FILE_KEYS["snapshots"])
        ):
            differ.append("snapshots")
    return sorted(differ)


def _same_teacher(sources: dict[str, Any], cell: Cell) -> bool:
    """Whether the run of ``sources`` learned from the teacher ``cell`` asks for: built-in ones
    by what they are for the cell's algorithm and env (``builtin`` now means another teacher
    than it did when a run started once its algorithm has one of its own)."""
    recorded = builtin.recorded_teacher(sources)
    if (
        builtin.parse_builtin(recorded) is not None
        and builtin.parse_builtin(cell.teacher) is not None
    ):
        try:
            return recorded == builtin.resolve(cell.teacher, cell.settings["env_id"], cell.algo)
        except ValueError:  # no longer shipped
            return False
    return _same_source(recorded, cell.teacher, sources.get(SOURCE_FILE_KEYS["teacher"]))


def _same_source(
    recorded: str | None, requested: str | None, recorded_file: str | None = None
) -> bool:
    """The same teacher or dataset: the same text, or paths to the same file. ``recorded_file``
    is the absolute path the run resolved it to (sources.json), since a relative path means
    another file from another working directory."""
    if recorded == requested or recorded is None or requested is None:
        return recorded == requested
    try:
        return Path(recorded_file or recorded).resolve() == Path(requested).resolve()
    except (OSError, ValueError):
        return False


def status(cell: Cell, out: str | os.PathLike) -> str:
    """``done`` (finished, with the same total steps), ``started`` (killed or to be extended:
    it resumes from its checkpoint), ``new``, or ``conflict`` (its directory holds a run with
    other settings: refused, see :func:`conflicts`)."""
    run = RunDir(Path(out) / cell.name)
    if not run.exists():
        return "new"
    if conflicts(cell, out):
        return "conflict"
    total = (run.read_config() or {}).get("total_timesteps")
    if run.finished() and total == cell.settings.get(
        "total_timesteps", defaults_of(cell.algo)["total_timesteps"]
    ):
        return "done"
    return "started"


def _finished_here(
    out: str | os.PathLike, exclude: Iterable[str] = ()
) -> Iterator[tuple[tuple[str, str], RunDir, tuple[str, float, int]]]:
    """``((algorithm, env id), run, timing)`` of each finished run in ``out`` made on this
    processor, but those named in ``exclude`` (runs it cannot read, or resumed on another
    processor, left out): the history that estimates go by. This processor is its kind (name,
    family and model: :func:`~snapshotrl.runs.cpu_model`); for an algorithm and env with no run
    of this kind, the runs that recorded this name only, before the kind was recorded, stand in."""
    here, exclude = cpu_model(), set(exclude)
    same_kind: dict[tuple[str, str], list] = {}
    same_name: dict[tuple[str, str], list] = {}
    for config_path in sorted(Path(out).glob(f"*/{CONFIG}")):
        if config_path.parent.name in exclude:
            continue
        run = RunDir(config_path.parent)
        try:  # only an estimate: a run it cannot read is one it does without
            config, timing = run.read_config() or {}, run.timing()
        except (ValueError, KeyError, OSError):
            continue
        if timing is None or "algorithm" not in config:
            continue
        key = (config["algorithm"], config.get("env_id"))
        if timing[0] == here:
            same_kind.setdefault(key, []).append((key, run, timing))
        elif timing[0] == cpu_name(here) != here:
            same_name.setdefault(key, []).append((key, run, timing))
    for key in sorted({*same_kind, *same_name}, key=str):
        yield from same_kind.get(key) or same_name[key]


def seconds_per_step(
    out: str | os.PathLike, exclude: Iterable[str] = ()
) -> dict[tuple[str, str], list[float]]:
    """``(algorithm, env id)`` -> the seconds a step of each finished run in ``out`` made on
    this processor (:func:`_finished_here`)."""
    return _history(out, exclude)[0]


def _history(
    out: str | os.PathLike, exclude: Iterable[str] = ()
) -> tuple[dict[tuple[str, str], list[float]], set[tuple[str, str]]]:
    """:func:`seconds_per_step`, and the ``(algorithm, env id)`` pairs whose runs stand in for
    this processor's kind by its name alone."""
    here = cpu_model()
    per_step: dict[tuple[str, str], list[float]] = {}
    stand_ins: set[tuple[str, str]] = set()
    for key, _, (cpu, seconds, steps) in _finished_here(out, exclude):
        per_step.setdefault(key, []).append(seconds / steps)
        if cpu != here:
            stand_ins.add(key)
    return per_step, stand_ins


# A run tells how fast this machine goes today once it is this far through its steps (past its
# start-up and, for TD3 and SAC, most of the cheap random steps at the start).
PACE_AFTER = 0.2


def _wall_times(run: RunDir) -> list[tuple[int, float]]:
    """``(step, wall seconds)`` at each of the run's evaluations."""
    rows = run.read_evaluations()
    return [(int(r["step"]), float(r["wall_time"])) for r in rows if r.get("wall_time")]


def _wall_time_at(times: list[tuple[int, float]], step: int) -> float | None:
    """The wall time a run had at ``step``, between the evaluations around it; None past its end."""
    for (s0, t0), (s1, t1) in zip(times, times[1:]):
        if s0 <= step <= s1:
            return t1 if s1 == s0 else t0 + (t1 - t0) * (step - s0) / (s1 - s0)
    return None


def pace(out: str | os.PathLike, names: Iterable[str]) -> tuple[float, str] | None:
    """How much slower than its history this machine runs now, read off the runs ``names``
    (a sweep's own, under way or finished in it): for each at least :data:`PACE_AFTER` of the
    way through, its wall time to its last evaluation over the median wall time to the same step
    of the other finished runs of its algorithm and env on this processor. Returns the largest
    such ratio and the run it comes from, None where no run tells. A shared host can run at half
    the speed it ran at yesterday: a run started on yesterday's estimate is then cut off."""
    names = list(names)
    history: dict[tuple[str, str], list[list[tuple[int, float]]]] = {}
    for key, run, _ in _finished_here(out, exclude=names):
        with contextlib.suppress(ValueError, KeyError, OSError):
            history.setdefault(key, []).append(_wall_times(run))
    slowest = None
    for name in names:
        run = RunDir(Path(out) / name)
        try:
            config, times = run.read_config() or {}, _wall_times(run)
        except (ValueError, KeyError, OSError):
            continue
        key, total = (config.get("algorithm"), config.get("env_id")), config.get("total_timesteps")
        if not times or key not in history or not total or times[-1][0] < PACE_AFTER * total:
            continue
        step, seconds = times[-1]
        before = [t for h in history[key] if (t := _wall_time_at(h, step))]
        if not before or seconds <= 0:
            continue
        ratio = seconds / statistics.median(before)
        if slowest is None or ratio > slowest[0]:
            slowest = (ratio, name)
    return slowest


def seconds_left(
    cell: Cell, out: str | os.PathLike, per_step: dict[tuple[str, str], list[float]]
) -> float | None:
    """How long the cell's run would take from where it is (new: from step 0; killed: from its
    checkpoint, :func:`resumes_from`), at the median of ``per_step``'s runs of its algorithm and
    env (any method: a step's cost is the algorithm's update); None with none to go by."""
    times = per_step.get((cell.algo, cell.settings["env_id"]))
    if not times:
        return None
    length = cell.settings.get("total_timesteps", defaults_of(cell.algo)["total_timesteps"])
    done = resumes_from(RunDir(Path(out) / cell.name))
    return max(length - done, 0) * statistics.median(times)


def resumes_from(run: RunDir) -> int:
    """The step a killed run goes on from: its checkpoint's, 0 without one. TD3 and SAC save
    one at each multiple of ``checkpoint_every``, after that step's evaluation, so it is the
    last evaluation's step rounded down to one (PPO's come at the first rollout's end past
    each ``checkpoint_every`` steps: this is up to a rollout or so past it)."""
    if not run.checkpoint.exists():
        return 0
    every = (run.read_config() or {}).get("checkpoint_every") or 1
    return max(run.evaluated_returns(), default=0) // every * every


def time_estimate(
    cells: Iterable[Cell], out: str | os.PathLike
) -> tuple[list[float], int, list[str], list[str]]:
    """How long each cell still to run (new, or to resume) would take on this processor
    (:func:`seconds_left`). Returns those seconds, the finished runs that went into them, the
    ``algo env`` pairs with no such run to go by (their cells not counted), and those whose
    runs recorded only this processor's name, not its kind."""
    per_step, stand_ins = _history(out)
    times, used, missing = [], set(), []
    for cell in cells:
        if status(cell, out) not in ("new", "started"):
            continue
        key = (cell.algo, cell.settings["env_id"])
        seconds = seconds_left(cell, out, per_step)
        if seconds is None:
            missing.append(f"{cell.algo} {key[1]}")
            continue
        times.append(seconds)
        used.add(key)
    runs = sum(len(per_step[key]) for key in used)
    named_only = [f"{algo} {env}" for algo, env in sorted(used & stand_ins, key=str)]
    return times, runs, sorted(set(missing)), named_only


# --until starts a run only if its estimate times this fits: runs of one kind on one processor
# differ by a few percent, and a run still going at the deadline is stopped there, half done.
UNTIL_MARGIN = 1.1


def local_cores(cpus: int | None) -> int:
    """The cores a local Ray gets: ``cpus``, or all of this machine's."""
    return cpus or os.cpu_count() or 1


def start_ray(address: str | None = None, cpus: int | None = None) -> None:
    """Start Ray as a sweep runs on it: a local Ray with ``cpus`` cores (all by default), or a
    connection to the cluster at ``address``. :func:`run_sweep` starts it, and shuts it down
    after, unless Ray is running already; then its runs go on that Ray, which stays up."""
    import ray

    # Ray starts its workers at niceness 15: next to any other busy process (a training run
    # outside the sweep, a test suite) its runs then get almost no CPU. Runs are the whole
    # point of a sweep, so run them at the normal priority. (A cluster started elsewhere
    # keeps its own setting.)
    os.environ.setdefault("RAY_worker_niceness", "0")
    if address and cpus:
        raise ValueError("--cpus is for a local Ray; a cluster (--address) has its own cores")
    init = {"address": address} if address else {"num_cpus": local_cores(cpus)}
    ray.init(**init, include_dashboard=False, log_to_driver=False, logging_level="ERROR")


def parse_until(text: str, now: float | None = None) -> float:
    """The time ``--until`` names, in seconds since the epoch: ``+3h``, ``+90m`` or ``+2h30m``
    from now; ``HH:MM``, the next time the clock shows it; or a local date and time in ISO
    form, ``2026-12-20 18:00``.

    >>> from datetime import datetime
    >>> start = datetime(2026, 12, 20, 9, 30).timestamp()
    >>> parse_until("+2h30m", start) - start
    9000.0
    >>> datetime.fromtimestamp(parse_until("08:00", start))  # 08:00 has passed: tomorrow's
    datetime.datetime(2026, 12, 21, 8, 0)
    """
    now = time.time() if now is None else now
    text = text.strip()
    when = _read_time(text, now)
    if when is None:
        raise ValueError(
            f"--until {text!r}: give +3h, +90m or +2h30m from now, HH:MM, or 2026-12-20 18:00"
        )
    if when <= now:
        raise ValueError(f"--until {text!r}: that is already past ({clock_text(when, now)})")
    return when


def _read_time(text: str, now: float) -> float | None:
    from datetime import datetime, timedelta

    if relative := re.fullmatch(r"\+(?:(\d+)h)?(?:(\d+)m)?", text):
        if relative.group(1) or relative.group(2):
            return now + 3600 * int(relative.group(1) or 0) + 60 * int(relative.group(2) or 0)
    elif clock := re.fullmatch(r"(\d{1,2}):(\d{2})", text):
        hour, minute = int(clock.group(1)), int(clock.group(2))
        if hour < 24 and minute < 60:
            today = datetime.fromtimestamp(now).replace(
                hour=hour, minute=minute, second=0, microsecond=0
            )
            return (today if today.timestamp() > now else today + timedelta(days=1)).timestamp()
    else:
        with contextlib.suppress(ValueError):
            return datetime.fromisoformat(text).timestamp()
    return None


def too_late(
    seconds: float | None,
    cell: Cell,
    out: str | os.PathLike,
    start: float,
    until: float,
    slower: float = 1.0,
) -> str | None:
    """Why the cell's run, started at ``start`` and taking ``seconds`` (:func:`seconds_left`;
    None: unknown) times ``slower`` (today's :func:`pace`, at least 1), would not end by
    ``until``, :data:`UNTIL_MARGIN` included; None if it would, or if there is no estimate
    (such a run starts, and is stopped at ``until`` with a checkpoint if it is not through). The
    one rule of ``--until``, for the sweep and its dry run alike."""
    if seconds is None:  # nothing to go by: it starts, and the deadline stops it if need be
        if start < until:
            return None
        return f"no time left before {clock_text(until)}, and no finished run to estimate it from"
    if start + UNTIL_MARGIN * seconds * slower > until:
        at = f" at today's pace, {slower:.2f}x the history's" if slower > 1 else ""
        return (
            f"needs about {_duration(UNTIL_MARGIN * seconds * slower)} (its estimate + "
            f"{UNTIL_MARGIN - 1:.0%}{at}), {_duration(max(until - start, 0))} left before "
            + clock_text(until)
        )
    return None


def no_estimate(cell: Cell, out: str | os.PathLike, until: float) -> str:
    """What ``--until`` says of a run it starts with nothing to estimate its time from."""
    return (
        f"no finished {cell.algo} {cell.settings['env_id']} run on this processor in {out} to "
        f"estimate its time from: if it is not through by {clock_text(until)}, it stops there "
        "with a checkpoint"
    )


def plan_until(
    cells: Iterable[Cell],
    out: str | os.PathLike,
    slots: int,
    until: float,
    now: float | None = None,
) -> list[tuple[Cell, float | None, str | None]]:
    """What ``--until`` would do with the cells still to run, ``slots`` at a time in their
    order: each cell starts when a slot is free, if it would end in time (:func:`too_late`),
    and is left for a later sweep if not. One with no estimate starts, and nobody knows when it
    frees its slot: a cell that finds every slot so held waits (:data:`WAITS`; the sweep itself
    decides when a run ends). ``(cell, start, None)`` for one that starts (``(cell, start,
    note)`` if it has no estimate: :func:`no_estimate`), ``(cell, None, why)`` for one that
    does not."""
    per_step = seconds_per_step(out)
    free = [time.time() if now is None else now] * max(slots, 1)  # when each slot is next free
    held = [False] * len(free)  # by a run with no estimate, for as long as it runs
    plan: list[tuple[Cell, float | None, str | None]] = []
    for cell in cells:
        seconds = seconds_left(cell, out, per_step)
        slot = min(range(len(free)), key=lambda i: (held[i], free[i]))
        if held[slot]:
            plan.append((cell, None, WAITS))
            continue
        if why := too_late(seconds, cell, out, free[slot], until):
            plan.append((cell, None, why))
            continue
        plan.append(
            (cell, free[slot], None if seconds is not None else no_estimate(cell, out, until))
        )
        if seconds is None:
            held[slot] = True
        else:
            free[slot] += seconds
    return plan


# What the dry run says of a run behind runs with no estimate: the sweep starts it if a core
# frees in time, which nothing can tell before.
WAITS = "waits for a core that a run with nothing to estimate its time from holds"


def estimate_line(cells: Iterable[Cell], out: str | os.PathLike, cpus: int | None) -> str:
    """``time: about 19.3 h of one core, 9.6 h at 2 at a time (from 12 finished runs in
    results/reproduction on this processor)``; "" with nothing to say."""
    times, runs, missing, named_only = time_estimate(cells, out)
    line = ""
    if times:
        line = f"time: about {_duration(sum(times))} of one core"
        if cpus and cpus > 1:  # never less than its longest run
            at_once = min(cpus, len(times))
            wall = max(sum(times) / at_once, max(times))
            line += f", {_duration(wall)} at {at_once} at a time"
        line += f" (from {runs} finished run{'s' if runs != 1 else ''} in {out} on this processor)"
        if named_only:
            line += (
                f"; for {', '.join(named_only)} from runs that recorded only this processor's "
                f"name ({cpu_name(cpu_model())}), not its kind: their pace may not be this "
                "machine's"
            )
    if missing:
        line += (
            "; " if line else "time: "
        ) + "no finished run here on this processor to go by for "
        line += ", ".join(missing)
    return line


def _duration(seconds: float) -> str:
    """``19.3 h``, or ``25 min`` under an hour.

    >>> _duration(69_480), _duration(3590), _duration(1500), _duration(20)
    ('19.3 h', '1.0 h', '25 min', 'under a minute')
    """
    minutes = round(seconds / 60)
    if minutes >= 60:
        return f"{seconds / 3600:.1f} h"
    return f"{minutes} min" if minutes else "under a minute"


def _log(out: Path, outcome: dict[str, Any]) -> None:
    """One line of ``out/sweep_log.jsonl`` per outcome, as it comes in."""
    with (out / "sweep_log.jsonl").open("a") as f:
        f.write(json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **outcome}) + "\n")


def preflight(cell: Cell, checked: dict[tuple[str, ...], str | None] | None = None) -> str | None:
    """Why the cell's run would fail at its start (an unknown env id, a missing or wrong
    teacher, a missing snapshot file), or None: checked before Ray starts, so a typo costs
    seconds, not a run per cell. Hub teachers (``hf://``) are left to the run itself."""
    import gymnasium as gym

    from .teachers import TeacherError, load_teacher

    checked = {} if checked is None else checked
    env_id = cell.settings["env_id"]
    if ("env", env_id) not in checked:
        try:
            gym.spec(env_id)
            checked[("env", env_id)] = None
        except gym.error.Error as error:
            checked[("env", env_id)] = f"no env {env_id!r}: {error}"
    problem = checked[("env", env_id)]
    horizon = cell.settings.get("jsrl_horizon", 0)
    if problem is None and "jsrl_horizon" in _uses(cell.settings["method"]) and horizon:
        limit = _time_limit(env_id, cell.settings.get("env_kwargs"))
        if limit and horizon >= limit:
            problem = f"jsrl_horizon {horizon} leaves the student no steps of {env_id}'s {limit}-step episodes"
    if problem is None and cell.teacher is not None and not str(cell.teacher).startswith("hf://"):
        key = (str(cell.teacher), env_id, cell.algo)
        if key not in checked:
            try:
                load_teacher(cell.teacher, env_id=env_id, algorithm=cell.algo)
                checked[key] = None
            except TeacherError as error:
                checked[key] = f"teacher: {error}"
        problem = checked[key]
    if problem is None and cell.snapshots is not None:
        problem = _snapshots_problem(cell.snapshots, env_id, cell.settings.get("env_kwargs") or {})
    return problem


def _snapshots_problem(path: str, env_id: str, env_kwargs: dict[str, Any]) -> str | None:
    """Why a sweep cell's dataset file would be refused by its run (missing, damaged, for
    another env), or None."""
    import gymnasium as gym

    from .dataset import SnapshotDataset
    from .errors import SnapshotError

    if not Path(path).is_file():
        return f"no snapshot file at {path}"
    try:
        dataset = SnapshotDataset.load(path)
        with gym.make(env_id, **env_kwargs) as env:
            dataset.check_compatible(env)  # the check the run makes: env id, kwargs, versions
    except SnapshotError as error:  # DatasetFileError, SnapshotMismatchError, UnsupportedEnvError
        return f"snapshots {path}: " + " ".join(str(error).split())
    return None


def run_cell(cell: Cell, out: str, until: float | None = None) -> dict[str, Any]:
    """Run (or resume) one cell in this process; a failure is returned, not raised. With
    ``until`` (seconds since the epoch) the run stops then, with a checkpoint, if it is not
    through (``"status": "stopped"``, and the step), as ``train --until`` does."""
    from .algos.run_files import stopping
    from .errors import RunStopped
    from .experiment import run

    started = time.time()
    try:
        with stopping(until) if until is not None else contextlib.nullcontext():
            run(
                cell.algo,
                dict(cell.settings),
                teacher=cell.teacher,
                snapshots=cell.snapshots,
                out=out,
                resume=True,
                tag=cell.tag,
            )
    except RunStopped as stopped:
        return {
            "name": cell.name,
            "status": "stopped",
            "step": stopped.step,
            "seconds": time.time() - started,
        }
    except BaseException as error:  # noqa: BLE001 -- one failing run must not stop the sweep
        if isinstance(error, KeyboardInterrupt):
            raise
        return {
            "name": cell.name,
            "status": "failed",
            "seconds": time.time() - started,
            "error": f"{type(error).__name__}: {error}",
            "traceback": traceback.format_exc(),
        }
    return {"name": cell.name, "status": "done", "seconds": time.time() - started}


@dataclass
class SweepResult:
    done: list[str] = field(default_factory=list)  # ran (or resumed) to the end now
    skipped: list[str] = field(default_factory=list)  # already finished before
    failed: dict[str, str] = field(default_factory=dict)  # name -> error
    later: dict[str, str] = field(default_factory=dict)  # --until: not started or stopped: why

    @property
    def ok(self) -> bool:
        return not self.failed


def run_sweep(
    cells: Iterable[Cell],
    out: str | os.PathLike,
    *,
    address: str | None = None,
    cpus: int | None = None,
    progress: bool = True,
    until: float | None = None,
) -> SweepResult:
    """Run the cells that are not finished on Ray, one core each; skip the finished ones.

    ``address``: an existing Ray cluster (``"auto"``, ``"ray://host:10001"``); ``None`` starts a
    local Ray with ``cpus`` cores (default: all), shut down when the sweep ends. Where Ray is
    running in this process already (``ray.init`` or :func:`start_ray`), the runs go on it and it
    stays up: several sweeps from Python then start Ray once. Each outcome is appended to
    ``out/sweep_log.jsonl`` as it comes in, so a crash of the sweep itself loses nothing.

    ``until`` (seconds since the epoch, :func:`parse_until`): a time to be done by, as a job
    with a wall-clock limit has. Runs are then started one per free core, in order, each only
    if its estimate (:func:`seconds_left`, with :data:`UNTIL_MARGIN`) says it ends by then, or
    if there is nothing to estimate it from; the others are left for a later sweep
    (``SweepResult.later``), which finds them still to run. A run still going at ``until``
    stops there with a checkpoint, and is left for later too: the next sweep resumes it.
    """
    try:
        import ray
    except ImportError:
        raise MissingDependencyError(
            "snapshotrl sweep runs on Ray: pip install 'snapshotrl[experiments]'"
        ) from None

    out = Path(out).resolve()  # workers on other nodes, or in another directory, find it too
    out.mkdir(parents=True, exist_ok=True)
    cells = list(cells)
    result = SweepResult()
    todo = []
    checked: dict[tuple[str, ...], str | None] = {}
    for cell in cells:
        state = status(cell, out)
        if state == "done":
            result.skipped.append(cell.name)
            continue
        if state == "conflict":
            result.failed[cell.name] = (
                f"{out / cell.name} holds a run with other settings "
                f"({', '.join(conflicts(cell, out))}): not touched; use another out"
            )
        elif address is None and (
            problem := preflight(cell, checked)
        ):  # a cluster's files may not be here
            result.failed[cell.name] = f"not started: {problem}"
        else:
            todo.append(cell)
            continue
        _say(f"FAILED {cell.name}: {result.failed[cell.name]}")
        _log(out, {"name": cell.name, "status": "refused", "error": result.failed[cell.name]})
    _say(
        f"sweep: {len(cells)} runs in {out}: {len(result.skipped)} finished already, "
        f"{sum(status(c, out) == 'started' for c in todo)} to resume, "
        f"{sum(status(c, out) == 'new' for c in todo)} to start"
    )
    if not todo:
        if result.failed:
            _say(f"sweep: nothing to run; {len(result.failed)} refused")
        return result
    log = out / "sweep_log.jsonl"

    def leave_for_later(cell: Cell, per_step: dict, bar: Any = None, slower: float = 1.0) -> bool:
        """--until: leave the cell for a later sweep if it would not end in time from now."""
        seconds = seconds_left(cell, out, per_step)
        why = too_late(seconds, cell, out, time.time(), until, slower)
        if why:
            result.later[cell.name] = why
            _say(f"later  {cell.name}: {why}", bar)
        return why is not None

    if until is not None:  # what would not end in time if it started now never will
        per_step = seconds_per_step(out)
        todo = [cell for cell in todo if not leave_for_later(cell, per_step)]
        if not todo:
            return _summary(result, until, log)
    if estimate := estimate_line(todo, out, None if address else local_cores(cpus)):
        _say(f"sweep: {estimate}")
    if until is not None and address is None:
        _say(f"sweep: {plan_line(plan_until(todo, out, local_cores(cpus), until), until)}")

    started_here = not ray.is_initialized()
    if started_here:
        start_ray(address, cpus)
    remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
    # Without --until every run is handed to Ray at once, which queues them; with it, one per
    # free core, so that each is checked against the time left when it would really start.
    # (A cluster's cores are counted once, here: all of them, other jobs' too.)
    slots = len(todo)
    if until is not None:
        slots = int(ray.cluster_resources().get("CPU", 1)) if address else local_cores(cpus)
        slots = max(slots, 1)  # a cluster whose workers have not joined yet: one at a time
    queue, pending = list(todo), {}
    bar = _progress_bar(len(todo), progress)

    told = [1.0]  # the pace last said

    def start_more() -> None:
        per_step, slower = {}, 1.0
        if until is not None:  # the history, and how much slower than it the sweep's runs go
            under_way = [c.name for c in pending.values()]
            ours = under_way + result.done
            per_step = seconds_per_step(out, exclude=ours)
            # Where this sweep's own finished runs are all there is to go by, they are the
            # history (the pace below holds them to the others, so it cannot use them).
            for key, times in seconds_per_step(out, exclude=under_way).items():
                per_step.setdefault(key, times)
            if (found := pace(out, ours)) and found[0] > 1:
                slower = found[0]
                if abs(slower / told[0] - 1) > 0.05:
                    told[0] = slower
                    _say(
                        f"sweep: this sweep's runs go {slower:.2f}x as slow as the finished runs "
                        f"here ({found[1]}): estimates are scaled by it",
                        bar,
                    )
        while queue and len(pending) < slots:
            cell = queue.pop(0)
            if until is not None and leave_for_later(cell, per_step, bar, slower):
                bar.update(1) if bar else None
                continue
            pending[remote.remote(cell, str(out), until)] = cell
            if until is not None and seconds_left(cell, out, per_step) is None:
                _say(f"start  {cell.name}: {no_estimate(cell, out, until)}", bar)

    try:
        start_more()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=LINE_EVERY)
            if not ready:  # nothing finished for a while: where the runs are
                if progress:
                    _say(where_line(pending.values(), out, until), bar)
                continue
            cell = pending.pop(ready[0])
            try:
                outcome = ray.get(ready[0])
            except Exception as error:  # the worker itself died (killed, out of memory)
                outcome = {
                    "name": cell.name,
                    "status": "failed",
                    "error": f"{type(error).__name__}: {error}",
                }
            _log(out, outcome)
            if outcome["status"] == "done":
                result.done.append(cell.name)
                message = f"done   {cell.name} ({outcome['seconds'] / 60:.1f} min)"
            elif outcome["status"] == "stopped":  # by the deadline, with a checkpoint
                why = (
                    f"stopped at step {outcome['step']:,} at {clock_text(until)}, with a "
                    "checkpoint: the next sweep goes on from there"
                )
                result.later[cell.name] = why
                message = f"later  {cell.name}: {why}"
            else:
                result.failed[cell.name] = outcome["error"]
                message = f"FAILED {cell.name}: {outcome['error']}"
            bar.update(1) if bar else None
            _say(message, bar)
            start_more()
    finally:
        if bar:
            bar.close()
        if started_here:
            ray.shutdown()
    return _summary(result, until, log)


def _summary(result: SweepResult, until: float | None, log: Path) -> SweepResult:
    _say(
        f"sweep: {len(result.done)} finished now, {len(result.skipped)} before, {len(result.failed)} failed"
        + (
            f", {len(result.later)} left for later (not done by {clock_text(until)})"
            if result.later
            else ""
        )
        + (f" (tracebacks in {log})" if result.failed else "")
    )
    return result


def plan_line(plan: list[tuple[Cell, float | None, str | None]], until: float) -> str:
    """``until 12:12: 4 of the 16 runs to go would start, 12 left for later`` (and how many
    wait behind runs with no estimate, :data:`WAITS`)."""
    waits = sum(why == WAITS for _, _, why in plan)
    later = sum(start is None for _, start, _ in plan) - waits
    return (
        f"until {clock_text(until)}: {len(plan) - later - waits} of the {len(plan)} runs to go "
        f"would start, {later} left for later"
        + (f", {waits} wait for a core that a run with no estimate holds" if waits else "")
    )


def clock_text(when: float | None, now: float | None = None) -> str:
    """``18:00``, or ``2026-12-21 18:00`` when that is not today (local time)."""
    if when is None:
        return ""
    day = lambda t: time.strftime("%Y-%m-%d", time.localtime(t))  # noqa: E731
    today = day(time.time() if now is None else now) == day(when)
    return time.strftime("%H:%M" if today else "%Y-%m-%d %H:%M", time.localtime(when))


LINE_EVERY = 60.0  # seconds between lines on the runs under way, when none finishes


PACE_WINDOW = 4  # evaluations over which a run under way's pace is read: now's, not its start's


def where_line(
    cells: Iterable[Cell], out: Path, until: float | None = None, now: float | None = None
) -> str:
    """``sweep: Hopper-v4__td3__s3rl__seed1 at 125,000 of 300,000 steps (31 steps/s, done about
    10:40), ...``: each run's last evaluation, its pace over its last :data:`PACE_WINDOW`
    evaluations since it began to learn, and when it is through at that pace; under ``until``,
    where it stops if not by then. A run that cannot be through in time is seen a few
    evaluations after its warm-up, not at the deadline. A run whose files cannot be read is
    named with nothing more: this line never stops a sweep."""
    now = time.time() if now is None else now
    parts = []
    for cell in cells:
        run, defaults = RunDir(out / cell.name), defaults_of(cell.algo)
        total = cell.settings.get("total_timesteps", defaults["total_timesteps"])
        warm_up = cell.settings.get("learning_starts", defaults.get("learning_starts", 0))
        try:
            at = max(run.evaluated_returns(), default=0)
            when = _when_through(run, total, warm_up, until, now)
        except (ValueError, KeyError, OSError, OverflowError):
            parts.append(f"{cell.name} (its evaluations cannot be read)")
            continue
        parts.append(f"{cell.name} at {at:,} of {total:,} steps{when}")
    return "sweep: " + "; ".join(parts)


def _when_through(run: RunDir, total: int, warm_up: int, until: float | None, now: float) -> str:
    """`` (31 steps/s, done about 10:40)`` for :func:`where_line`: the pace over the last
    evaluations at or after ``warm_up`` (the steps before learning starts go many times as
    fast), "" before there are two of them or once the run is through."""
    learning = [(s, t) for s, t in _wall_times(run) if s >= warm_up]
    recent = learning[-(PACE_WINDOW + 1) :]
    if len(recent) < 2 or recent[-1][0] >= total:
        return ""
    (s0, t0), (s1, t1) = recent[0], recent[-1]
    per_second = (s1 - s0) / (t1 - t0) if t1 > t0 else 0.0
    if not (math.isfinite(per_second) and per_second > 0):
        return ""
    written = run.evaluations.stat().st_mtime  # the clock time of the last evaluation
    if now - written > t1 - recent[-2][1]:  # longer ago than an evaluation takes: a run
        written = now  # not going now (killed, waiting for a core) would go on from now
    end = written + (total - s1) / per_second
    pace_text = f"{per_second:.0f} steps/s"
    if until is not None and end > until:
        near = min(s1 + per_second * max(until - written, 0.0), total)
        return (
            f" ({pace_text}: not through by {clock_text(until, now)}, "
            f"stops near step {round(near, -3):,.0f})"
        )
    return f" ({pace_text}, done about {clock_text(end, now)})"


def _progress_bar(total: int, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep")


def _say(message: str, bar: Any = None) -> None:
    (bar.write if bar else print)(message)
