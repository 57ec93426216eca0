"""From runs on disk to score matrices: runs, their variants, the references that normalise them."""

from __future__ import annotations

import json
import os
import re
import sys
from collections import defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..algos.config import ALGORITHMS, config_type, named_settings
from ..builtin import builtin_source, builtin_teachers, recorded_teacher
from ..runs import RunDir
from ..sweep import tag_parts, variant_tag
from ..wrappers import METHODS
from .stats import final_score

RANDOM_EPISODES = 100
X_AXES = ("student-steps", "all-steps")  # what a report's steps count
HEADLINE = (
    "baseline",
    "s3rl",
    "s3rl+mix",
    "s3rl+stall",
    "jsrl",
    "srl",
)  # the untagged methods of the main figures, in this order
# The methods that mix plain starts into the phase (a chance, or on the student's stalls),
# and the method they change.
MIXED, MIXED_AGAINST = ("s3rl+mix", "s3rl+stall"), "s3rl"


# --------------------------------------------------------------------------------------
# Runs on disk


@dataclass(frozen=True)
class Variant:
    """A method and the settings that tell its runs from the method's other runs.

    Two variants are the same when their method and parts are; ``settings`` says what each
    part stands for (``{"clusters": 3}`` for ``K3``; ``"teacher"``, ``"snapshots"`` for a
    teacher or dataset other than the built-in one).

    >>> Variant("s3rl").name, Variant("s3rl", ("K3", "T50"), {"clusters": 3, "truncate": 50}).name
    ('s3rl', 's3rl [K3, T50]')
    >>> Variant("s3rl", ("K3",), {"clusters": 3}).varies_only("clusters"), Variant("s3rl").varies_only("clusters")
    (True, True)
    """

    method: str
    parts: tuple[
        str, ...
    ] = ()  # the parts of its variant tag that tell it apart, e.g. ("K3", "T50")
    settings: dict[str, Any] = field(
        default_factory=dict, compare=False
    )  # setting -> value, one per part

    @property
    def name(self) -> str:
        """What figures and tables call it (``s3rl``, ``s3rl [K3]``, ``s3rl [K3, T50]``)."""
        return self.method + (f" [{', '.join(self.parts)}]" if self.parts else "")

    def varies_only(self, *settings: str) -> bool:
        """Whether nothing but ``settings`` (or nothing at all) tells it from its method's defaults."""
        return len(self.settings) == len(self.parts) and all(k in settings for k in self.settings)


@dataclass
class Run:
    """One run: what it was (from config.json and its directory's name) and its evaluations."""

    path: Path
    env_id: str
    algo: str
    method: str
    seed: int
    tag: str  # the sweep's variant tag ("" for defaults), e.g. "K3__T50"
    config: dict[str, Any]
    steps: np.ndarray
    returns: np.ndarray  # mean return of each evaluation
    sources: dict[str, Any] = field(default_factory=dict)
    finished: bool = False  # it got to its total_timesteps (done.json; see RunDir.finished)
    # The teacher's env steps by each evaluation: online (jsrl's roll-ins) plus its collection
    # episodes before training (the snapshot methods'); None where not known.
    teacher_steps: np.ndarray | None = None
    # How its phase's steps went (done.json; RunDir.phase_split); None where not recorded.
    phase: dict[str, int] | None = None
    # The return of the teacher it learned from (see _teacher_return); None where not known.
    teacher_return: float | None = None

    # What tells it from the other runs of its method (find_runs sets it; by default: nothing).
    kind: Variant | None = None

    def __post_init__(self) -> None:
        if self.kind is None:
            self.kind = Variant(self.method)

    @property
    def variant(self) -> str:
        """Its variant's name: what figures and tables call it (``s3rl``, ``s3rl [K3]``)."""
        return self.kind.name


