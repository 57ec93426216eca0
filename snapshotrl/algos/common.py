"""Small pieces the algorithms share: replay buffer, evaluation, run files, checkpoints.

Everything here serves one rule of the protocol: evaluation runs on a separate, unchanged
env (never through SnapshotReset), with deterministic actions, and a run's files on disk are
always complete: evaluations are appended row by row, checkpoints are written atomically, and
a resumed run first drops any evaluation rows newer than its checkpoint.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Callable

import gymnasium as gym
import numpy as np
import torch

import snapshotrl
from snapshotrl.dataset import SnapshotDataset
from snapshotrl.snapshot import Snapshot, capture, restore
from snapshotrl.wrappers import JumpStart, SnapshotReset, method_settings

@dataclass
class RunConfig:
    """What every run has, whatever its algorithm: env, method, protocol, files.

    Each algorithm's config (TD3Config, SACConfig, PPOConfig) adds its hyper-parameters.
    """

    env_id: str = "Hopper-v4"
    """the id of the environment"""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """keyword arguments for gym.make"""
    seed: int = 1
    """seed of the run (networks, exploration, env)"""
    total_timesteps: int = 1_000_000
    """total environment steps"""
    method: str = "baseline"
    """baseline, baseline+stt, srl, srl+sc, srl+stt, s3rl (the last four need snapshots) or jsrl
    (needs a teacher)"""
    clusters: int = 6
    """K, the number of value clusters of Status Classification"""
    truncate: int = 100
    """T, the length of Student Trajectory Truncation"""
    phase_steps: int = 100_000
    """steps of the snapshot phase (weaning after); for jsrl, of its curriculum"""
    jsrl_horizon: int = 0
    """jsrl: the teacher's roll-in at the start of the curriculum (0: half the env's time limit)"""
    jsrl_stages: int = 10
    """jsrl: stages of the curriculum, each with a shorter roll-in"""
    eval_every: int = 5_000
    """evaluate every this many steps (and at step 0)"""
    eval_episodes: int = 3
    """deterministic episodes per evaluation"""
    checkpoint_every: int = 25_000
    """save a checkpoint every this many steps"""
    out: str = "runs/run"
    """directory of the run's files"""
    device: str = "cpu"
    """torch device: cpu or cuda"""
    threads: int = 0
    """torch threads (0: torch's default)"""
    matmul_precision: str = "highest"
    """float32 matrix products: highest (exact float32), or high/medium to let torch use TF32 or
    bfloat16 products (GPUs; CPUs with AMX): faster, and no longer the same numbers"""
    progress: bool = True
    """show a progress bar on a terminal"""


EVAL_COLUMNS = ["step", "return_mean", "return_std", "episode_lengths", "returns", "wall_time", "in_phase"]


def versions() -> dict[str, str]:
    import mujoco

    return {
        "snapshotrl": snapshotrl.__version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "gymnasium": gym.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "machine": platform.machine(),
        "snapshotrl_commit": _git_commit(),
    }


def _git_commit() -> str:
    """The commit of the package's source when it is a git checkout ("+dirty" with local changes),
    else "": which code made a run, beyond the version number."""
    import subprocess

    source = Path(snapshotrl.__file__).resolve().parent.parent
    if not (source / ".git").exists():  # an installed package, not a checkout
        return ""
    try:
        commit = subprocess.run(["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True,
                                text=True, timeout=10, check=True).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no",
                                "--", "snapshotrl"], capture_output=True, text=True, timeout=10).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return ""
    return commit + ("+dirty" if dirty else "")


