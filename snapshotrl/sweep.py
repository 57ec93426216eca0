"""A sweep: a grid of ``snapshotrl train`` runs over env x algo x method x seed (x K, T, phase
length, teacher, any setting), executed on Ray.

A sweep is declared in a small TOML file; a list makes a setting an axis of the grid::

    # sweeps/reproduction.toml
    out = "results/reproduction"
    env = ["Hopper-v4", "Walker2d-v4", "HalfCheetah-v4"]
    algo = "td3"
    method = ["baseline", "s3rl"]
    seed = [1, 2, 3]
    total_timesteps = 300_000

or on the command line (``snapshotrl sweep --env Hopper-v4 --method baseline s3rl --seed 1 2 3``),
which overrides the file. Any run setting of the algorithm's config can be given (``clusters``,
``truncate``, ``phase_steps``, ``learning_rate``, ...), and ``teacher`` (a teacher spec, as for
``snapshotrl train``).

* **One cell, one run.** Each cell is exactly what ``snapshotrl train`` would do with the same
  settings, in ``out/<env>__<algo>__<method>__seed<seed>[__<tag>]``. The tag names the settings
  that differ from the defaults (``K3``, ``T50``, ``phase50000``, ``teacher-<name>``, or any
  other swept setting), so that variants never share a directory. Settings a method does not
  use are dropped for it (``baseline`` has no K), so a K sweep does not run the baseline K times.
* **Ray.** ``ray.init()`` starts a local Ray with all cores by default, one run per core and
  one torch thread per run; ``address="auto"`` or ``"ray://host:10001"`` uses an existing
  cluster (every node needs snapshotrl installed and ``out`` on a shared file system).
* **Resumable.** A finished run (``model.pt`` written, same total steps) is skipped; a killed
  one resumes from its checkpoint; a failing run is reported at the end and does not stop the
  others. Running the same sweep again is always safe.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
import sys
import time
import tomllib
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from .errors import MissingDependencyError
from .experiment import ALGORITHMS, algorithm, run_name
from .wrappers import METHODS, method_settings

__all__ = ["Cell", "load_sweep", "grid", "run_sweep"]

# Sweep keys that are not run settings, and the short names some run settings have.
SWEEP_KEYS = ("out", "teacher", "snapshots")
ALIASES = {"env": "env_id"}
# How a setting shows in a run's tag when it differs from its default.
TAG_NAMES = {"clusters": "K", "truncate": "T", "phase_steps": "phase", "jsrl_horizon": "h", "jsrl_stages": "stages"}
# Settings that are not part of what a run *is*: they never make a tag.
UNTAGGED = {"env_id", "algo", "method", "seed", "total_timesteps", "eval_every", "eval_episodes",
            "checkpoint_every", "threads", "device", "progress", "out", "matmul_precision", "snapshots"}  # fmt: skip


def _uses(method: str) -> set[str]:
    """The method settings ``method`` reads (the others would change nothing)."""
    settings = method_settings(method)
    if settings is None:
        return set()
    if settings.get("jump_start"):
        return {"phase_steps", "jsrl_horizon", "jsrl_stages", "teacher"}
    used = {"phase_steps"}
    if settings["snapshots"]:
        used |= {"teacher", "snapshots"}
    if settings["clusters"] is not None:
        used.add("clusters")
    if settings["truncate"] is not None:
        used.add("truncate")
    return used


METHOD_PARAMETERS = {"clusters", "truncate", "phase_steps", "jsrl_horizon", "jsrl_stages", "teacher", "snapshots"}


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
        return run_name(s["env_id"], self.algo, s["method"], s["seed"]) + (f"__{self.tag}" if self.tag else "")

    def key(self) -> str:
        return json.dumps([self.algo, self.settings, self.teacher, self.snapshots], sort_keys=True, default=str)


def load_sweep(path: str | os.PathLike) -> dict[str, Any]:
    """The settings of a sweep file (TOML), with a clear error for a file that is not one."""
    try:
        with open(path, "rb") as f:
            spec = tomllib.load(f)
    except FileNotFoundError:
        raise FileNotFoundError(f"no sweep file at {path}") from None
    except tomllib.TOMLDecodeError as error:
        raise ValueError(f"{path} is not valid TOML: {error}") from None
    return spec


def _as_list(value: Any) -> list[Any]:
    return list(value) if isinstance(value, (list, tuple)) else [value]


def _slug(value: Any) -> str:
    text = Path(str(value)).stem if isinstance(value, str) and ("/" in value or "." in value) else str(value)
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", text).strip("-") or "x"


def grid(spec: dict[str, Any]) -> list[Cell]:
    """The cells of a sweep spec, in a stable order, each once.

    >>> cells = grid({"env": "Hopper-v4", "method": ["baseline", "s3rl"], "seed": [1, 2], "clusters": [3, 6]})
    >>> [c.name for c in cells]  # doctest: +NORMALIZE_WHITESPACE
    ['Hopper-v4__td3__baseline__seed1', 'Hopper-v4__td3__s3rl__seed1__K3', 'Hopper-v4__td3__s3rl__seed1',
     'Hopper-v4__td3__baseline__seed2', 'Hopper-v4__td3__s3rl__seed2__K3', 'Hopper-v4__td3__s3rl__seed2']
    """
    spec = {ALIASES.get(k, k): v for k, v in spec.items() if k != "out"}
    unknown_methods = [m for m in _as_list(spec.get("method", "s3rl")) if m not in METHODS]
    if unknown_methods:
        raise ValueError(f"unknown method {unknown_methods[0]!r}; choose among {', '.join(METHODS)}")
    algos = _as_list(spec.pop("algo", "td3"))
    for algo in algos:
        if algo not in ALGORITHMS:
            raise ValueError(f"unknown algo {algo!r}; choose among {', '.join(ALGORITHMS)}")
    if "env_id" not in spec:
        raise ValueError("a sweep needs env = [...] (env ids)")
    spec.setdefault("method", "s3rl")
    spec.setdefault("seed", 1)
    spec.setdefault("teacher", "builtin")
    # A list makes an axis; env_kwargs is a table (dict), or a list of them.
    axes = {k: _as_list(v) for k, v in spec.items()}
    for key, values in axes.items():
        if not values:
            raise ValueError(f"{key} = [] leaves the sweep empty")
    swept = {k for k, v in axes.items() if len(v) > 1}
    # env outermost, then seed, then method: the first runs to finish are whole comparisons
    # (baseline and method on the same seed), so a sweep stopped half-way is still useful.
    order = ["env_id", "seed", "method"] + sorted(set(axes) - {"env_id", "method", "seed"})

    cells: list[Cell] = []
    seen: set[str] = set()
    for algo in algos:
        config_type, _ = algorithm(algo)
        defaults = {f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
                    for f in dataclasses.fields(config_type)}  # fmt: skip
        unknown = sorted(set(axes) - set(defaults) - set(SWEEP_KEYS))
        if unknown:
            raise ValueError(f"{algo} has no setting {', '.join(unknown)} (a typo? its settings: "
                             f"`snapshotrl train --help`, or the fields of {config_type.__name__})")  # fmt: skip
        for values in itertools.product(*(axes[k] for k in order)):
            chosen = dict(zip(order, values))
            unused = METHOD_PARAMETERS - _uses(chosen["method"])
            teacher = None if "teacher" in unused else chosen.get("teacher")
            snapshots = None if "snapshots" in unused else chosen.get("snapshots")
            chosen.pop("teacher", None)
            chosen.pop("snapshots", None)
            for key in unused & set(chosen):  # what the method ignores cannot make another run
                chosen[key] = defaults[key]
            chosen.setdefault("threads", 1)  # one torch thread per run: Ray gives each run a core
            chosen.setdefault("progress", False)
            # The tag: method parameters off their defaults (so K=6 of a K sweep *is* the default
            # s3rl run, done once), and whatever else this sweep varies.
            tag = [f"{TAG_NAMES.get(k, k)}{_slug(chosen[k])}" for k in sorted(chosen) if k not in UNTAGGED
                   and (chosen[k] != defaults[k] if k in TAG_NAMES else k in swept)]  # fmt: skip
            if teacher is not None and teacher != "builtin":
                tag.append(f"teacher-{_slug(teacher)}")
            if snapshots is not None:
                tag.append(f"snapshots-{_slug(snapshots)}")
            cell = Cell(algo, chosen, teacher, snapshots, "__".join(tag))
            if cell.key() not in seen:
                seen.add(cell.key())
                cells.append(cell)
    names = [c.name for c in cells]
    if len(set(names)) != len(names):
        duplicate = next(n for n in names if names.count(n) > 1)
        raise ValueError(f"two cells of the sweep would share the directory {duplicate}")
    return cells


# --------------------------------------------------------------------------------------
# Running a sweep


def status(cell: Cell, out: str | os.PathLike) -> str:
    """``done`` (its model is written, with the same total steps), ``started`` (a killed run:
    it will resume from its checkpoint) or ``new``."""
    run_dir = Path(out) / cell.name
    config_path = run_dir / "config.json"
    if not config_path.exists():
        return "new"
    try:
        config = json.loads(config_path.read_text())
    except (OSError, ValueError):
        return "started"
    if (run_dir / "model.pt").exists() and config.get("total_timesteps") == cell.settings.get(
        "total_timesteps", config.get("total_timesteps")
    ):
        return "done"
    return "started"


def run_cell(cell: Cell, out: str) -> dict[str, Any]:
    """Run (or resume) one cell in this process; a failure is returned, not raised."""
    from .experiment import run

    started = time.time()
    try:
        run(cell.algo, dict(cell.settings), teacher=cell.teacher, snapshots=cell.snapshots, out=out,
            resume=True, tag=cell.tag)  # fmt: skip
    except BaseException as error:  # noqa: BLE001 -- one failing run must not stop the sweep
        if isinstance(error, KeyboardInterrupt):
            raise
        return {"name": cell.name, "status": "failed", "seconds": time.time() - started,
                "error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc()}  # fmt: skip
    return {"name": cell.name, "status": "done", "seconds": time.time() - started}


@dataclass
class SweepResult:
    done: list[str] = field(default_factory=list)  # ran (or resumed) to the end now
    skipped: list[str] = field(default_factory=list)  # already finished before
    failed: dict[str, str] = field(default_factory=dict)  # name -> error

    @property
    def ok(self) -> bool:
        return not self.failed


def run_sweep(cells: Iterable[Cell], out: str | os.PathLike, *, address: str | None = None,
              cpus: int | None = None, progress: bool = True) -> SweepResult:  # fmt: skip
    """Run the cells that are not finished on Ray, one core each; skip the finished ones.

    ``address``: an existing Ray cluster (``"auto"``, ``"ray://host:10001"``); ``None`` starts a
    local Ray with ``cpus`` cores (default: all). Each outcome is appended to
    ``out/sweep_log.jsonl`` as it comes in, so a crash of the sweep itself loses nothing.
    """
    try:
        import ray
    except ImportError:
        raise MissingDependencyError("snapshotrl sweep runs on Ray: pip install 'snapshotrl[experiments]'") from None

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cells = list(cells)
    result = SweepResult()
    todo = []
    for cell in cells:
        if status(cell, out) == "done":
            result.skipped.append(cell.name)
        else:
            todo.append(cell)
    _say(f"sweep: {len(cells)} runs in {out}: {len(result.skipped)} finished already, "
         f"{sum(status(c, out) == 'started' for c in todo)} to resume, "
         f"{sum(status(c, out) == 'new' for c in todo)} to start")  # fmt: skip
    if not todo:
        return result

    started_here = not ray.is_initialized()
    if started_here:
        # Ray starts its workers at niceness 15: next to any other busy process a run would then
        # crawl (20x slower, measured). Runs are the whole point of a sweep, so run them at the
        # normal priority. (A cluster started elsewhere keeps its own setting.)
        os.environ.setdefault("RAY_worker_niceness", "0")
        init = {"address": address} if address else {"num_cpus": cpus or os.cpu_count() or 1}
        ray.init(**init, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    remote = ray.remote(num_cpus=1, max_retries=0)(run_cell)
    pending = {remote.remote(cell, str(out)): cell for cell in todo}
    log = out / "sweep_log.jsonl"
    bar = _progress_bar(len(todo), progress)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(ready[0])
            try:
                outcome = ray.get(ready[0])
            except Exception as error:  # the worker itself died (killed, out of memory)
                outcome = {"name": cell.name, "status": "failed", "error": f"{type(error).__name__}: {error}"}
            with log.open("a") as f:
                f.write(json.dumps({"time": time.strftime("%Y-%m-%dT%H:%M:%S"), **outcome}) + "\n")
            if outcome["status"] == "done":
                result.done.append(cell.name)
                message = f"done   {cell.name} ({outcome['seconds'] / 60:.1f} min)"
            else:
                result.failed[cell.name] = outcome["error"]
                message = f"FAILED {cell.name}: {outcome['error']}"
            bar.update(1) if bar else None
            _say(message, bar)
    finally:
        if bar:
            bar.close()
        if started_here:
            ray.shutdown()
    _say(f"sweep: {len(result.done)} finished now, {len(result.skipped)} before, {len(result.failed)} failed"
         + (f" (tracebacks in {log})" if result.failed else ""))  # fmt: skip
    return result


def _progress_bar(total: int, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep")


def _say(message: str, bar: Any = None) -> None:
    (bar.write if bar else print)(message)