def _settings_of_parts(
    algo: str, settings: dict[str, Any], teacher: str | None, snapshots: str | None
) -> dict[str, tuple[str, Any]]:
    """Each part of a run's variant tag -> the (setting, value) it stands for: variant_tag, asked
    about one setting at a time, says which part is whose."""
    alone = {k: settings[k] for k in ("method", "env_id") if k in settings}
    parts: dict[str, tuple[str, Any]] = {}
    for key, value in settings.items():
        for part in tag_parts(variant_tag(algo, {**alone, key: value})):
            parts[part] = (key, value)
    for part in tag_parts(variant_tag(algo, alone, teacher=teacher)):
        parts[part] = ("teacher", teacher)
    for part in tag_parts(variant_tag(algo, alone, snapshots=snapshots)):
        parts[part] = ("snapshots", snapshots)
    return parts


def _read_run(run_dir: RunDir, config: dict[str, Any]) -> tuple[Run, dict[str, tuple[str, Any]]]:
    """The run in ``run_dir``, and what each part of its tag stands for."""
    steps, returns, _ = run_dir.curve()
    sources = run_dir.read_sources()
    # The variant comes from what the run *is* (its config), not from its directory's name.
    settings = {k: v for k, v in config.items() if k != "algorithm"}
    snapshots = sources.get("snapshots")
    # A built-in teacher by what it was (plain "builtin" means another for PPO once PPO has
    # one); with a dataset given, the teacher asked for changes nothing and is kept as it was.
    teacher = (
        sources.get("requested_teacher", sources.get("teacher"))
        if snapshots is not None
        else recorded_teacher(sources)
    )
    tag = variant_tag(config["algorithm"], settings, teacher, snapshots)
    online, collection = run_dir.teacher_steps(), _collection_steps(run_dir, sources, config)
    teacher_steps = (
        None
        if online is None or collection is None
        else np.array(online, dtype=np.int64)[: len(steps)] + collection
    )
    run = Run(
        run_dir.root,
        config["env_id"],
        config["algorithm"],
        config["method"],
        int(config["seed"]),
        tag,
        config,
        np.array(steps, dtype=np.int64),
        np.array(returns, dtype=float),
        sources,
        run_dir.finished(),
        teacher_steps=teacher_steps,
        phase=run_dir.phase_split(),
        teacher_return=_teacher_return(run_dir, sources),
    )
    return run, _settings_of_parts(config["algorithm"], settings, teacher, snapshots)


def _collection_steps(
    run_dir: RunDir, sources: dict[str, Any], config: dict[str, Any]
) -> int | None:
    """The env steps of the teacher's episodes that a snapshot method's dataset was collected
    from (0 for the other methods); None where neither sources.json nor the run's kept dataset
    says."""
    from ..wrappers import method_settings

    settings = method_settings(config["method"]) or {}
    if not settings.get("snapshots"):
        return 0
    if "teacher_env_steps" in sources:
        return int(sources["teacher_env_steps"])
    lengths = _kept_episodes(run_dir, "episode_lengths")
    return None if lengths is None else int(np.sum(lengths))


def _teacher_return(run_dir: RunDir, sources: dict[str, Any]) -> float | None:
    """The mean return of the teacher's episodes a run's snapshots come from (sources.json, or
    the run's kept dataset for the runs from before sources.json), else its teacher's card (a
    jsrl run's teacher plays online); None where neither is there (a baseline)."""
    if "teacher_episode_return" in sources:
        return float(sources["teacher_episode_return"])
    returns = _kept_episodes(run_dir, "episode_returns")  # what sources.json's mean is taken of
    if returns is not None:
        return float(np.mean(returns))
    card = sources.get("teacher_card_return")
    return None if card is None else float(card)


def _kept_episodes(run_dir: RunDir, field: str) -> np.ndarray | None:
    """A per-episode array (``episode_lengths``, ``episode_returns``) of the teacher's episodes in
    the dataset a run kept, read alone from the file; None without one."""
    if not run_dir.snapshots.exists():
        return None
    with np.load(run_dir.snapshots, allow_pickle=False) as kept:
        return kept[field] if field in kept else None


def _config_files(root: Path) -> list[Path]:
    """Every config.json under ``root``, through symbolic links to run folders too (a folder
    of links to runs kept elsewhere is a folder of runs), each real folder once (a link
    back up the tree ends there)."""
    found, seen = [], set()
    for folder, subfolders, files in os.walk(root, followlinks=True):
        real = os.path.realpath(folder)
        if real in seen:
            subfolders.clear()
            continue
        seen.add(real)
        if "config.json" in files:
            found.append(Path(folder) / "config.json")
    return sorted(found)


