"""One run: config -> teacher's snapshots -> training env -> algorithm -> curves on disk."""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import importlib.util
import os
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from . import builtin
from .algos import config as algo_config
from .algos.config import ALGORITHMS, make_config
from .dataset import SnapshotDataset, collect
from .errors import MissingDependencyError
from .runs import SOURCE_FILE_KEYS, RunDir, run_name
from .teachers import load_teacher
from .wrappers import method_settings

__all__ = ["ALGORITHMS", "algorithm", "collection_seed", "make_config", "run"]


def algorithm(name: str):
    """(config class, train function) of an algorithm."""
    config_type = algo_config.config_type(name)  # an unknown name fails here
    module = importlib.import_module(f"snapshotrl.algos.{name}")
    return config_type, module.train


def collection_seed(run_seed: int) -> int:
    """The seed a run collects its teacher's snapshots with: a fresh dataset per run seed,
    as the paper does, and never the seed the run itself trains with."""
    return 1_000_000 + int(run_seed)


def prepare_snapshots(
    config: Any,
    teacher: str | None,
    snapshots: str | None,
    run_dir: Path,
    episodes: int = 10,
    every: int = 10,
) -> SnapshotDataset | None:
    """The run's dataset: given (``snapshots``), kept from an earlier start, or collected now."""
    settings = method_settings(config.method, config.clusters, config.truncate)
    if settings is None or not settings.get("snapshots"):
        return None
    kept = RunDir(run_dir).snapshots  # every run keeps the dataset it trains with
    if kept.exists():  # a resumed run goes on with the dataset it started with
        if snapshots is not None and Path(snapshots).read_bytes() != kept.read_bytes():
            raise ValueError(
                f"{run_dir} was started with other snapshots than {snapshots}; "
                f"resume without --snapshots (it keeps its own, {kept})"
            )
        return SnapshotDataset.load(kept)
    run_dir.mkdir(parents=True, exist_ok=True)
    if snapshots is not None:
        dataset = SnapshotDataset.load(snapshots)
        dataset.save(kept)
        return dataset
    if teacher is None:
        raise ValueError(f"method {config.method!r} needs --teacher or --snapshots")
    loaded = load_teacher(teacher, env_id=config.env_id, algorithm=algo_config.algorithm_of(config))
    env = gym.make(config.env_id, **config.env_kwargs)
    loaded.check_env(env)
    dataset = collect(
        env,
        loaded.policy,
        episodes=episodes,
        every=every,
        value_fn=loaded.value,
        seed=collection_seed(config.seed),
    )
    dataset.metadata["collection"]["teacher"] = loaded.source  # a built-in one by its full name
    dataset.save(kept)
    return dataset


def sources_record(
    config: Any, teacher: str | None, snapshots: str | None, dataset: SnapshotDataset | None
) -> dict[str, Any]:
    """What ``sources.json`` says: which teacher (and its card's score) or dataset a run learned
    from, for reports and for the sweep's check that a run on disk is the one it wants.
    ``requested_teacher`` is the source as given, ``teacher`` the one used: a built-in teacher
    by its full name (``builtin`` asked for by a PPO student: ``builtin:ppo`` where shipped)."""
    env_id = config.env_id
    record: dict[str, Any] = {
        "requested_teacher": teacher,
        "teacher": teacher,
        "snapshots": snapshots,
    }
    if teacher is not None:
        with contextlib.suppress(ValueError):  # not shipped: the run fails on loading it
            record["teacher"] = builtin.resolve(teacher, env_id, algo_config.algorithm_of(config))
    for source, value in (("teacher", teacher), ("snapshots", snapshots)):
        if value is not None and Path(value).is_file():  # relative paths mean other files elsewhere
            record[SOURCE_FILE_KEYS[source]] = str(Path(value).resolve())
    if dataset is not None:
        collection = dataset.metadata.get("collection", {})
        record["teacher"] = collection.get("teacher", teacher)
        record["teacher_episode_return"] = float(dataset.episode_returns.mean())
        # The env steps of the teacher's collection episodes, taken once before training: what
        # a count of all env steps adds to the student's (report --x all-steps).
        record["teacher_env_steps"] = int(dataset.episode_lengths.sum())
    if teacher is not None:
        try:
            card = (
                load_teacher(
                    teacher, env_id=env_id, algorithm=algo_config.algorithm_of(config)
                ).card
                or {}
            )
        except Exception:  # a teacher given only through --snapshots, or one that moved
            card = {}
        if "eval_return_mean" in card:
            record["teacher_card_return"] = float(card["eval_return_mean"])
    return record


