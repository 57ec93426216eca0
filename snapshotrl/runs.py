"""The run directory: what a run's folder holds, and every rule about it (no torch needed).

``snapshotrl train``, the algorithms, sweeps, reports and teacher export all read and write
runs through this module::

    OUT/<env>__<algo>__<method>__seed<seed>[__<tag>]/
        config.json       the algorithm and every setting (see algos/config.py), no machine paths
        versions.json     package versions and the commit the run started with (+ its resumes)
        evaluations.csv   one row per evaluation, appended and fsynced as it is made
        sources.json      the teacher or dataset it learned from (snapshot methods, jsrl)
        snapshots.npz     the dataset it trained with (snapshot methods)
        checkpoint.pt     everything needed to resume exactly (algos/checkpoint.py)
        model.pt          the model at the last step; best_model.pt: at its best evaluation
        models/           with keep_models: model_<step>.pt, the model of those evaluations
        done.json         written last, when the run got to its total_timesteps (and, for
                          a SnapshotReset method, how its phase's steps went)
        tb/               TensorBoard scalars
        .lock             held while a process trains here

Files are replaced atomically (written beside, then renamed), so a run killed at any moment
leaves each file whole; only the last row of ``evaluations.csv`` can be torn, and readers drop
it (a resume redoes it).

>>> import tempfile
>>> run = RunDir(tempfile.mkdtemp())
>>> run.append_evaluation(0, [1.0, 3.0], [10, 12], wall_time=0.5, in_phase=True)
>>> with open(run.evaluations, "a") as f: _ = f.write("5000,2.0")   # a row torn by a kill
>>> run.evaluated_returns()
{0: 2.0}
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .algos.config import (
    ALGORITHMS,
    EXECUTION,
    defaults,
    extendable,
    names_of_kind,
    with_earlier_values,
)

# What /proc/cpuinfo says of a processor's kind beyond its name: x86's family and model, ARM's
# implementer and part. A run's ``cpu`` is ``name (family 23, model 1)``.
KIND_FIELDS = (
    ("cpu family", "family"),
    ("model", "model"),
    ("CPU implementer", "implementer"),
    ("CPU part", "part"),
)


def cpu_model(cpuinfo: str | None = None) -> str:
    """The processor: its name and, where ``/proc/cpuinfo`` (or ``cpuinfo``, its text) gives
    them, its kind (:data:`KIND_FIELDS`), e.g. ``AMD EPYC (family 23, model 1)``; without a
    name, what platform says. Float results of the same seed differ from one processor to
    another (BLAS picks its kernels by what the CPU has), so a run's curve is reproducible on
    its kind of processor only; and its run times are those of its processor. A virtual
    machine's name alone may not tell its kind: "AMD EPYC" named both a Zen 1 and a Zen 3 here,
    and machines of that one name ran SAC at paces a factor of two apart."""
    if cpuinfo is None:
        with contextlib.suppress(OSError):
            cpuinfo = Path("/proc/cpuinfo").read_text()
    fields: dict[str, str] = {}
    for line in (cpuinfo or "").splitlines():
        if not line.strip():
            if fields:
                break  # the first processor's block is enough: all cores are of one kind
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    name = fields.get("model name") or platform.processor() or platform.machine()
    kind = ", ".join(f"{word} {fields[key]}" for key, word in KIND_FIELDS if fields.get(key))
    return f"{name} ({kind})" if kind else name


def cpu_name(cpu: str) -> str:
    """The name part of a :func:`cpu_model` (``AMD EPYC`` of ``AMD EPYC (family 23, model 1)``):
    what runs recorded before the kind was."""
    name, paren, kind = cpu.rpartition(" (")
    words = {word for _, word in KIND_FIELDS}
    return name if paren and kind.endswith(")") and kind.split(" ", 1)[0] in words else cpu


CONFIG = "config.json"
VERSIONS = "versions.json"
EVALUATIONS = "evaluations.csv"
SOURCES = "sources.json"
# sources.json's absolute paths of the teacher and dataset files a run resolved: for the sweep's
# check on this machine that a run on disk learned from the files it asks for; dropped from
# results that are committed (tools/add_runs.py), which hold no machine's paths.
SOURCE_FILE_KEYS = {"teacher": "requested_teacher_file", "snapshots": "snapshots_file"}
SNAPSHOTS = "snapshots.npz"
CHECKPOINT = "checkpoint.pt"
MODEL = "model.pt"
BEST_MODEL = "best_model.pt"
MODELS = "models"
DONE = "done.json"
TENSORBOARD = "tb"
LOCK = ".lock"

ONLINE_TEACHER_METHODS = ("jsrl",)  # a teacher plays during training: teacher_steps counts it

EVAL_COLUMNS = [
    "step",
    "return_mean",
    "return_std",
    "episode_lengths",
    "returns",
    "wall_time",
    "in_phase",
    "teacher_steps",  # env steps the teacher took online so far (jsrl's roll-ins); "" = unknown
]


def run_name(env_id: str, algo: str, method: str, seed: int, tag: str = "") -> str:
    """A run's directory name; a namespaced env id (``phys2d/Pendulum-v0``) stays one folder.

    >>> run_name("Hopper-v4", "td3", "s3rl", 1, tag="K3")
    'Hopper-v4__td3__s3rl__seed1__K3'
    """
    return f"{env_id.replace('/', '-')}__{algo}__{method}__seed{seed}" + (f"__{tag}" if tag else "")


def write_atomic(path: str | os.PathLike, data: str | bytes) -> None:
    """Replace ``path`` with ``data`` in one step: a reader sees the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data)
        os.replace(tmp, path)
    except BaseException:  # a full disk, say: leave the old file, and no half-written one beside it
        tmp.unlink(missing_ok=True)
        raise


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        value = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return value if isinstance(value, dict) else None