def _runs_under(root: Path) -> Iterator[tuple[Run, dict[str, tuple[str, Any]]]]:
    if not root.exists():
        raise FileNotFoundError(f"no runs folder at {root}")
    for config_path in _config_files(root):
        run_dir = RunDir(config_path.parent)
        if not run_dir.evaluations.exists():
            continue
        config = run_dir.read_config()
        if config is None:
            raise ValueError(f"{config_path} cannot be read as a JSON object")
        if "algorithm" not in config or "method" not in config:
            continue  # not one of ours
        if config.get("init_from") or config.get("init_buffer"):
            continue  # a teacher's (fine-tuning) run, or one that started with another's data
        yield _read_run(run_dir, config)


def find_runs(roots: Iterable[str | Path]) -> list[Run]:
    """Every run directory under ``roots`` (a directory with config.json and evaluations.csv)."""
    found = [found for root in roots for found in _runs_under(Path(root))]
    # Settings every run of a method shares (say, a 50k-step phase throughout) tell no run apart:
    # they are left out of its variant (and listed in the report's table of runs).
    by_method: dict[tuple[str, str], list[tuple[Run, dict[str, tuple[str, Any]]]]] = defaultdict(
        list
    )
    for run, parts in found:
        by_method[(run.algo, run.method)].append((run, parts))
    for group in by_method.values():
        common = set.intersection(*(set(tag_parts(run.tag)) for run, _ in group))
        algo = group[0][0].algo
        named = named_settings(config_type(algo)) if algo in ALGORITHMS else set()
        common = {p for p in common if group[0][1].get(p, ("",))[0] not in named}
        for run, parts in group:
            label = tuple(p for p in tag_parts(run.tag) if p not in common)
            run.kind = Variant(run.method, label, dict(parts[p] for p in label if p in parts))
    runs = [run for run, _ in found]
    seen: dict[tuple, Path] = {}
    for run in runs:
        key = (run.algo, run.env_id, run.kind, run.seed)
        if key in seen:
            raise ValueError(
                f"{seen[key]} and {run.path} are the same run ({run.variant}, {run.env_id}, seed "
                f"{run.seed}): report one of them"
            )
        seen[key] = run.path
    return runs


def _variant_order(variants: Iterable[Variant]) -> list[Variant]:
    """By method (in METHODS' order), then by name with its numbers read as numbers."""
    rank = {m: i for i, m in enumerate(METHODS)}

    def numbers_as_numbers(name: str) -> list[tuple[int, Any]]:  # "s3rl [K2]" before "s3rl [K10]"
        return [
            (1, float(part)) if i % 2 else (0, part)
            for i, part in enumerate(re.split(r"(\d+(?:\.\d+)?)", name))
        ]

    return sorted(
        variants, key=lambda v: (rank.get(v.method, len(rank)), numbers_as_numbers(v.name))
    )


# --------------------------------------------------------------------------------------
# Normalisation


def measure_random_return(env_id: str, episodes: int = RANDOM_EPISODES, seed: int = 0) -> float:
    """Mean return of uniformly random actions over ``episodes`` episodes (seeds seed, seed+1, ...)."""
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    total = 0.0
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        done = False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total += float(reward)
            done = terminated or truncated
    return total / episodes


def teacher_return(env_id: str, algorithm: str | None = None) -> float:
    """The score on the card of the built-in teacher that plain ``builtin`` gives a student of
    ``algorithm`` on ``env_id``: its own algorithm's where one ships, else the first shipped of
    TD3's, SAC's and PPO's (``algorithm`` None: that first shipped). A score of 1 is the teacher
    that algorithm's students learn from."""
    from ..builtin import builtin_card

    card = builtin_card(env_id, algorithm)
    if card is None and env_id not in builtin_teachers():
        raise ValueError(
            f"no built-in teacher for {env_id} to normalise with: give its teacher's return in a "
            f'--references file ({{"{env_id}": {{"teacher": ...}}}})'
        ) from None
    if not card or "eval_return_mean" not in card:
        raise ValueError(f"the built-in teacher of {env_id} has no card with a score")
    return float(card["eval_return_mean"])


