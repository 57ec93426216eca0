"""Checkpoints: everything a run needs to go on as if it had never stopped, and model files.

Checkpoints hold plain tensors and strings only, so ``torch.load(weights_only=True)`` reads
them: the networks and optimizers, the numpy and torch generators, the replay buffer, and the
training env's exact state (a snapshot of the env inside the method's wrapper, and the
wrapper's own state).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from snapshotrl.snapshot import EnvFingerprint, Snapshot, capture, restore

from .buffer import ReplayBuffer
from .envs import method_wrapper


def save_atomic(obj: Any, path: str | os.PathLike) -> None:
    """``torch.save`` that replaces ``path`` in one step: a kill never leaves half a file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    except BaseException:  # a full disk, say: the old file stays, and no half-written one beside it
        tmp.unlink(missing_ok=True)
        raise


def env_state(env: gym.Env, obs: np.ndarray) -> dict[str, Any]:
    """The training env mid-episode: a snapshot of the env inside the method's wrapper, and the
    wrapper's own state."""
    wrapper = method_wrapper(env)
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
    """Put the training env back as :func:`env_state` found it; returns its observation."""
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
    wrapper = method_wrapper(env)
    obs, _ = restore(wrapper.env if wrapper else env, snap)
    if wrapper is not None:
        wrapper.load_state_dict(json.loads(state["wrapper"]))
    return obs


class Checkpointer:
    """Saves and restores a whole run to and from its ``checkpoint.pt``.

    ``modules`` are the networks and optimizers (anything with ``state_dict``); the numpy and
    torch generators, the replay buffer (if any), the training env's exact state and
    ``extra()`` (an algorithm's own state, plain values) go too.
    """

    def __init__(
        self,
        path: Path,
        modules: dict[str, Any],
        np_rng: np.random.Generator,
        generator: torch.Generator,
        buffer: ReplayBuffer | None = None,
        extra: Callable[[], dict[str, Any]] | None = None,
    ) -> None:
        self.path, self.modules, self.np_rng = Path(path), modules, np_rng
        self.generator, self.buffer, self.extra = generator, buffer, extra

    def exists(self) -> bool:
        return self.path.exists()

    def save(self, step: int, wall_time: float, env: gym.Env, obs: np.ndarray) -> None:
        state = {
            "step": step,
            "wall_time": wall_time,
            "modules": {name: m.state_dict() for name, m in self.modules.items()},
            "numpy_rng": json.dumps(self.np_rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "generator": self.generator.get_state(),
            "env": env_state(env, obs),
            "cuda_rng": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
            "buffer": self.buffer.state_dict() if self.buffer is not None else None,
            "extra": self.extra() if self.extra is not None else None,
        }
        save_atomic(state, self.path)

    def load(self, env: gym.Env) -> tuple[int, float, np.ndarray, Any]:
        """(step, wall time, observation, extra) of the checkpoint, now restored."""
        state = torch.load(self.path, weights_only=True, map_location="cpu")
        for name, module in self.modules.items():
            module.load_state_dict(state["modules"][name])
        if self.buffer is not None:
            self.buffer.load_state_dict(state["buffer"])
        self.np_rng.bit_generator.state = json.loads(state["numpy_rng"])
        torch.set_rng_state(state["torch_rng"])
        if (
            state["cuda_rng"]
            and torch.cuda.is_available()
            and len(state["cuda_rng"]) == torch.cuda.device_count()
        ):
            torch.cuda.set_rng_state_all(state["cuda_rng"])  # TD3's and SAC's noise is drawn there
        self.generator.set_state(state["generator"])
        obs = load_env_state(env, state["env"])
        return int(state["step"]), float(state["wall_time"]), obs, state["extra"]


# --------------------------------------------------------------------------------------
# Model files


def model_header(
    algorithm: str,
    config: Any,
    obs_dim: int,
    act_dim: int,
    low: np.ndarray,
    high: np.ndarray,
    steps: int,
    trained_from: str = "",
) -> dict[str, Any]:
    """What every saved model starts with: enough to check it against an env.

    ``steps`` counts every step the networks were trained for, those of a model they were
    started from (``trained_from``, its description) included.
    """
    return {
        "algorithm": algorithm,
        "env_id": config.env_id,
        "env_kwargs": json.dumps(config.env_kwargs),
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "low": torch.as_tensor(low),
        "high": torch.as_tensor(high),
        "steps": steps,
        "seed": config.seed,
        "trained_from": trained_from,
    }


def saved_tensor(path: str, name: str) -> torch.Tensor | None:
    """One entry of a saved model (``log_alpha`` of a SAC model), or None if it has none."""
    saved = torch.load(path, weights_only=True, map_location="cpu")
    value = saved.get(name) if isinstance(saved, dict) else None
    return value if isinstance(value, torch.Tensor) else None


def load_initial_networks(
    path: str, algorithm: str, config: Any, networks: dict[str, torch.nn.Module]
) -> tuple[int, str]:
    """Load ``networks`` from a saved model of the same algorithm and env, to fine-tune it.

    Returns the steps the model was trained for and a one-line description of it.
    """
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except FileNotFoundError:
        raise FileNotFoundError(f"init_from: no model at {path}") from None
    except Exception as error:
        raise ValueError(
            f"init_from: {path} is not a readable model ({type(error).__name__})"
        ) from None
    if not isinstance(saved, dict) or saved.get("algorithm") != algorithm:
        found = saved.get("algorithm") if isinstance(saved, dict) else type(saved).__name__
        raise ValueError(f"init_from: {path} holds a {found} model, not a {algorithm} one")
    if saved.get("env_id") != config.env_id:
        raise ValueError(
            f"init_from: {path} was trained on {saved.get('env_id')}, not {config.env_id}"
        )
    for name, network in networks.items():
        try:
            network.load_state_dict(saved[name])
        except (KeyError, RuntimeError) as error:
            raise ValueError(
                f"init_from: {path} has no {name} that fits ({type(error).__name__})"
            ) from None
    return trained_from(path, saved)


def trained_from(path: str, saved: dict[str, Any]) -> tuple[int, str]:
    """(steps, a one-line history) of the model ``saved``, read from ``path``, that a run
    started from: what the run's own models add their steps to and record."""
    steps = int(saved.get("steps", 0))
    earlier = saved.get("trained_from") or ""
    return steps, f"{path} ({steps} steps{'; ' + earlier if earlier else ''})"
