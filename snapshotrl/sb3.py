"""S3RL with Stable-Baselines3 on several envs: ``make_vec_env`` builds the SB3 ``VecEnv``.

>>> import snapshotrl.sb3                                               # doctest: +SKIP
>>> venv = snapshotrl.sb3.make_vec_env("Hopper-v4", 4, ds, seed=0)      # doctest: +SKIP
>>> model = stable_baselines3.SAC("MlpPolicy", venv).learn(300_000)     # doctest: +SKIP

Each sub-env is ``SnapshotReset(Monitor(gym.make(env_id)), dataset, ...)``: SB3's ``Monitor``
*inside* the wrapper, so that SB3 adds none outside it and the statistics SB3 logs
(``ep_rew_mean``, ``ep_info_buffer``, from ``info["episode"]``) count real episodes only; the
snapshot phase's short episodes go to ``info["phase_episode"]``. (The Monitor's own CSV file
and ``get_episode_rewards()`` see every episode, the phase's too.) The sub-envs split ``phase_steps`` between them as
:func:`snapshotrl.make_vector_env` does, and sub-env ``i`` samples its snapshots with seed
``seed + i``. Needs stable-baselines3 (``pip install stable-baselines3``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym

from .dataset import SnapshotDataset
from .errors import MissingDependencyError
from .wrappers import SnapshotReset, phase_shares

__all__ = ["make_vec_env"]


def make_vec_env(
    env_id: str | Callable[[], gym.Env],
    n_envs: int,
    dataset: SnapshotDataset | None,
    *,
    seed: int = 0,
    vec_env_cls: type | None = None,
    phase_steps: int = 100_000,
    env_kwargs: dict[str, Any] | None = None,
    monitor_dir: str | None = None,
    **snapshot_reset_kwargs: Any,
):
    """An SB3 ``VecEnv`` of ``n_envs`` sub-envs, each in its own :class:`SnapshotReset`.

    Args:
        env_id: an env id, or a function that builds the env.
        vec_env_cls: ``DummyVecEnv`` (the default) or ``SubprocVecEnv``.
        monitor_dir: where SB3's ``Monitor`` writes its CSV files (none by default).
        snapshot_reset_kwargs: ``clusters``, ``truncate``, ``plain_reset_prob``,
            ``stall_window``, as for :class:`SnapshotReset`.
    """
    try:
        from stable_baselines3.common.monitor import Monitor
        from stable_baselines3.common.vec_env import DummyVecEnv
    except ImportError:
        raise MissingDependencyError(
            "snapshotrl.sb3 needs stable-baselines3: pip install stable-baselines3"
        ) from None
    shares = phase_shares(phase_steps, n_envs)

    def sub_env(i: int) -> Callable[[], gym.Env]:
        def build() -> gym.Env:
            env = env_id() if callable(env_id) else gym.make(env_id, **(env_kwargs or {}))
            path = None if monitor_dir is None else f"{monitor_dir}/{i}"
            return SnapshotReset(
                Monitor(env, path),
                dataset,
                phase_steps=shares[i],
                seed=seed + i,
                **snapshot_reset_kwargs,
            )

        return build

    vec_env = (vec_env_cls or DummyVecEnv)([sub_env(i) for i in range(n_envs)])
    vec_env.seed(seed)
    return vec_env