# --------------------------------------------------------------------------------------
# Envs


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The unchanged env, with episode statistics (inside any SnapshotReset put around it)."""
    return gym.wrappers.RecordEpisodeStatistics(gym.make(env_id, **(env_kwargs or {})))


def make_train_env(config: Any, dataset: SnapshotDataset | None,
                   teacher: Callable[[np.ndarray], np.ndarray] | None = None) -> gym.Env:  # fmt: skip
    """The training env of ``config.method``: the method only changes how this env is built.

    ``dataset`` is the teacher's snapshots (the snapshot methods), ``teacher`` its policy (jsrl).
    """
    env = make_env(config.env_id, config.env_kwargs)
    settings = method_settings(config.method, config.clusters, config.truncate)
    if settings is None:
        return env
    if settings.get("jump_start"):
        if teacher is None:
            raise ValueError(f"method {config.method!r} needs a teacher policy")
        return JumpStart(env, teacher, horizon=config.jsrl_horizon or None, stages=config.jsrl_stages,
                         phase_steps=config.phase_steps)  # fmt: skip
    if settings["snapshots"] and dataset is None:
        raise ValueError(f"method {config.method!r} needs a snapshot dataset")
    return SnapshotReset(
        env,
        dataset if settings["snapshots"] else None,
        clusters=settings["clusters"],
        truncate=settings["truncate"],
        phase_steps=config.phase_steps,
        seed=config.seed,
    )


def evaluate(policy: Callable[[np.ndarray], np.ndarray], env: gym.Env, episodes: int, seed: int):
    """Returns and lengths of ``episodes`` deterministic episodes, reset with seeds seed, seed+1..."""
    returns, lengths = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, length, done = 0.0, 0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            length += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(length)
    return np.array(returns), np.array(lengths)


MATMUL_PRECISIONS = ("highest", "high", "medium")


def set_up_torch(config: Any) -> None:
    """Threads and matrix-product precision for this run (both are process-wide in torch)."""
    if config.matmul_precision not in MATMUL_PRECISIONS:
        raise ValueError(f"matmul_precision must be one of {', '.join(MATMUL_PRECISIONS)}, "
                         f"not {config.matmul_precision!r}")  # fmt: skip
    if config.threads:
        torch.set_num_threads(config.threads)
    torch.set_float32_matmul_precision(config.matmul_precision)


def adam(params, lr: float, **kwargs: Any) -> torch.optim.Adam:
    """Adam, fused into one kernel per step where this torch has that for the parameters' device
    (the same update as the default multi-tensor Adam, to float rounding)."""
    params = list(params)
    try:
        return torch.optim.Adam(params, lr=lr, fused=True, **kwargs)
    except (RuntimeError, ValueError):  # an older torch, or a device without a fused Adam
        return torch.optim.Adam(params, lr=lr, **kwargs)


def numpy_layer(layer: torch.nn.Linear) -> tuple[np.ndarray, np.ndarray]:
    """(weight as (in, out), bias): numpy views of a CPU layer's parameters, no copies."""
    return layer.weight.detach().numpy().T, layer.bias.detach().numpy()


def polyak_update(pairs: list[tuple[torch.nn.Module, torch.nn.Module]], tau: float) -> None:
    """target <- (1 - tau) target + tau online for each (online, target) pair, in one multi-tensor call."""
    with torch.no_grad():
        targets = [p for _, target in pairs for p in target.parameters()]
        online = [p for net, _ in pairs for p in net.parameters()]
        torch._foreach_lerp_(targets, online, tau)  # what torch's own optimizers use for this


# --------------------------------------------------------------------------------------
# Replay buffer