def run(
    algo: str,
    settings: dict[str, Any],
    *,
    teacher: str | None = None,
    snapshots: str | None = None,
    out: str = "runs",
    resume: bool = False,
    tag: str = "",
) -> Path:
    """Train one run; its files go to ``out/<env>__<algo>__<method>__seed<seed>[__<tag>]/``.

    The snapshot methods train from ``snapshots`` (a dataset file) or from a dataset collected
    from ``teacher`` (kept in the run's directory); ``jsrl`` needs ``teacher`` itself, whose
    policy plays the roll-ins.
    """
    _, train = algorithm(algo)
    config = make_config(algo, settings)
    method = method_settings(config.method)  # an unknown method fails here
    run_dir = Path(out) / run_name(config.env_id, algo, config.method, config.seed, tag)
    config = dataclasses.replace(config, out=str(run_dir))
    files = RunDir(run_dir)
    files.refuse_unless_resuming(resume)  # before collecting anything into it
    check_can_start(config, algo, run_dir)
    created = not run_dir.exists()
    lock = files.lock()  # before anything is written into it
    try:
        dataset, policy = _sources(config, method, teacher, snapshots, files, resume)
        train(config, dataset, resume=resume, teacher=policy)
    except BaseException:
        if created and not files.exists():  # a start that failed leaves nothing behind
            shutil.rmtree(run_dir, ignore_errors=True)
        raise
    finally:
        if lock is not None:
            lock.close()
    return run_dir


def check_can_start(config: Any, algo: str, run_dir: Path) -> None:
    """Everything about a run that can be checked before its directory is touched."""
    from .algos.envs import check_device, require_box_actions

    with gym.make(config.env_id, **config.env_kwargs) as env:
        require_box_actions(env, algo)
        if getattr(config, "init_buffer", ""):  # read again by the run: a few MB
            from .algos.buffer import read_sample

            dims = (int(np.prod(env.observation_space.shape)), int(np.prod(env.action_space.shape)))
            read_sample(config.init_buffer, config.env_id, *dims)
    check_device(config.device)
    if config.track and importlib.util.find_spec("wandb") is None:
        raise MissingDependencyError("--track needs Weights & Biases: pip install wandb")
    for folder in (run_dir, *run_dir.parents):
        if folder.exists():
            if not folder.is_dir():
                raise NotADirectoryError(f"cannot put a run in {run_dir}: {folder} is a file")
            if not os.access(folder, os.W_OK):
                raise PermissionError(f"cannot put a run in {run_dir}: {folder} is not writable")
            break


def _sources(
    config: Any,
    method: dict[str, Any] | None,
    teacher: str | None,
    snapshots: str | None,
    files: RunDir,
    resume: bool,
) -> tuple[SnapshotDataset | None, Any]:
    """The run's dataset and (jsrl) the teacher's policy, checked; sources.json written."""
    run_dir = files.root
    uses_teacher = method is not None and (method.get("jump_start") or method.get("snapshots"))
    kept = files.read_sources()
    # A dataset (given now, or when the run started) stands in for the teacher: then the
    # teacher is not what the run learns from, and a resume need not repeat it.
    from_dataset = snapshots is not None or kept.get("snapshots") is not None
    if uses_teacher and resume and not from_dataset and kept:
        before, now = builtin.recorded_teacher(kept), teacher
        if builtin.parse_builtin(before) is not None and builtin.parse_builtin(teacher) is not None:
            now = builtin.resolve(teacher, config.env_id, algo_config.algorithm_of(config))
        if before != now:
            raise ValueError(
                f"{run_dir} was started with teacher {before!r}, not {now!r}: "
                "resume it with that one"
            )
    dataset = prepare_snapshots(config, teacher, snapshots, run_dir)
    if dataset is not None:
        dataset.check_compatible(gym.make(config.env_id, **config.env_kwargs))
    policy = None
    if method is not None and method.get("jump_start"):
        if teacher is None:
            raise ValueError(
                f"method {config.method!r} needs --teacher (its policy plays the roll-ins)"
            )
        loaded = load_teacher(
            teacher, env_id=config.env_id, algorithm=algo_config.algorithm_of(config)
        )
        loaded.check_env(gym.make(config.env_id, **config.env_kwargs))
        policy = loaded.policy
        from .algos.envs import make_train_env

        make_train_env(
            config, None, policy
        ).close()  # bad jsrl settings fail here, before the run's files exist
    if method is not None and (dataset is not None or policy is not None) and not (resume and kept):
        # a resume keeps what the run started from
        files.write_sources(sources_record(config, teacher, snapshots, dataset))
    return dataset, policy
