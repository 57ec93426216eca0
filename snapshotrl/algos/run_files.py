"""A run's life on disk, from the trainer's side: open its directory, log, start or resume, finish.

What the directory holds and the rules about it are ``snapshotrl.runs``'s; this module adds
what needs torch or a terminal: versions, TensorBoard scalars, the progress bar, and the
start and end of a training loop.
"""

from __future__ import annotations

import contextlib
import os
import platform
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import snapshotrl
from snapshotrl.errors import MissingDependencyError, RunStopped
from snapshotrl.runs import RunDir, cpu_model, refuse_resume
from snapshotrl.wrappers import SnapshotReset

from .checkpoint import Checkpointer, save_atomic
from .config import record
from .envs import method_wrapper


def versions() -> dict[str, str]:
    """The versions a run is made with, and the commit of the package's source."""
    import mujoco

    return {
        "snapshotrl": snapshotrl.__version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpu": cpu_model(),
        "snapshotrl_commit": git_commit(),
    }


def git_commit() -> str:
    """The commit of the package's source when it is a git checkout ("+dirty" with local changes),
    else "": which code made a run, beyond the version number."""
    source = Path(snapshotrl.__file__).resolve().parent.parent
    if not (source / ".git").exists():  # an installed package, not a checkout
        return ""
    git = ["git", "-C", str(source)]
    try:
        commit = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10, check=True
        )
        dirty = subprocess.run(
            [*git, "status", "--porcelain", "--untracked-files=no", "--", "snapshotrl"],
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return commit.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


class RunFiles:
    """A run's directory opened for training: locked, its config.json and versions.json
    written (a resume checked against the config on disk), TensorBoard scalars on the way."""

    def __init__(self, out: str | os.PathLike, config: Any, algorithm: str, resume: bool) -> None:
        self.dir = RunDir(out)
        self.total_timesteps = int(config.total_timesteps)
        self.dir.refuse_unless_resuming(resume)
        self._lock = self.dir.lock()
        wanted = record(config, algorithm)
        previous = self.dir.read_config() if resume else None
        if resume and self.dir.exists() and previous is None:
            raise ValueError(f"cannot resume {self.dir.root}: its config.json cannot be read")
        if previous is not None:
            refuse_resume(self.dir, previous, wanted, type(config))
        self.dir.mark_going_on()
        self.dir.write_config(wanted)
        self.dir.record_versions(versions(), resumed=resume and self.dir.checkpoint.exists())
        self.writer = None
        self.tracker = start_tracking(config, algorithm, self.dir, wanted) if config.track else None

    def open_writer(self, start: int) -> None:
        """TensorBoard from step ``start`` on: what an earlier start logged after it is purged."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # TensorBoard is optional: the CSV is the record
            return
        self.writer = SummaryWriter(str(self.dir.tensorboard), purge_step=start if start else None)

    def log_evaluation(
        self,
        step: int,
        returns: np.ndarray,
        lengths: np.ndarray,
        wall_time: float,
        in_phase: bool,
        teacher_steps: int = 0,
    ) -> None:
        self.dir.append_evaluation(step, returns, lengths, wall_time, in_phase, teacher_steps)
        self.scalar("eval/return_mean", float(returns.mean()), step)

    def log_episode(self, info: dict[str, Any], step: int) -> None:
        """Training returns: real episodes and phase episodes (SnapshotReset's) apart."""
        for key, tag in (("episode", "episodic"), ("phase_episode", "phase_episodic")):
            if key in info:  # CleanRL's tags for real episodes; phase episodes apart
                self.scalar(f"charts/{tag}_return", float(info[key]["r"]), step)
                self.scalar(f"charts/{tag}_length", float(info[key]["l"]), step)

    def scalars(self, group: str, values: dict[str, Any], step: int) -> None:
        """``group/name`` for each value (tensors read out here: one sync for them all)."""
        for name, value in values.items():
            self.scalar(f"{group}/{name}", float(value), step)

    def scalar(self, name: str, value: float, step: int) -> None:
        if self.writer is not None:
            self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.tracker is not None:
            self.tracker.finish()
            self.tracker = None
        if self._lock is not None:
            self._lock.close()  # releases the lock
            self._lock = None


def start_tracking(config: Any, algorithm: str, run: RunDir, record: dict[str, Any]):
    """A Weights & Biases run that mirrors the TensorBoard scalars, as CleanRL's ``--track``:
    ``env_id``, ``exp_name`` and ``seed`` in its config, as Open RL Benchmark reads them. A
    resumed run goes on in the same W&B run (its id is the run directory's name)."""
    try:
        import wandb
    except ImportError:
        raise MissingDependencyError("track needs Weights & Biases: pip install wandb") from None
    exp_name = f"{algorithm}_{config.method}"
    return wandb.init(
        project=config.wandb_project,
        name=run.root.name,
        id=re.sub(r"[^A-Za-z0-9_-]", "-", run.root.name)[:128],
        resume="allow",
        config={**record, "env_id": config.env_id, "exp_name": exp_name, "seed": config.seed},
        sync_tensorboard=True,
    )


class Progress:
    """Progress of a run: a tqdm bar with SPS and the latest evaluation on a terminal, else (a
    log file, a batch scheduler) a line every ``LINE_EVERY`` seconds; SPS in TensorBoard."""

    LINE_EVERY = 30.0  # seconds between progress lines when stderr is not a terminal

    def __init__(self, total: int, initial: int, label: str, enabled: bool) -> None:
        self.initial, self.shown, self.started = initial, initial, time.perf_counter()
        self.total, self.label = total, label
        self.lines = enabled and not sys.stderr.isatty()
        self.last_line = self.started
        self.bar = None
        if enabled and sys.stderr.isatty():
            try:
                from tqdm.auto import tqdm

                self.bar = tqdm(
                    total=total, initial=initial, desc=label, unit="step", smoothing=0.05
                )
            except ImportError:
                pass
        self.last_eval = float("nan")

    def steps_done(self, steps: int, files: RunFiles, every: int = 100) -> None:
        """Call with the number of steps taken so far; acts every ``every`` of them."""
        if steps - self.shown < every and steps % every:
            return
        sps = (steps - self.initial) / max(time.perf_counter() - self.started, 1e-9)
        if self.bar is not None:
            self.bar.update(steps - self.shown)
            self.bar.set_postfix(eval=f"{self.last_eval:.0f}", sps=f"{sps:.0f}", refresh=False)
        elif self.lines and time.perf_counter() - self.last_line >= self.LINE_EVERY:
            self.last_line = time.perf_counter()
            print(self.line(steps, sps), file=sys.stderr, flush=True)
        self.shown = steps
        files.scalar("charts/SPS", sps, steps)

    def line(self, steps: int, sps: float) -> str:
        """``td3 s3rl Hopper-v4: 12,000/300,000 steps (4%), 110 steps/s, last evaluation 312,
        about 44 min to go``"""
        left = (self.total - steps) / sps / 60 if sps > 0 else float("inf")
        return (
            f"{self.label}: {steps:,}/{self.total:,} steps ({steps / max(self.total, 1):.0%}), {sps:.0f} steps/s, "
            f"last evaluation {self.last_eval:.0f}, about {left:.0f} min to go"
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def now() -> float:
    return time.perf_counter()


class _StopRequest:
    """What asks the running loop to stop: a signal (Ctrl-C, SIGTERM) or a deadline."""

    def __init__(self, until: float | None) -> None:
        self.until, self.signal = until, None

    def reason(self) -> str | None:
        if self.signal is not None:
            return signal.Signals(self.signal).name
        if self.until is not None and time.time() >= self.until:
            return "the --until time"
        return None


_stop = _StopRequest(None)  # the process's; set by :func:`stopping`


@contextlib.contextmanager
def stopping(until: float | None = None) -> Iterator[None]:
    """Inside this, Ctrl-C, SIGTERM and the time ``until`` (seconds since the epoch) stop a
    training loop at its next step with a checkpoint there (it raises
    :class:`~snapshotrl.errors.RunStopped`), instead of killing it between checkpoints. A
    second Ctrl-C or SIGTERM kills at once, as without it. Signals are caught only in the main
    thread (elsewhere Python cannot), the deadline everywhere."""
    global _stop
    outer, _stop = _stop, _StopRequest(until)
    request, caught = _stop, {}

    def handler(number: int, frame: Any) -> None:
        if request.signal is not None:  # the second time: no more waiting
            signal.signal(number, caught[number])
            signal.raise_signal(number)
        request.signal = number

    if threading.current_thread() is threading.main_thread():
        for number in (signal.SIGINT, signal.SIGTERM):
            previous = signal.signal(number, handler)  # None: one set outside Python
            caught[number] = signal.SIG_DFL if previous is None else previous
    try:
        yield
    finally:
        for number, previous in caught.items():
            signal.signal(number, previous)
        _stop = outer


def stop_asked() -> bool:
    """Whether the running loop should stop now (a clock read, and a flag)."""
    return _stop.reason() is not None


def stop_here(
    checkpointer: Checkpointer, step: int, wall_time: float, env: gym.Env, obs: np.ndarray
) -> None:
    """Save a checkpoint at ``step`` (the top of a loop's step, where the periodic ones are
    taken) and raise :class:`~snapshotrl.errors.RunStopped`."""
    checkpointer.save(step, wall_time, env, obs)
    raise RunStopped(step, _stop.reason() or "asked")


def start_run(
    files: RunFiles,
    checkpointer: Checkpointer,
    env: gym.Env,
    seed: int,
    resume: bool,
    on_reset: Any = None,
):
    """(first step, wall time so far, observation, extra): fresh, or from the checkpoint.
    ``on_reset`` is given the first reset's info (a fresh run's)."""
    if resume and checkpointer.exists():
        step, wall_time, obs, extra = checkpointer.load(env)
        files.dir.drop_evaluations_after(step)
        files.open_writer(step)
        return step, wall_time, obs, extra
    if resume:
        files.dir.drop_evaluations_after(-1)
    files.open_writer(0)
    obs, info = env.reset(seed=seed)
    if on_reset is not None:
        on_reset(info)
    return 0, 0.0, obs, None


def finish_run(
    files: RunFiles,
    evaluations: Any,
    checkpointer: Checkpointer,
    progress: Progress,
    env: gym.Env,
    step: int,
    wall_time: float,
    obs: np.ndarray,
    model: dict[str, Any],
) -> Path:
    """The last evaluation and checkpoint, the model file; everything closed. Returns the model's path."""
    evaluations(step, wall_time, final=True)
    checkpointer.save(step, wall_time, env, obs)
    save_atomic(model, files.dir.model)
    wrapper = method_wrapper(env)
    phase = wrapper.phase_split() if isinstance(wrapper, SnapshotReset) else None
    files.dir.mark_done(step, files.total_timesteps, phase)
    for closable in (progress, evaluations, files, env):
        closable.close()
    return files.dir.model