class ReplayBuffer:
    """Transitions in preallocated float32 arrays; batches are drawn on the torch side.

    The numpy arrays and the torch tensors share memory, so adding a transition is a few
    numpy writes and sampling is one ``randint`` and one ``index_select`` per field.
    """

    FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")

    def __init__(self, capacity: int, obs_dim: int, act_dim: int, device: str = "cpu") -> None:
        self.capacity, self.device = int(capacity), torch.device(device)
        shapes = {"obs": (obs_dim,), "actions": (act_dim,), "rewards": (), "next_obs": (obs_dim,), "terminated": ()}
        self.arrays = {name: np.zeros((self.capacity, *shapes[name]), dtype=np.float32) for name in self.FIELDS}
        self.tensors = {name: torch.from_numpy(array) for name, array in self.arrays.items()}
        self.size = self.position = 0

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        i = self.position
        a = self.arrays
        a["obs"][i], a["actions"][i], a["rewards"][i] = obs, action, reward
        a["next_obs"][i], a["terminated"][i] = next_obs, terminated
        self.position = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        index = torch.randint(self.size, (batch_size,), generator=generator)
        return {name: t.index_select(0, index).to(self.device, non_blocking=True) for name, t in self.tensors.items()}

    def state_dict(self) -> dict[str, Any]:
        """The stored transitions, oldest first (so a buffer of another capacity can take them)."""
        order = np.arange(self.size)
        if self.size == self.capacity:
            order = np.roll(order, -self.position)
        index = torch.from_numpy(order)
        return {"size": self.size, "position": self.position, "capacity": self.capacity,
                **{name: self.tensors[name].index_select(0, index) for name in self.FIELDS}}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        size = int(state["size"])
        if int(state["capacity"]) == self.capacity and size == self.capacity:
            # Same full buffer: put every transition back in its slot, so that sampling after a
            # resume draws exactly what it would have drawn.
            shift, kept = int(state["position"]), size
        else:  # another capacity: oldest first, a smaller buffer keeping the newest
            shift, kept = 0, min(size, self.capacity)
        for name in self.FIELDS:
            chronological = state[name][size - kept :].numpy()
            self.arrays[name][:kept] = np.roll(chronological, shift, axis=0)
        self.size, self.position = kept, shift or kept % self.capacity


# --------------------------------------------------------------------------------------
# Run files


def config_dict(config: Any) -> dict[str, Any]:
    return {f.name: getattr(config, f.name) for f in fields(config)}


# Config fields that say how a run is executed, not what it is: they may differ on resume.
NOT_SETTINGS = ("progress", "threads", "device", "out")


def _record_versions(path: Path, resumed: bool) -> None:
    """versions.json keeps the versions a run started with. A resume under other versions (a newer
    commit, say) is added to its "resumed_with" list, so no part of a run's provenance is lost."""
    now = versions()
    record = json.loads(path.read_text()) if resumed and path.exists() else now
    started = {k: v for k, v in record.items() if k != "resumed_with"}
    if now != started and now not in record.get("resumed_with", []):
        record.setdefault("resumed_with", []).append(now)
    _write_atomic(path, json.dumps(record, indent=2))