class RunDir:
    """The files of one run (see the module's docstring); creating one touches nothing on disk."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.config = self.root / CONFIG
        self.versions = self.root / VERSIONS
        self.evaluations = self.root / EVALUATIONS
        self.sources = self.root / SOURCES
        self.snapshots = self.root / SNAPSHOTS
        self.checkpoint = self.root / CHECKPOINT
        self.model = self.root / MODEL
        self.best_model = self.root / BEST_MODEL
        self.models = self.root / MODELS
        self.done = self.root / DONE
        self.tensorboard = self.root / TENSORBOARD

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"

    def kept_model(self, step: int) -> Path:
        """The model of the evaluation at ``step``, kept with ``keep_models``."""
        return self.models / f"model_{int(step)}.pt"

    # config.json, sources.json, versions.json, done.json

    def refuse_unless_resuming(self, resume: bool) -> None:
        """A directory that holds a run is only ever continued, never started again."""
        if self.exists() and not resume:
            raise FileExistsError(
                f"{self.root} already holds a run; pass --resume to continue it or choose another --out"
            )

    def exists(self) -> bool:
        """Whether a run was started here (it has a config.json)."""
        return self.config.exists()

    def read_config(self) -> dict[str, Any] | None:
        """The run's config.json (None if there is none or it cannot be read), with the
        settings it lacks because they did not exist yet where the run behaved otherwise than
        their default (``algos.config.with_earlier_values``)."""
        record = _read_json(self.config)
        return None if record is None else with_earlier_values(record)

    def write_config(self, record: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        write_atomic(self.config, json.dumps(record, indent=2, default=str))

    def read_versions(self) -> dict[str, Any]:
        return _read_json(self.versions) or {}

    def trained_with(self) -> str:
        """What code made the run, from its versions.json: ``snapshotrl 0.1.0 at commit
        95225ee``, or "" where it does not say."""
        versions = self.read_versions()
        if "snapshotrl" not in versions:
            return ""
        commit = versions.get("snapshotrl_commit")
        return f"snapshotrl {versions['snapshotrl']}" + (
            f" at commit {commit[:7]}" if commit else ""
        )

    def trained_as(self) -> str:
        """How the run learned, for a teacher card: its method with the settings it changed (as
        the report names variants: ``baseline [gamma0.9999]``), and for a student what it learned
        from, as its sources.json names it (``srl, a student of builtin:td3``); "" where there is
        no config.json. A teacher exported from a student's run is then never mistaken for one
        trained from scratch."""
        config = self.read_config()
        if not config:
            return ""
        from .sweep import tag_parts, variant_tag  # (the sweep reads runs through this module)

        sources = self.read_sources()
        learned_from = sources.get("teacher") or sources.get("snapshots")
        method = str(config.get("method", ""))
        if config.get("algorithm") in ALGORITHMS:  # its variant, named as the report names it
            parts = tag_parts(variant_tag(config["algorithm"], config))
            method += f" [{', '.join(parts)}]" if parts else ""
        return f"{method}, a student of {learned_from}" if learned_from else method

    def read_sources(self) -> dict[str, Any]:
        return _read_json(self.sources) or {}

    def write_sources(self, record: dict[str, Any]) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        write_atomic(self.sources, json.dumps(record, indent=2))

    def record_versions(self, now: dict[str, str], resumed: bool) -> None:
        """versions.json keeps the versions a run started with. A resume under other versions (a
        newer commit, say) is added to its "resumed_with" list, so no part of its provenance is lost."""
        record = (_read_json(self.versions) if resumed else None) or now
        started = {k: v for k, v in record.items() if k != "resumed_with"}
        if now != started and now not in record.get("resumed_with", []):
            record.setdefault("resumed_with", []).append(now)
        write_atomic(self.versions, json.dumps(record, indent=2))

    def mark_done(self, steps: int, total_timesteps: int, phase: dict | None = None) -> None:
        """Written last by a run that got to its end; a run with a phase (a SnapshotReset
        method) adds how its phase's steps went (``phase``: SnapshotReset.phase_split)."""
        done = {"steps": int(steps), "total_timesteps": int(total_timesteps)}
        write_atomic(self.done, json.dumps(done | ({"phase": phase} if phase else {})))

    def phase_split(self) -> dict[str, int] | None:
        """What ``done.json`` says of the phase's snapshot and plain starts and their steps;
        None for runs without a phase, runs without a ``done.json`` (unfinished, or going on:
        see mark_going_on), and runs made before it was recorded."""
        done = _read_json(self.done) if self.done.exists() else None
        phase = (done or {}).get("phase")
        return phase if isinstance(phase, dict) else None

    def mark_going_on(self) -> None:
        """A run that goes on (resumed, extended) is not finished until it gets to its new end."""
        self.done.unlink(missing_ok=True)

    def finished(self) -> bool:
        """Whether the run got to the end of its ``total_timesteps``.

        ``done.json`` says so. Runs without one (made before it existed, or a results folder
        without its ``*.pt`` files, as in a clone of this repo) count as finished when their last
        evaluation is at ``total_timesteps``: their record is whole, and there would be nothing to
        resume from.
        """
        config = self.read_config()
        if config is None:
            return False
        total = int(config.get("total_timesteps", -1))
        if self.done.exists():
            done = _read_json(self.done)
            return done is not None and int(done.get("total_timesteps", -2)) == total
        rows = self.read_evaluations()
        return bool(rows) and int(rows[-1]["step"]) >= total

    # evaluations.csv

    def read_evaluations(self) -> list[dict[str, str]]:
        """The rows of evaluations.csv (as text), without a last row torn by a kill mid-write."""
        if not self.evaluations.exists():
            return []
        with self.evaluations.open(newline="") as f:
            rows = list(csv.DictReader(f))
        if rows and not _whole(rows[-1]):
            rows.pop()
        for row in rows:
            if not _whole(row):
                raise ValueError(
                    f"{self.evaluations} has a broken row (step {row.get('step')!r}) before its last"
                )
        return rows

    def wall_seconds(self) -> float | None:
        """The run's time so far as its last evaluation records it (training, evaluations and
        checkpoints; a resumed run's parts added up, the time it lay killed not counted); None
        where there is no evaluation."""
        rows = self.read_evaluations()
        return float(rows[-1]["wall_time"]) if rows and rows[-1].get("wall_time") else None

    def timing(self) -> tuple[str, float, int] | None:
        """How long the finished run took: the processor it ran on (versions.json's ``cpu``;
        ``several`` if it was resumed on another, ``not recorded`` before runs said), its
        seconds (:meth:`wall_seconds`) and its steps. None for a run not finished, or with no
        time or steps to say."""
        seconds = self.wall_seconds()
        steps = max(self.evaluated_returns(), default=0)
        if not seconds or not steps or not self.finished():
            return None
        versions = self.read_versions()
        cpus = {versions.get("cpu")} | {v.get("cpu") for v in versions.get("resumed_with", [])}
        cpus.discard(None)
        names = {cpu_name(cpu) for cpu in cpus}
        if len(cpus) > 1 and names <= cpus and len(names) == 1:  # started before the kind was
            cpus = names  # recorded, resumed after: the name alone is what is known of it all
        processor = "not recorded" if not cpus else cpus.pop() if len(cpus) == 1 else "several"
        return processor, seconds, steps

    def evaluated_returns(self) -> dict[int, float]:
        """Mean evaluation return by step."""
        return {int(row["step"]): float(row["return_mean"]) for row in self.read_evaluations()}

    def teacher_steps(self) -> list[int] | None:
        """The ``teacher_steps`` of each evaluation: the env steps the teacher had taken online
        by then (jsrl's roll-ins; always 0 for the other methods). None where they are not
        known: jsrl runs made before the column was recorded."""
        rows = self.read_evaluations()
        if all(row.get("teacher_steps") not in (None, "") for row in rows):
            return [int(row["teacher_steps"]) for row in rows]
        config = self.read_config() or {}
        if config.get("method") not in ONLINE_TEACHER_METHODS:
            return [0] * len(rows)
        return None

    def upgrade_evaluations(self) -> bool:
        """Give an ``evaluations.csv`` written before a column existed that column, with what is
        known of it (``teacher_steps``: 0 for methods without an online teacher, "" unknown for
        jsrl). Returns whether the file changed."""
        if not self.evaluations.exists():
            return False
        with self.evaluations.open(newline="") as f:
            header = next(csv.reader(f), [])
        if header == EVAL_COLUMNS:
            return False
        known = self.teacher_steps()
        rows = self.read_evaluations()
        for row, teacher in zip(rows, known or [None] * len(rows)):
            row["teacher_steps"] = row.get("teacher_steps") or (
                "" if teacher is None else str(teacher)
            )
        text = ",".join(EVAL_COLUMNS) + "\n"
        text += "".join(",".join(row.get(c) or "" for c in EVAL_COLUMNS) + "\n" for row in rows)
        write_atomic(self.evaluations, text)
        return True

    def upgrade_sources(self) -> bool:
        """Name the built-in teacher of a ``sources.json`` written when plain ``builtin`` could
        only mean TD3's by what it was (``builtin:td3``). Returns whether the file changed."""
        from .builtin import BUILTIN, LEGACY_BUILTIN

        sources = self.read_sources()
        if sources.get("teacher") != BUILTIN:
            return False
        self.write_sources({**sources, "teacher": LEGACY_BUILTIN})
        return True

    def curve(self) -> tuple[list[int], list[float], list[float]]:
        """(steps, mean returns, standard deviations of the episodes) of the evaluations."""
        rows = self.read_evaluations()
        return (
            [int(r["step"]) for r in rows],
            [float(r["return_mean"]) for r in rows],
            [float(r["return_std"]) for r in rows],
        )

    def append_evaluation(
        self,
        step: int,
        returns: Sequence[float],
        lengths: Sequence[int],
        wall_time: float,
        in_phase: bool,
        teacher_steps: int = 0,
    ) -> None:
        """One row, on disk (fsynced) before this returns."""
        returns = np.asarray(returns, dtype=float)
        mean, std = returns.mean(), returns.std()
        new = not self.evaluations.exists()
        self.root.mkdir(parents=True, exist_ok=True)
        with self.evaluations.open("a", newline="") as f:
            if new:
                f.write(",".join(EVAL_COLUMNS) + "\n")
            f.write(
                f"{step},{mean:.6f},{std:.6f},{';'.join(map(str, lengths))},"
                f"{';'.join(f'{r:.6f}' for r in returns)},{wall_time:.3f},{int(in_phase)},"
                f"{int(teacher_steps)}\n"
            )
            f.flush()
            os.fsync(f.fileno())

    def drop_evaluations_after(self, step: int) -> None:
        """Forget evaluations newer than the checkpoint being resumed (and a torn last row):
        they will be redone."""
        if not self.evaluations.exists():
            return
        rows = [row for row in self.read_evaluations() if int(row["step"]) <= step]
        text = (
            ",".join(EVAL_COLUMNS)
            + "\n"
            + "".join(",".join(row.get(c) or "" for c in EVAL_COLUMNS) + "\n" for row in rows)
        )
        write_atomic(self.evaluations, text)

    # the lock

    def lock(self):
        """Hold ``.lock`` while this process trains here, so that a second process (a sweep
        started twice, a stray --resume) fails at once instead of writing into the same files.
        A POSIX record lock: the OS drops it when the process dies, so a killed run never leaves
        a stale lock. Returns the handle to close (which releases it), or None where there is
        no such lock (not POSIX)."""
        try:
            import fcntl
        except ImportError:
            return None
        self.root.mkdir(parents=True, exist_ok=True)
        handle = open(self.root / LOCK, "a+")
        try:
            fcntl.lockf(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise FileExistsError(
                f"{self.root} is being trained by another process right now"
            ) from None
        return handle


def _whole(row: dict[str, str | None]) -> bool:
    """Whether a CSV row has all its columns and a parsable step and return."""
    if any(row.get(c) in (None, "") for c in ("step", "return_mean", "in_phase")) or None in row:
        return False
    try:
        int(row["step"]), float(row["return_mean"])
    except ValueError:
        return False
    return True


def conflicting_settings(
    previous: dict[str, Any], wanted: dict[str, Any], config: Any
) -> list[str]:
    """The settings in which a run on disk (its config.json, ``previous``) differs from the run
    ``wanted`` (a config.json record of ``config``'s class): those a resume may not change.

    Execution settings (device, threads, ...) may differ; total_timesteps may grow where the
    algorithm allows (TD3, SAC; PPO's schedules span it) but never shrink, since the run's
    record may be past the new end. A setting added to the package after the run started is no
    change if it has its default.
    """
    base = defaults(config)
    may_differ = names_of_kind(config, EXECUTION) | (
        {"total_timesteps"} if extendable(config) else set()
    )
    differ = [
        k for k, v in wanted.items() if k not in may_differ and previous.get(k, base.get(k)) != v
    ]
    if extendable(config) and wanted.get("total_timesteps", 0) < previous.get("total_timesteps", 0):
        differ.append("total_timesteps")
    return sorted(differ)


def refuse_resume(
    run: RunDir, previous: dict[str, Any], wanted: dict[str, Any], config: Any
) -> None:
    """Raise the one-line error for a resume of ``run`` with settings it may not take."""
    differ = conflicting_settings(previous, wanted, config)
    if differ == ["total_timesteps"] and extendable(config):
        before, after = int(previous["total_timesteps"]), int(wanted["total_timesteps"])
        # Its evaluations and checkpoint may already be past the new end: a shorter run would
        # keep them, and a later longer one would train those steps twice.
        raise ValueError(
            f"cannot shorten {run.root} from {before:,} to {after:,} steps: a run can be extended, "
            "not shortened (the report compares runs over the steps all of them have)"
        )
    if differ:
        raise ValueError(f"cannot resume {run.root} with other settings: {differ} differ")
