"""One run: config -> teacher's snapshots -> training env -> algorithm -> curves on disk."""

from __future__ import annotations

import dataclasses
import numbers
from pathlib import Path
from typing import Any

import gymnasium as gym

from .dataset import SnapshotDataset, collect
from .teachers import load_teacher
from .wrappers import method_settings

ALGORITHMS = ("td3", "sac", "ppo")


def algorithm(name: str):
    """(config class, train function) of an algorithm."""
    if name == "td3":
        from .algos import td3

        return td3.TD3Config, td3.train
    if name == "sac":
        from .algos import sac

        return sac.SACConfig, sac.train
    if name == "ppo":
        from .algos import ppo

        return ppo.PPOConfig, ppo.train
    raise ValueError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")


def collection_seed(run_seed: int) -> int:
    """The seed a run collects its teacher's snapshots with: a fresh dataset per run seed,
    as the paper does, and never the seed the run itself trains with."""
    return 1_000_000 + int(run_seed)


# Counts that may be 0 (a seed, no warm-up, the default roll-in, torch's own thread count, no
# snapshot phase); every other integer setting is a positive count.
MAY_BE_ZERO = {"seed", "learning_starts", "jsrl_horizon", "threads", "phase_steps"}


def checked_settings(config_type: type, algo: str, settings: dict[str, Any]) -> dict[str, Any]:
    """``settings`` checked against the fields of ``config_type``: unknown names, values of the
    wrong type and counts out of range are one-line errors, so a sweep refuses them before it
    starts rather than in each run. Integral floats become ints (``1e5`` in a TOML file, or a
    JSON value on the command line, is 100000 steps)."""
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    unknown = set(settings) - set(fields)
    if unknown:
        raise ValueError(f"{algo} has no setting {', '.join(sorted(unknown))}")
    checked = dict(settings)
    for name, value in settings.items():
        kind = str(fields[name].type)
        if kind == "int":
            if isinstance(value, numbers.Real) and not isinstance(value, bool) and float(value).is_integer():
                value = checked[name] = int(value)  # 3e5, or a numpy integer
            if not isinstance(value, int) or isinstance(value, bool):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            if value < (0 if name in MAY_BE_ZERO else 1):
                raise ValueError(f"{name} must be {'at least 0' if name in MAY_BE_ZERO else 'a positive integer'}, got {value}")
        elif kind == "float":
            if not isinstance(value, numbers.Real) or isinstance(value, bool):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not isinstance(value, (int, float)):
                checked[name] = float(value)  # a numpy float: plain, for config.json
        elif kind == "bool" and not isinstance(value, bool):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        elif kind == "str" and not isinstance(value, str):
            raise ValueError(f"{name} must be a string, got {value!r}")
        elif kind.startswith("dict") and not isinstance(value, dict):
            raise ValueError(f"{name} must be a table of keyword arguments, got {value!r}")
    return checked


def make_config(config_type: type, algo: str, settings: dict[str, Any]) -> Any:
    """``config_type(**settings)``, with a one-line error for a setting the algorithm lacks or
    a value it cannot take (see :func:`checked_settings`)."""
    return config_type(**checked_settings(config_type, algo, settings))


def run_name(env_id: str, algo: str, method: str, seed: int) -> str:
    """A run's directory name; a namespaced env id (``phys2d/Pendulum-v0``) stays one folder."""
    return f"{env_id.replace('/', '-')}__{algo}__{method}__seed{seed}"


def prepare_snapshots(config: Any, teacher: str | None, snapshots: str | None, run_dir: Path,
                      episodes: int = 10, every: int = 10) -> SnapshotDataset | None:  # fmt: skip
    """The run's dataset: given (``snapshots``), kept from an earlier start, or collected now."""
    settings = method_settings(config.method, config.clusters, config.truncate)
    if settings is None or not settings.get("snapshots"):
        return None
    kept = run_dir / "snapshots.npz"  # every run keeps the dataset it trains with
    if kept.exists():  # a resumed run goes on with the dataset it started with
        if snapshots is not None and Path(snapshots).read_bytes() != kept.read_bytes():
            raise ValueError(f"{run_dir} was started with other snapshots than {snapshots}; "
                             f"resume without --snapshots (it keeps its own, {kept})")  # fmt: skip
        return SnapshotDataset.load(kept)
    run_dir.mkdir(parents=True, exist_ok=True)
    if snapshots is not None:
        dataset = SnapshotDataset.load(snapshots)
        dataset.save(kept)
        return dataset
    if teacher is None:
        raise ValueError(f"method {config.method!r} needs --teacher or --snapshots")
    loaded = load_teacher(teacher, env_id=config.env_id)
    env = gym.make(config.env_id, **config.env_kwargs)
    loaded.check_env(env)
    dataset = collect(env, loaded.policy, episodes=episodes, every=every, value_fn=loaded.value,
                      seed=collection_seed(config.seed))  # fmt: skip
    dataset.metadata["collection"]["teacher"] = str(teacher)
    dataset.save(kept)
    return dataset