_BUILTIN_HOWS = ("the card of the built-in ", "the built-in teacher's card")


def _builtin_how(env_id: str, algorithm: str | None) -> str:
    algo = builtin_source(env_id, algorithm).split(":")[1].upper()
    return f"{_BUILTIN_HOWS[0]}{algo} teacher: 10 deterministic episodes, seeds 0-9"


def from_builtin_card(entry: dict[str, Any]) -> bool:
    """Whether a stored teacher's return was read from a built-in card (not given by hand)."""
    return str(entry.get("teacher_how", "")).startswith(_BUILTIN_HOWS)


def card_of(entry: dict[str, Any]) -> str:
    """Whose card a stored teacher's return is: "TD3's card" (as :func:`_builtin_how` wrote
    it), "a built-in card" (older files), or "given" (by hand)."""
    how = str(entry.get("teacher_how", ""))
    if how.startswith(_BUILTIN_HOWS[0]):
        return f"{how[len(_BUILTIN_HOWS[0]) :].split()[0]}'s card"
    return "a built-in card" if from_builtin_card(entry) else "given"


def _check_number(path: str | Path, what: str, value: Any) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
        raise ValueError(f"{path}: {what} should be a number, got {value!r}")


def _read_references(path: str | Path) -> dict[str, dict[str, Any]]:
    """A references file, checked: ``{env: {"random": number, "teacher": number,
    "<algorithm>": {"teacher": number}, ...}}``, any number left out to be measured or read
    from a built-in card. ValueError, in one line, if it is anything else."""
    example = '{"Hopper-v4": {"teacher": 3580.8}}'
    try:
        stored = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(
            f"{path}: not a references file ({error}); one looks like {example}"
        ) from None
    if not isinstance(stored, dict):
        raise ValueError(
            f"{path}: not a references file: it should map env ids to entries, like {example}"
        )
    for env_id, entry in stored.items():
        if not isinstance(entry, dict):
            raise ValueError(
                f"{path}: {env_id}'s entry should be an object, like {example}; got {entry!r}"
            )
        _check_fields(path, f"{env_id}'s", entry)
        for key, value in entry.items():
            if key in ALGORITHMS:
                if not isinstance(value, dict):
                    raise ValueError(
                        f"{path}: {env_id}'s {key} should be an object like "
                        f'{{"teacher": 3381.7}}, got {value!r}'
                    )
                _check_fields(path, f"{env_id}'s {key}", value)
            elif isinstance(value, dict):
                raise ValueError(
                    f"{path}: {env_id}'s {key!r} is not an algorithm ({', '.join(ALGORITHMS)}): "
                    f'an object in an entry gives that algorithm\'s teacher, like {{"ppo": '
                    f'{{"teacher": 3381.7}}}}'
                )
    return stored


def _check_fields(path: str | Path, where: str, entry: dict[str, Any]) -> None:
    """The numbers and the how-strings of a references entry (or of one algorithm's), named
    ``where`` ("Hopper-v4's", "Hopper-v4's ppo") in the error."""
    for key in ("random", "teacher"):
        if key in entry:
            _check_number(path, f"{where} {key}", entry[key])
    for key in ("random_how", "teacher_how"):
        if key in entry and not isinstance(entry[key], str):
            raise ValueError(f"{path}: {where} {key} should be a string, got {entry[key]!r}")