class RunFiles:
    """A run's directory: config.json, versions.json, evaluations.csv, checkpoint.pt, tb/,
    model.pt at the end and best_model.pt (the best evaluation's) on the way."""

    def __init__(self, out: str | os.PathLike, config: Any, algorithm: str, resume: bool,
                 may_change: tuple[str, ...] = ("total_timesteps",)) -> None:  # fmt: skip
        self.root = Path(out)
        self.csv = self.root / "evaluations.csv"
        self.checkpoint = self.root / "checkpoint.pt"
        self.model = self.root / "model.pt"
        self.best_model = self.root / "best_model.pt"
        self.done = self.root / DONE_FILE
        self.total_timesteps = int(config.total_timesteps)
        if (self.root / "config.json").exists() and not resume:
            raise FileExistsError(f"{self.root} already holds a run; pass --resume to continue it "
                                  "or choose another --out")  # fmt: skip
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock = _lock_run(self.root)
        record = {"algorithm": algorithm, **config_dict(config)}
        config_path = self.root / "config.json"
        if resume and config_path.exists():
            previous = json.loads(config_path.read_text())
            defaults = config_dict(type(config)())
            # A setting added to the package after the run started is no change if it has its default.
            changed = {k for k in record if k not in (*may_change, *NOT_SETTINGS)
                       and previous.get(k, defaults.get(k)) != record[k]}  # fmt: skip
            if changed:
                raise ValueError(f"cannot resume {self.root} with other settings: {sorted(changed)} differ")
            before = int(previous.get("total_timesteps", self.total_timesteps))
            if self.total_timesteps < before:
                # Its evaluations and checkpoint may already be past the new end: a shorter run
                # would keep them, and a later longer one would train those steps twice.
                raise ValueError(f"cannot shorten {self.root} from {before:,} to {self.total_timesteps:,} steps: a "
                                 "run can be extended, not shortened (the report compares runs over the steps "
                                 "all of them have)")  # fmt: skip
        self.done.unlink(missing_ok=True)  # it goes on: not finished until it gets to its (new) end
        _write_atomic(config_path, json.dumps(record, indent=2, default=str))
        _record_versions(self.root / "versions.json", resumed=resume and self.checkpoint.exists())
        self.writer = None

    def open_writer(self, start: int) -> None:
        """TensorBoard from step ``start`` on: what an earlier start logged after it is purged."""
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # TensorBoard is optional: the CSV is the record
            return
        self.writer = SummaryWriter(str(self.root / "tb"), purge_step=start if start else None)

    def evaluated_steps(self) -> list[int]:
        return list(self.evaluated_returns())

    def evaluated_returns(self) -> dict[int, float]:
        """Mean evaluation return by step, of the evaluations on disk."""
        if not self.csv.exists():
            return {}
        with self.csv.open() as f:
            return {int(row["step"]): float(row["return_mean"]) for row in csv.DictReader(f)}

    def drop_evaluations_after(self, step: int) -> None:
        """Forget evaluations newer than the checkpoint being resumed: they will be redone."""
        if not self.csv.exists():
            return
        with self.csv.open() as f:
            rows = [row for row in csv.DictReader(f) if int(row["step"]) <= step]
        text = ",".join(EVAL_COLUMNS) + "\n" + "".join(",".join(row[c] for c in EVAL_COLUMNS) + "\n" for row in rows)
        _write_atomic(self.csv, text)

    def log_evaluation(self, step: int, returns: np.ndarray, lengths: np.ndarray, wall_time: float,
                       in_phase: bool) -> None:  # fmt: skip
        new = not self.csv.exists()
        with self.csv.open("a", newline="") as f:
            if new:
                f.write(",".join(EVAL_COLUMNS) + "\n")
            f.write(f"{step},{returns.mean():.6f},{returns.std():.6f},{';'.join(map(str, lengths))},"
                    f"{';'.join(f'{r:.6f}' for r in returns)},{wall_time:.3f},{int(in_phase)}\n")  # fmt: skip
            f.flush()
            os.fsync(f.fileno())
        self.scalar("eval/return_mean", float(returns.mean()), step)

    def log_episode(self, info: dict[str, Any], step: int) -> None:
        """Training returns: real episodes and phase episodes (SnapshotReset's) apart."""
        if "episode" in info:
            self.scalar("charts/episodic_return", float(info["episode"]["r"]), step)
        if "phase_episode" in info:
            self.scalar("charts/phase_episodic_return", float(info["phase_episode"]["r"]), step)

    def scalar(self, name: str, value: float, step: int) -> None:
        if self.writer is not None:
            self.writer.add_scalar(name, value, step)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self._lock is not None:
            self._lock.close()  # releases the lock
            self._lock = None