def write_sources(run_dir: Path, env_id: str, teacher: str | None, snapshots: str | None, dataset: SnapshotDataset | None) -> None:
    """``sources.json``: which teacher (and its card's score) or dataset a run learned from, for reports."""
    import json

    record: dict[str, Any] = {"requested_teacher": teacher, "teacher": teacher, "snapshots": snapshots}
    for key, value in (("requested_teacher_file", teacher), ("snapshots_file", snapshots)):
        if value is not None and Path(value).is_file():  # relative paths mean other files elsewhere
            record[key] = str(Path(value).resolve())
    if dataset is not None:
        collection = dataset.metadata.get("collection", {})
        record["teacher"] = collection.get("teacher", teacher)
        record["teacher_episode_return"] = float(dataset.episode_returns.mean())
    if teacher is not None:
        try:
            card = load_teacher(teacher, env_id=env_id).card or {}
        except Exception:  # a teacher given only through --snapshots, or one that moved
            card = {}
        if "eval_return_mean" in card:
            record["teacher_card_return"] = float(card["eval_return_mean"])
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "sources.json").write_text(json.dumps(record, indent=2))


def _read_sources(run_dir: Path) -> dict[str, Any]:
    import json

    try:
        return json.loads((run_dir / "sources.json").read_text())
    except (OSError, ValueError):
        return {}


def run(algo: str, settings: dict[str, Any], *, teacher: str | None = None, snapshots: str | None = None,
        out: str = "runs", resume: bool = False, tag: str = "") -> Path:  # fmt: skip
    """Train one run; its files go to ``out/<env>__<algo>__<method>__seed<seed>[__<tag>]/``.

    The snapshot methods train from ``snapshots`` (a dataset file) or from a dataset collected
    from ``teacher`` (kept in the run's directory); ``jsrl`` needs ``teacher`` itself, whose
    policy plays the roll-ins.
    """
    config_type, train = algorithm(algo)
    config = make_config(config_type, algo, settings)
    method = method_settings(config.method)  # an unknown method fails here
    run_dir = Path(out) / (run_name(config.env_id, algo, config.method, config.seed) + (f"__{tag}" if tag else ""))
    config = dataclasses.replace(config, out=str(run_dir))
    if (run_dir / "config.json").exists() and not resume:  # before collecting anything into it
        raise FileExistsError(f"{run_dir} already holds a run; pass --resume to continue it or choose another --out")
    uses_teacher = method is not None and (method.get("jump_start") or method.get("snapshots"))
    kept = _read_sources(run_dir)
    # A dataset (given now, or when the run started) stands in for the teacher: then the
    # teacher is not what the run learns from, and a resume need not repeat it.
    from_dataset = snapshots is not None or kept.get("snapshots") is not None
    if uses_teacher and resume and not from_dataset and kept.get("requested_teacher", teacher) != teacher:
        raise ValueError(f"{run_dir} was started with teacher {kept['requested_teacher']!r}, not {teacher!r}: "
                         "resume it with that one")  # fmt: skip
    dataset = prepare_snapshots(config, teacher, snapshots, run_dir)
    if dataset is not None:
        dataset.check_compatible(gym.make(config.env_id, **config.env_kwargs))
    policy = None
    if method is not None and method.get("jump_start"):
        if teacher is None:
            raise ValueError(f"method {config.method!r} needs --teacher (its policy plays the roll-ins)")
        loaded = load_teacher(teacher, env_id=config.env_id)
        loaded.check_env(gym.make(config.env_id, **config.env_kwargs))
        policy = loaded.policy
        from .algos.common import make_train_env

        make_train_env(config, None, policy).close()  # bad jsrl settings fail here, before the run's files exist
    if method is not None and (dataset is not None or policy is not None) and not (resume and kept):
        write_sources(run_dir, config.env_id, teacher, snapshots, dataset)  # a resume keeps what the run started from
    train(config, dataset, resume=resume, teacher=policy)
    return run_dir