def _teacher_of(env_id: str, entry: dict[str, Any], algorithm: str) -> tuple[bool, bool]:
    """Put the return that normalises ``algorithm``'s runs on ``env_id`` in ``entry[algorithm]``:
    one given by hand there, else one given by hand for every algorithm (``entry["teacher"]``),
    else the built-in card's, saying on stderr when it replaces another. Returns (whether
    ``entry`` changed, whether there is a return); a card that is gone leaves a stored return
    as it was."""
    mine = entry.get(algorithm)
    if isinstance(mine, dict) and "teacher" in mine and not from_builtin_card(mine):
        return False, True  # given by hand for this algorithm
    if "teacher" in entry and not from_builtin_card(entry):  # given by hand for every algorithm
        return entry.pop(algorithm, None) is not None, True  # (a card's return it replaces)
    # Files written before references were per algorithm: one return from a card, for all.
    was = mine["teacher"] if isinstance(mine, dict) and "teacher" in mine else entry.get("teacher")
    try:
        teacher, how = teacher_return(env_id, algorithm), _builtin_how(env_id, algorithm)
    except ValueError:  # its card is gone: a stored return still holds (see _resolved)
        return False, was is not None
    if isinstance(mine, dict) and (mine.get("teacher"), mine.get("teacher_how")) == (teacher, how):
        return False, True
    if was is not None and was != teacher:
        print(
            f"report: {env_id}'s teacher's return for {algorithm} runs is now {teacher:g} "
            f"({how.split(':')[0]}), was {was:g}",
            file=sys.stderr,
        )
    entry[algorithm] = {"teacher": teacher, "teacher_how": how}
    return True, True


def _resolved(entry: dict[str, Any], algorithm: str) -> dict[str, Any]:
    """``entry``'s references for ``algorithm``'s runs, flat: random, teacher and how."""
    mine = entry.get(algorithm)
    source = mine if isinstance(mine, dict) and "teacher" in mine else entry
    flat = {key: entry[key] for key in ("random", "random_how") if key in entry}
    flat["teacher"] = source["teacher"]
    if "teacher_how" in source:
        flat["teacher_how"] = source["teacher_how"]
    return flat


def references_by_algorithm(
    runs_of: Iterable[tuple[str, str]],
    path: str | Path | None = None,
    *,
    skip_missing: bool = False,
) -> dict[str, dict[str, dict[str, Any]]]:
    """``{algorithm: {env: {"random": r, "teacher": t, ...}}}`` for the (env, algorithm) pairs
    of ``runs_of``: read from ``path`` where it has them, measured (random, one per env) or
    read from a built-in card (teacher) where not, and written back.

    The teacher's return that normalises an algorithm's runs is the card of the teacher that
    ``--teacher builtin`` gives that algorithm's student (:func:`teacher_return`), so 1 is the
    teacher its students learn from. One read from a card follows the card: when an
    algorithm's own teacher ships for an env, its runs there are normalised by it from then on,
    with a line on stderr saying so. A return given by hand (any other ``teacher_how``, or
    none) is kept: ``{env: {"teacher": t}}`` for every algorithm, ``{env: {"ppo": {"teacher":
    t}}}`` for one.

    A pair with no teacher's return (none in ``path``, no built-in teacher) is an error, or
    with ``skip_missing`` left out of the answer (its env's random return is still stored)."""
    runs_of = set(runs_of)
    stored = _read_references(path) if path is not None and Path(path).exists() else {}
    changed = False
    answer: dict[str, dict[str, dict[str, Any]]] = {}
    for env_id, algorithm in sorted(runs_of):
        entry = stored.setdefault(env_id, {})
        if "random" not in entry:
            entry["random"] = measure_random_return(env_id)
            entry["random_how"] = (
                f"mean of {RANDOM_EPISODES} episodes of uniform random actions, seeds 0-{RANDOM_EPISODES - 1}"
            )
            changed = True
        entry_changed, known = _teacher_of(env_id, entry, algorithm)
        changed |= entry_changed
        if not known:
            if not skip_missing:
                teacher_return(env_id, algorithm)  # raises, saying what to do
            continue
        flat = _resolved(entry, algorithm)
        if flat["teacher"] == flat["random"]:
            raise ValueError(
                f"{env_id}: the teacher's and random returns are equal; cannot normalise"
            )
        answer.setdefault(algorithm, {})[env_id] = flat
    for env_id in {env_id for env_id, _ in runs_of} & set(builtin_teachers()):
        entry = stored[env_id]  # older files' one return from a card for all: now per algorithm
        if "teacher" in entry and from_builtin_card(entry):  # (kept where no card is left)
            entry.pop("teacher"), entry.pop("teacher_how", None)
            changed = True
    if changed and path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(stored, indent=2) + "\n")
    return answer


