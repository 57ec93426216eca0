"""The envs of a run: the unchanged env, and the training env the method builds around it."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from snapshotrl.dataset import SnapshotDataset
from snapshotrl.wrappers import JumpStart, SnapshotReset, method_settings

METHOD_WRAPPERS = (SnapshotReset, JumpStart)  # what make_train_env may put around the env


def make_env(env_id: str, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """The unchanged env, with episode statistics (inside any SnapshotReset put around it)."""
    return gym.wrappers.RecordEpisodeStatistics(gym.make(env_id, **(env_kwargs or {})))


def make_train_env(
    config: Any,
    dataset: SnapshotDataset | None,
    teacher: Callable[[np.ndarray], np.ndarray] | None = None,
) -> gym.Env:
    """The training env of ``config.method``: the method only changes how this env is built.

    ``dataset`` is the teacher's snapshots (the snapshot methods), ``teacher`` its policy (jsrl).
    """
    env = make_env(config.env_id, config.env_kwargs)
    settings = method_settings(
        config.method,
        config.clusters,
        config.truncate,
        (config.mix_from, config.mix_to),
        config.stall_window,
    )
    if settings is None:
        return env
    if settings.get("jump_start"):
        if teacher is None:
            raise ValueError(f"method {config.method!r} needs a teacher policy")
        return JumpStart(
            env,
            teacher,
            horizon=config.jsrl_horizon or None,
            stages=config.jsrl_stages,
            phase_steps=config.phase_steps,
            curriculum=config.jsrl_curriculum,
            tolerance=config.jsrl_tolerance,
            teacher_samples=config.jsrl_teacher_samples,
        )
    if settings["snapshots"] and dataset is None:
        raise ValueError(f"method {config.method!r} needs a snapshot dataset")
    return SnapshotReset(
        env,
        dataset if settings["snapshots"] else None,
        clusters=settings["clusters"],
        truncate=settings["truncate"],
        phase_steps=config.phase_steps,
        seed=config.seed,
        fresh_time_limit=settings.get("fresh_time_limit", False),
        plain_reset_prob=settings.get("plain_reset_prob", 0.0),
        stall_window=settings.get("stall_window"),
    )


def require_box_actions(env: gym.Env, algo: str) -> None:
    """TD3, SAC and PPO here act in continuous (Box) action spaces: refuse others in one line."""
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(
            f"{algo} needs a continuous (Box) action space; {env.spec.id if env.spec else env} has "
            f"{env.action_space}"
        )


def check_device(device: str) -> None:
    """Refuse a torch device this machine does not have, before a run's files exist."""
    import torch

    try:
        kind = torch.device(device).type
    except RuntimeError:
        raise ValueError(
            f"device {device!r} is not a torch device (cpu, cuda, cuda:1, ...)"
        ) from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"device {device!r}: this torch ({torch.__version__}) sees no CUDA GPU; use --device cpu"
        )


def method_wrapper(env: gym.Env) -> SnapshotReset | JumpStart | None:
    """The method's wrapper of a training env, if it has one."""
    return env if isinstance(env, METHOD_WRAPPERS) else None


def teacher_transitions(reset_info: dict[str, Any]) -> list[tuple]:
    """The teacher's transitions that a reset played (jsrl's roll-in), for an off-policy
    learner's replay buffer: ``(obs, action, reward, next_obs, terminated, truncated)`` each."""
    return reset_info.get("jump_start", {}).get("transitions", [])


def teacher_steps(env: gym.Env) -> int:
    """The env steps the teacher has taken online so far (jsrl's roll-ins; 0 for the others)."""
    return int(getattr(method_wrapper(env), "teacher_steps", 0))


def store_teacher_transitions(reset_info: dict[str, Any], buffer: Any) -> None:
    """Put a reset's teacher transitions (jsrl's roll-in) in an off-policy learner's buffer,
    bootstrapped through truncation as the learner's own transitions are."""
    for obs, action, reward, next_obs, terminated, _ in teacher_transitions(reset_info):
        buffer.add(obs, action, reward, next_obs, float(terminated))