def _lock_run(root: Path):
    """Hold ``root/.lock`` while this process trains there, so that a second process (a sweep
    started twice, a stray --resume) fails at once instead of writing into the same files.
    A POSIX record lock: the OS drops it when the process dies, so a killed run never leaves a
    stale lock; a process may re-take its own (a resume after an exception in the same process).
    """
    try:
        import fcntl
    except ImportError:  # not on POSIX: no lock
        return None
    handle = open(root / ".lock", "a+")
    try:
        fcntl.lockf(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        raise FileExistsError(f"{root} is being trained by another process right now") from None
    return handle


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def save_atomic(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------
# Env state in checkpoints (plain tensors and strings, so torch.load(weights_only=True) reads it)


_METHOD_WRAPPERS = (SnapshotReset, JumpStart)  # what make_train_env may put around the env


def env_state(env: gym.Env, obs: np.ndarray) -> dict[str, Any]:
    """The training env mid-episode: a snapshot of the env inside the method's wrapper, and the
    wrapper's own state."""
    wrapper = env if isinstance(env, _METHOD_WRAPPERS) else None
    snap = capture(wrapper.env if wrapper else env, observation=obs)
    return {
        "snapshot": {
            "fingerprint": json.dumps(snap.fingerprint.to_dict()),
            "state": torch.from_numpy(snap.state),
            "derived": torch.from_numpy(snap.derived),
            "observation": torch.from_numpy(np.asarray(snap.observation)),
            "elapsed_steps": snap.elapsed_steps,
            "rng_state": torch.frombuffer(bytearray(snap.rng_state), dtype=torch.uint8),
            "episode_return": snap.episode_return,
            "episode_length": snap.episode_length,
        },
        "wrapper": json.dumps(wrapper.state_dict()) if wrapper else None,
    }


def load_env_state(env: gym.Env, state: dict[str, Any]) -> np.ndarray:
    from snapshotrl.snapshot import EnvFingerprint

    s = state["snapshot"]
    snap = Snapshot(
        EnvFingerprint.from_dict(json.loads(s["fingerprint"])),
        s["state"].numpy(),
        s["derived"].numpy(),
        s["observation"].numpy(),
        int(s["elapsed_steps"]),
        bytes(s["rng_state"].numpy()),
        float(s["episode_return"]),
        int(s["episode_length"]),
    )
    inner = env.env if isinstance(env, _METHOD_WRAPPERS) else env
    obs, _ = restore(inner, snap)
    if isinstance(env, _METHOD_WRAPPERS):
        env.load_state_dict(json.loads(state["wrapper"]))
    return obs


def numpy_rng_state(rng: np.random.Generator) -> str:
    return json.dumps(rng.bit_generator.state)


def set_numpy_rng_state(rng: np.random.Generator, state: str) -> None:
    rng.bit_generator.state = json.loads(state)


class Progress:
    """A tqdm bar with SPS and the latest evaluation on a terminal; SPS in TensorBoard."""

    def __init__(self, total: int, initial: int, label: str, enabled: bool) -> None:
        self.initial, self.shown, self.started = initial, initial, time.perf_counter()
        self.bar = None
        if enabled and sys.stderr.isatty():
            try:
                from tqdm.auto import tqdm

                self.bar = tqdm(total=total, initial=initial, desc=label, unit="step", smoothing=0.05)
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
        self.shown = steps
        files.scalar("charts/SPS", sps, steps)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def now() -> float:
    return time.perf_counter()


# --------------------------------------------------------------------------------------
# Checkpoints of a whole run


class Checkpointer:
    """Saves and restores everything a run needs to go on as if it had never stopped.

    ``modules`` are the networks and optimizers (anything with ``state_dict``); the numpy and
    torch generators, the replay buffer (if any) and the training env's exact state go too.
    """

    def __init__(self, files: RunFiles, modules: dict[str, Any], np_rng: np.random.Generator,
                 generator: torch.Generator, buffer: ReplayBuffer | None = None,
                 extra: Callable[[], dict[str, Any]] | None = None) -> None:  # fmt: skip
        self.files, self.modules, self.np_rng = files, modules, np_rng
        self.generator, self.buffer, self.extra = generator, buffer, extra

    def save(self, step: int, wall_time: float, env: gym.Env, obs: np.ndarray) -> None:
        state = {
            "step": step, "wall_time": wall_time,
            "modules": {name: m.state_dict() for name, m in self.modules.items()},
            "numpy_rng": numpy_rng_state(self.np_rng), "torch_rng": torch.get_rng_state(),
            "generator": self.generator.get_state(), "env": env_state(env, obs),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
            "buffer": self.buffer.state_dict() if self.buffer is not None else None,
            "extra": self.extra() if self.extra is not None else None,
        }  # fmt: skip
        save_atomic(state, self.files.checkpoint)

    def load(self, env: gym.Env) -> tuple[int, float, np.ndarray, Any]:
        """(step, wall time, observation, extra) of the checkpoint, now restored."""
        state = torch.load(self.files.checkpoint, weights_only=True, map_location="cpu")
        for name, module in self.modules.items():
            module.load_state_dict(state["modules"][name])
        if self.buffer is not None:
            self.buffer.load_state_dict(state["buffer"])
        set_numpy_rng_state(self.np_rng, state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
        if state["cuda_rng"] and torch.cuda.is_available() and len(state["cuda_rng"]) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(state["cuda_rng"])  # TD3's and SAC's noise is drawn there
        self.generator.set_state(state["generator"])
        obs = load_env_state(env, state["env"])
        return int(state["step"]), float(state["wall_time"]), obs, state["extra"]


class Evaluations:
    """Evaluation every ``eval_every`` steps on the unchanged env, each step at most once.

    With ``model`` (step -> the model file's contents), the model of the best evaluation so
    far is kept in ``best_model.pt``: off-policy learners on Hopper and Walker2d often score
    far lower at the end of a run than at their best, and a teacher is wanted at its best.
    """

    def __init__(self, files: RunFiles, config: Any, policy: Callable[[np.ndarray], np.ndarray],
                 train_env: gym.Env, progress: Progress,
                 model: Callable[[int], dict[str, Any]] | None = None) -> None:  # fmt: skip
        self.files, self.config, self.policy = files, config, policy
        self.env = make_env(config.env_id, config.env_kwargs)  # never through SnapshotReset
        self.train_env, self.progress, self.model = train_env, progress, model
        done = files.evaluated_returns()  # after a resume: only those up to the checkpoint
        self.done = set(done)
        self.best = max(done.values(), default=-np.inf)

    def __call__(self, step: int, wall_time: float, final: bool = False) -> None:
        """Evaluate at multiples of ``eval_every``, and at the run's end (``final``) whatever
        its length, so that a run shorter than ``eval_every`` is still scored. A run extended
        later keeps that evaluation at its old end (off the grid, if the end was); the report
        compares runs on the steps they all share."""
        if (step % self.config.eval_every and not final) or step in self.done:
            return
        # The seeds depend on the step only, so a resumed run evaluates exactly as a whole one.
        returns, lengths = evaluate(self.policy, self.env, self.config.eval_episodes,
                                    seed=self.config.seed + 10_000 + step)  # fmt: skip
        in_phase = bool(getattr(self.train_env, "in_phase", False))
        self.files.log_evaluation(step, returns, lengths, wall_time, in_phase)
        self.done.add(step)
        self.progress.last_eval = float(returns.mean())
        if self.model is not None and returns.mean() > self.best:
            self.best = float(returns.mean())
            selected = (f"the best of the run's evaluations ({self.config.eval_episodes} episodes every "
                        f"{self.config.eval_every} steps): {self.best:.1f} at step {step} of the run")  # fmt: skip
            save_atomic({**self.model(step), "selected": selected}, self.files.best_model)

    def close(self) -> None:
        self.env.close()


def start_run(files: RunFiles, checkpointer: Checkpointer, env: gym.Env, seed: int, resume: bool):
    """(first step, wall time so far, observation, extra): fresh, or from the checkpoint."""
    if resume and files.checkpoint.exists():
        step, wall_time, obs, extra = checkpointer.load(env)
        files.drop_evaluations_after(step)
        files.open_writer(step)
        return step, wall_time, obs, extra
    if resume:
        files.drop_evaluations_after(-1)
    files.open_writer(0)
    obs, _ = env.reset(seed=seed)
    return 0, 0.0, obs, None


def model_header(algorithm: str, config: Any, obs_dim: int, act_dim: int, low: np.ndarray, high: np.ndarray,
                 steps: int, trained_from: str = "") -> dict[str, Any]:  # fmt: skip
    """What every saved model starts with: enough to check it against an env.

    ``steps`` counts every step the networks were trained for, those of a model they were
    started from (``trained_from``, its description) included.
    """
    return {"algorithm": algorithm, "env_id": config.env_id, "env_kwargs": json.dumps(config.env_kwargs),
            "obs_dim": obs_dim, "act_dim": act_dim, "low": torch.as_tensor(low), "high": torch.as_tensor(high),
            "steps": steps, "seed": config.seed, "trained_from": trained_from}  # fmt: skip


def load_initial_networks(path: str, algorithm: str, config: Any, networks: dict[str, torch.nn.Module]) -> tuple[int, str]:
    """Load ``networks`` from a saved model of the same algorithm and env, to fine-tune it.

    Returns the steps the model was trained for and a one-line description of it.
    """
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except FileNotFoundError:
        raise FileNotFoundError(f"init_from: no model at {path}") from None
    except Exception as error:
        raise ValueError(f"init_from: {path} is not a readable model ({type(error).__name__})") from None
    if not isinstance(saved, dict) or saved.get("algorithm") != algorithm:
        found = saved.get("algorithm") if isinstance(saved, dict) else type(saved).__name__
        raise ValueError(f"init_from: {path} holds a {found} model, not a {algorithm} one")
    if saved.get("env_id") != config.env_id:
        raise ValueError(f"init_from: {path} was trained on {saved.get('env_id')}, not {config.env_id}")
    for name, network in networks.items():
        try:
            network.load_state_dict(saved[name])
        except (KeyError, RuntimeError) as error:
            raise ValueError(f"init_from: {path} has no {name} that fits ({type(error).__name__})") from None
    steps = int(saved.get("steps", 0))
    earlier = saved.get("trained_from") or ""
    return steps, f"{path} ({steps} steps{'; ' + earlier if earlier else ''})"


def finish_run(files: RunFiles, evaluations: Evaluations, checkpointer: Checkpointer, progress: Progress,
               env: gym.Env, step: int, wall_time: float, obs: np.ndarray, model: dict[str, Any]) -> Path:  # fmt: skip
    """The last evaluation and checkpoint, the model file; everything closed. Returns the model's path."""
    evaluations(step, wall_time, final=True)
    checkpointer.save(step, wall_time, env, obs)
    save_atomic(model, files.model)
    _write_atomic(files.done, json.dumps({"steps": int(step), "total_timesteps": int(files.total_timesteps)}))
    for closable in (progress, evaluations, files, env):
        closable.close()
    return files.model


DONE_FILE = "done.json"  # written last by a run that got to its end; removed when it goes on


def run_finished(run_dir: str | os.PathLike) -> bool:
    """Whether the run in ``run_dir`` got to the end of its ``total_timesteps``.

    ``done.json`` says so (a resumed or extended run removes it until it finishes again). Runs
    without one (made before it existed, or a results folder without its ``*.pt`` files, as in
    a clone of this repo) count as finished when their last evaluation is at
    ``total_timesteps``: their record is whole, and there would be nothing to resume from.
    """
    root = Path(run_dir)
    try:
        config = json.loads((root / "config.json").read_text())
    except (OSError, ValueError):
        return False
    total = int(config.get("total_timesteps", -1))
    done = root / DONE_FILE
    if done.exists():
        try:
            return int(json.loads(done.read_text()).get("total_timesteps", -2)) == total
        except (OSError, ValueError):
            return False
    if not (root / "evaluations.csv").exists():
        return False
    with open(root / "evaluations.csv") as f:
        rows = list(csv.DictReader(f))
    return bool(rows) and int(rows[-1]["step"]) >= total