def reference_scores(
    env_ids: Iterable[str],
    path: str | Path | None = None,
    *,
    algorithm: str = "td3",
    skip_missing: bool = False,
) -> dict[str, dict[str, Any]]:
    """``{env: {"random": r, "teacher": t, ...}}`` for ``algorithm``'s runs on ``env_ids``:
    :func:`references_by_algorithm` for one algorithm."""
    found = references_by_algorithm(
        ((env_id, algorithm) for env_id in env_ids), path, skip_missing=skip_missing
    )
    return found.get(algorithm, {})


def normalise(returns: np.ndarray, random: float, teacher: float) -> np.ndarray:
    """(return - random) / (teacher - random).

    >>> normalise(np.array([10.0, 55.0, 100.0]), random=10.0, teacher=100.0)
    array([0. , 0.5, 1. ])
    """
    return (np.asarray(returns, dtype=float) - random) / (teacher - random)


# --------------------------------------------------------------------------------------
# From runs to score matrices


@dataclass
class Scores:
    """The normalised curves of one algorithm's variants, on a common step grid.

    Its tables are keyed by the variants' names; ``variants`` gives the Variant of each name.
    """

    algo: str
    steps: np.ndarray
    curves: dict[str, dict[str, np.ndarray]]  # variant -> env -> (seeds, steps), normalised
    raw: dict[str, dict[str, np.ndarray]]  # the same, in returns
    runs: dict[str, dict[str, list[Run]]]  # variant -> env -> its runs, in seed order
    too_short: list[Run] = field(
        default_factory=list
    )  # finished, but under half the longest: left out
    variants: dict[str, Variant] = field(default_factory=dict)  # name -> its Variant
    x: str = "student-steps"  # what its steps count (X_AXES)
    steps_unknown: list[Run] = field(default_factory=list)  # all-steps: left out, not known

    @property
    def x_label(self) -> str:
        """The figures' x axis."""
        if self.x == "all-steps":
            return "all environment steps, the teacher's too (thousands)"
        return "the student's environment steps (thousands)"

    def envs(self, *variants: str) -> list[str]:
        """The envs every one of ``variants`` has runs on."""
        common = None
        for variant in variants:
            have = set(self.curves.get(variant, {}))
            common = have if common is None else common & have
        return sorted(common or ())

    def aggregate_envs(self, *variants: str) -> list[str]:
        """The envs an aggregate of ``variants`` is taken over. Of the envs they all have runs
        on, those with at least n runs of each, n chosen to keep the most runs (n x envs; at a
        tie, more envs): an env with fewer seeds than the rest so far stays out, rather than
        cutting every env down to its seeds (rliable's bootstrap needs as many runs on each).

        With 5 seeds on three envs and 1 on a fourth, the three (15 runs, not 4); once all
        six envs have 3 seeds, the six (18 runs, not 15)."""
        envs = self.envs(*variants)
        seeds = {env: min(len(self.curves[v][env]) for v in variants) for env in envs}
        if not seeds:
            return []
        n = max(
            sorted(set(seeds.values())),
            key=lambda k: (k * sum(s >= k for s in seeds.values()), -k),
        )
        return [env for env in envs if seeds[env] >= n]

    def finals(self, variant: str, env: str, raw: bool = False) -> np.ndarray:
        """The final score of each of ``variant``'s runs on ``env``, in seed order (as
        ``runs[variant][env]``): normalised, or in returns where ``raw``."""
        curves = (self.raw if raw else self.curves)[variant][env]
        return np.array([final_score(self.steps, c) for c in curves])

    def matrix(self, variant: str, envs: Sequence[str], final: bool = False) -> np.ndarray:
        """``(runs, tasks, steps)`` (or ``(runs, tasks)`` of final scores), with as many runs
        per env as the env with the fewest (rliable's bootstrap needs a full matrix)."""
        n = min(len(self.curves[variant][env]) for env in envs)
        m = np.stack([self.curves[variant][env][:n] for env in envs], axis=1)
        if final:
            return np.apply_along_axis(lambda c: final_score(self.steps, c), 2, m)
        return m

    def ordered(self) -> list[str]:
        """The names of its variants, by method and then by their settings (see _variant_order)."""
        return [v.name for v in _variant_order(self.variants.values())]

    def phase_steps(self, variant: str) -> int:
        """Where ``variant``'s snapshot phase ends, in the steps of this grid (0: a baseline, which
        has none, and none on a count of all steps, where each run's phase ends elsewhere)."""
        if self.x == "all-steps" or self.variants[variant].method == "baseline":
            return 0
        for runs in self.runs.get(variant, {}).values():
            return int(runs[0].config.get("phase_steps", 0))
        return 0

    def untagged(self, methods: Sequence[str]) -> list[str]:
        """The names of the variants that are ``methods`` at their defaults, in that order."""
        names = {variant: name for name, variant in self.variants.items()}
        return [names[Variant(m)] for m in methods if Variant(m) in names]


def all_steps_curve(run: Run, grid: np.ndarray) -> np.ndarray:
    """A run's returns on ``grid``, a count of all env steps (the student's and the
    teacher's): at each point, its last evaluation at or before that many steps (before its
    first, the first: the untrained student's).

    >>> run = Run(Path("r"), "E", "td3", "jsrl", 1, "", {}, np.array([0, 10, 20]),
    ...           np.array([1.0, 2.0, 3.0]), teacher_steps=np.array([5, 15, 15]))
    >>> all_steps_curve(run, np.array([0, 10, 20, 30, 40]))
    array([1., 1., 1., 2., 3.])
    """
    x = run.steps + run.teacher_steps
    at = np.searchsorted(x, grid, side="right") - 1
    return run.returns[np.maximum(at, 0)]


def build_scores(
    runs: list[Run], references: dict[str, dict[str, Any]], algo: str, x: str = "student-steps"
) -> Scores:
    """Group ``algo``'s finished runs by variant and env, on the steps they all have.

    ``x="all-steps"``: on a count of all env steps instead (the teacher's too), up to where
    every run's count reaches; runs whose teacher steps are not known are left out."""
    mine = [r for r in runs if r.algo == algo and r.finished]
    unknown: list[Run] = []
    if x == "all-steps":
        unknown = [r for r in mine if r.teacher_steps is None]
        mine = [r for r in mine if r.teacher_steps is not None]
    if not mine:
        raise ValueError(f"no finished {algo} runs")
    # Runs of other lengths are cut to the shortest (said in the report), but a run under half
    # the longest (a smoke test left in the folder, say) is left out rather than cutting all.
    longest = max(int(r.steps[-1]) for r in mine)
    too_short = [r for r in mine if int(r.steps[-1]) < longest / 2]
    mine = [r for r in mine if int(r.steps[-1]) >= longest / 2]
    last = min(int(r.steps[-1]) for r in mine)
    # The evaluation steps all runs have: runs evaluated on other grids are compared where they
    # were all evaluated, not on values interpolated between evaluations.
    common = set.intersection(*(set(r.steps[r.steps <= last].tolist()) for r in mine))
    if len(common) < 2:
        raise ValueError(
            f"the finished {algo} runs have fewer than two evaluation steps in common "
            f"(evaluated every {sorted({int(r.config.get('eval_every', 0)) for r in mine})} steps): "
            "report runs evaluated on the same steps"
        )
    grid = np.array(sorted(common))
    if x == "all-steps":  # the same grid, as far as every run's count of all steps reaches
        reach = min(int(r.steps[-1] + r.teacher_steps[-1]) for r in mine)
        grid = grid[grid <= reach]
    curves: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    raw: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    grouped: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    variants: dict[str, Variant] = {}
    for run in sorted(mine, key=lambda r: (r.variant, r.env_id, r.seed)):
        if x == "all-steps":
            returns = all_steps_curve(run, grid)
        else:
            returns = np.interp(grid, run.steps, run.returns)
        ref = references[run.env_id]
        raw[run.variant][run.env_id].append(returns)
        curves[run.variant][run.env_id].append(normalise(returns, ref["random"], ref["teacher"]))
        grouped[run.variant][run.env_id].append(run)
        variants.setdefault(run.variant, run.kind)
    stack = lambda d: {v: {e: np.stack(c) for e, c in envs.items()} for v, envs in d.items()}  # noqa: E731
    return Scores(
        algo,
        grid,
        stack(curves),
        stack(raw),
        {v: dict(e) for v, e in grouped.items()},
        too_short,
        variants,
        x,
        unknown,
    )
