"""Reports: how much faster does a method learn than the baseline, and how sure are we?

``snapshotrl report results/reproduction --out report`` reads every run directory under the
given folders (``config.json`` + ``evaluations.csv``, as ``snapshotrl train`` and ``snapshotrl
sweep`` write them) and writes ``report/report.md`` with its tables and PNG figures.

* **Normalised score** per env: ``(return - random) / (teacher - random)``, where ``random`` is
  the mean return of uniformly random actions (100 episodes, measured once and stored in
  ``reference_scores.json``) and ``teacher`` the score on the card of the env's built-in
  teacher (10 deterministic episodes). 0 is random play, 1 is the teacher.
* **A run's score at a step** is its evaluation there (the mean of its deterministic episodes);
  its **final score** is the mean of its evaluations in the last 10% of its steps (275k-300k
  of a 300k run: 6 evaluations), because TD3's score swings from one evaluation to the next.
* **Aggregates** over envs and seeds: Mean and IQM (interquartile mean) with 95% stratified
  bootstrap confidence intervals, and the probability that a method's run beats a baseline run
  on the same env (``rliable``, Agarwal et al. 2021).
* **Sample-efficiency ratio**: the steps the baseline needs to reach a score divided by the
  steps the method needs, at the baseline's final score and at half of it, on the curves
  averaged over seeds (and over envs for the aggregate) and smoothed over 5 evaluations; with a
  95% bootstrap interval over seeds. ``>1``: the method gets there sooner. A method that never
  reaches the score gets ``<`` the ratio it would have at its last step. (A method that ends at
  the baseline's level, give or take noise, may or may not reach it exactly: read the ratio at
  50% too, and the curves.)
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import re
import warnings
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from .algos.common import run_finished
from .errors import MissingDependencyError
from .sweep import variant_tag

__all__ = ["Run", "find_runs", "reference_scores", "normalise", "iqm", "final_score", "smooth",
           "interval_estimates", "probability_of_improvement", "sample_efficiency_ratio", "steps_to_reach",
           "bootstrap_ratio", "write_report"]  # fmt: skip

FINAL_FRACTION = 0.1  # the final score averages the evaluations of the last 10% of the steps
SMOOTH = 5  # evaluations in the running mean for the sample-efficiency ratio
RANDOM_EPISODES = 100
MIN_SEEDS_FOR_A_VERDICT = 3  # below this, a bootstrap interval is little more than the seeds' range


# --------------------------------------------------------------------------------------
# Runs on disk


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
    finished: bool = False  # it got to its total_timesteps (done.json; see run_finished)

    label: str = ""  # the part of the tag that tells it from the other runs of its method

    @property
    def variant(self) -> str:
        """The method and what tells it from the method's other runs: what figures and tables
        call it (``s3rl``, ``s3rl [K3]``)."""
        return self.method + (f" [{self.label.replace('__', ', ')}]" if self.label else "")


def _read_evaluations(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(path) as f:
        rows = list(csv.DictReader(f))
    steps = np.array([int(r["step"]) for r in rows], dtype=np.int64)
    returns = np.array([float(r["return_mean"]) for r in rows])
    return steps, returns


def find_runs(roots: Iterable[str | Path]) -> list[Run]:
    """Every run directory under ``roots`` (a directory with config.json and evaluations.csv)."""
    runs = []
    for root in roots:
        root = Path(root)
        if not root.exists():
            raise FileNotFoundError(f"no runs folder at {root}")
        for config_path in sorted(root.rglob("config.json")):
            run_dir = config_path.parent
            if not (run_dir / "evaluations.csv").exists():
                continue
            config = json.loads(config_path.read_text())
            if "algorithm" not in config or "method" not in config or config.get("init_from"):
                continue  # a teacher's (fine-tuning) run, or not one of ours
            steps, returns = _read_evaluations(run_dir / "evaluations.csv")
            sources_path = run_dir / "sources.json"
            sources = json.loads(sources_path.read_text()) if sources_path.exists() else {}
            # The variant comes from what the run *is* (its config), not from its directory's name.
            settings = {k: v for k, v in config.items() if k != "algorithm"}
            tag = variant_tag(config["algorithm"], settings, sources.get("requested_teacher", sources.get("teacher")),
                              sources.get("snapshots"))  # fmt: skip
            runs.append(Run(run_dir, config["env_id"], config["algorithm"], config["method"], int(config["seed"]),
                            tag, config, steps, returns, sources, run_finished(run_dir)))  # fmt: skip
    # Settings every run of a method shares (say, a 50k-step phase throughout) tell no run apart:
    # they are left out of its label (and listed in the report's table of runs).
    by_method: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        by_method[(run.algo, run.method)].append(run)
    for group in by_method.values():
        common = set.intersection(*(set(filter(None, r.tag.split("__"))) for r in group))
        for run in group:
            run.label = "__".join(p for p in run.tag.split("__") if p and p not in common)
    seen: dict[tuple, Path] = {}
    for run in runs:
        key = (run.algo, run.env_id, run.variant, run.seed)
        if key in seen:
            raise ValueError(f"{seen[key]} and {run.path} are the same run ({run.variant}, {run.env_id}, seed "
                             f"{run.seed}): report one of them")  # fmt: skip
        seen[key] = run.path
    return runs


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


def teacher_return(env_id: str) -> float:
    """The score on the card of the env's built-in teacher."""
    from .teachers import load_teacher

    from .teachers import TeacherError

    try:
        card = load_teacher("builtin", env_id=env_id).card
    except TeacherError:
        raise ValueError(f"no built-in teacher for {env_id} to normalise with: give its teacher's return in a "
                         f'--references file ({{"{env_id}": {{"teacher": ...}}}})') from None
    if not card or "eval_return_mean" not in card:
        raise ValueError(f"the built-in teacher of {env_id} has no card with a score")
    return float(card["eval_return_mean"])


def reference_scores(env_ids: Iterable[str], path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """``{env: {"random": r, "teacher": t, ...}}``: read from ``path`` where it has them, measured
    (random) or read from the built-in teacher's card (teacher) where not, and written back."""
    stored: dict[str, dict[str, Any]] = {}
    if path is not None and Path(path).exists():
        stored = json.loads(Path(path).read_text())
    changed = False
    for env_id in sorted(set(env_ids)):
        entry = stored.setdefault(env_id, {})
        if "random" not in entry:
            entry["random"] = measure_random_return(env_id)
            entry["random_how"] = f"mean of {RANDOM_EPISODES} episodes of uniform random actions, seeds 0-{RANDOM_EPISODES - 1}"
            changed = True
        if "teacher" not in entry:
            entry["teacher"] = teacher_return(env_id)
            entry["teacher_how"] = "the built-in teacher's card: 10 deterministic episodes, seeds 0-9"
            changed = True
        if entry["teacher"] == entry["random"]:
            raise ValueError(f"{env_id}: the teacher's and random returns are equal; cannot normalise")
    if changed and path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(stored, indent=2) + "\n")
    return stored


def normalise(returns: np.ndarray, random: float, teacher: float) -> np.ndarray:
    """(return - random) / (teacher - random).

    >>> normalise(np.array([10.0, 55.0, 100.0]), random=10.0, teacher=100.0)
    array([0. , 0.5, 1. ])
    """
    return (np.asarray(returns, dtype=float) - random) / (teacher - random)


# --------------------------------------------------------------------------------------
# Statistics


def iqm(scores: np.ndarray, axis: int | None = None) -> np.ndarray:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end).

    >>> float(iqm(np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 100.0])))
    3.5
    """
    from scipy.stats import trim_mean

    return trim_mean(scores, proportiontocut=0.25, axis=axis)


AGGREGATES = {
    "Mean": lambda scores: np.mean(scores.reshape(-1, *scores.shape[2:]), axis=0),
    "IQM": lambda scores: iqm(scores.reshape(-1, *scores.shape[2:]), axis=0),
}


@contextlib.contextmanager
def _seeded(seed: int):
    """rliable 1.2 draws its bootstrap resamples from numpy's global RNG (not from the
    random_state it is given): seed that for reproducible intervals, and put it back after.
    (arch, under rliable, also warns that RandomState is deprecated: quiet.)"""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            yield
    finally:
        np.random.set_state(state)


def interval_estimates(scores: dict[str, np.ndarray], reps: int = 2000, seed: int = 0
                       ) -> dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]]:  # fmt: skip
    """``{method: {"Mean"|"IQM": (point, low, high)}}`` with 95% stratified bootstrap intervals.

    ``scores[method]`` is ``(runs, tasks)`` (final scores) or ``(runs, tasks, steps)`` (curves);
    the bootstrap resamples runs within each task (rliable's ``StratifiedBootstrap``).
    """
    from rliable import library as rly

    out: dict[str, dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    for method, matrix in scores.items():
        out[method] = {}
        for name, func in AGGREGATES.items():
            with _seeded(seed):
                point, interval = rly.get_interval_estimates(
                    {method: matrix}, lambda m, f=func: np.atleast_1d(f(m)), reps=reps,
                    random_state=np.random.RandomState(seed))  # fmt: skip
            out[method][name] = (np.atleast_1d(point[method]), interval[method][0], interval[method][1])
    return out


def probability_of_improvement(x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0
                               ) -> tuple[float, float, float]:  # fmt: skip
    """P(X > Y): the chance that a run of X beats a run of Y on the same task (ties count half),
    averaged over tasks, with a 95% bootstrap interval. ``x``, ``y``: ``(runs, tasks)``.

    >>> round(probability_of_improvement(np.full((3, 2), 2.0), np.full((3, 2), 1.0))[0], 3)
    1.0
    """
    from rliable import library as rly
    from rliable import metrics

    with _seeded(seed):
        point, interval = rly.get_interval_estimates({"pair": [x, y]}, metrics.probability_of_improvement,
                                                     reps=reps, random_state=np.random.RandomState(seed))  # fmt: skip
    low, high = np.ravel(interval["pair"])
    return float(np.ravel(point["pair"])[0]), float(low), float(high)


def smooth(curve: np.ndarray, window: int = SMOOTH) -> np.ndarray:
    """Trailing running mean (the first points average what there is so far).

    >>> smooth(np.array([0.0, 2.0, 4.0, 6.0]), window=2)
    array([0., 1., 3., 5.])
    """
    curve = np.asarray(curve, dtype=float)  # (a cumulative sum would round 1.0 to 0.99999...)
    return np.array([curve[max(0, i - window + 1) : i + 1].mean() for i in range(len(curve))])


def steps_to_reach(steps: np.ndarray, curve: np.ndarray, target: float) -> float:
    """The first step at which ``curve`` is >= ``target`` (``inf`` if it never is)."""
    reached = np.flatnonzero(np.asarray(curve) >= target)
    return float(steps[reached[0]]) if len(reached) else math.inf


def sample_efficiency_ratio(steps: np.ndarray, baseline: np.ndarray, method: np.ndarray,
                            fraction: float = 1.0, window: int = SMOOTH) -> dict[str, float]:  # fmt: skip
    """Steps the baseline needs to reach ``fraction`` of its final score / steps the method needs.

    ``baseline``, ``method``: mean curves at ``steps``. The final score is the mean of the last
    10% of the baseline's curve; both curves are smoothed over ``window`` evaluations before
    looking for the first step at the target. If the method never reaches it, ``ratio`` is an
    upper bound (``bound="<"``): what it would be had the method reached it right after its last
    step. A target at or below the curves' start (step 0) counts as reached at the first
    evaluation after 0, so the ratio stays finite.

    >>> steps = np.arange(0, 301, 10)
    >>> slow, fast = np.minimum(steps / 200, 1.0), np.minimum(steps / 100, 1.0)
    >>> r = sample_efficiency_ratio(steps, slow, fast, window=1)
    >>> r["baseline_steps"], r["method_steps"], r["ratio"]
    (200.0, 100.0, 2.0)
    >>> sample_efficiency_ratio(steps, slow, fast, fraction=0.5, window=1)["ratio"]
    2.0
    """
    steps = np.asarray(steps)
    target = fraction * final_score(steps, baseline)
    b, m = smooth(baseline, window), smooth(method, window)
    first = steps[1] if len(steps) > 1 else steps[0]  # step 0 is the untrained network
    # The baseline has its final score at its last step by definition, even where smoothing
    # keeps its curve a hair below it.
    baseline_steps = min(max(steps_to_reach(steps, b, target), first), float(steps[-1]))
    method_steps = max(steps_to_reach(steps, m, target), first)
    bound = "="
    if math.isinf(method_steps):
        method_steps, bound = float(steps[-1] + (steps[-1] - steps[-2] if len(steps) > 1 else 1)), "<"
    return {"target": target, "baseline_steps": float(baseline_steps), "method_steps": float(method_steps),
            "ratio": float(baseline_steps / method_steps), "bound": bound}  # fmt: skip


def final_score(steps: np.ndarray, curve: np.ndarray) -> float:
    """The mean of the last 10% of a curve's evaluations (at least one).

    >>> final_score(np.arange(0, 201, 10), np.arange(21.0))  # the evaluations at 190 and 200
    19.5
    """
    last = max(1, int(math.ceil(FINAL_FRACTION * (len(steps) - 1))))
    return float(np.mean(np.asarray(curve)[-last:]))


def bootstrap_ratio(steps: np.ndarray, baseline: np.ndarray, method: np.ndarray, fraction: float,
                    reps: int = 1000, seed: int = 0) -> tuple[float, float, float]:  # fmt: skip
    """95% interval of the aggregate sample-efficiency ratio, resampling seeds within each env,
    and the fraction of resamples in which the method never reached the score (their ratios
    are upper bounds).

    ``baseline``, ``method``: ``(runs, tasks, steps)`` normalised curves.
    """
    rng = np.random.default_rng(seed)
    values, bounds = [], 0
    for _ in range(reps):
        b = np.stack([baseline[rng.integers(0, len(baseline), len(baseline)), t] for t in range(baseline.shape[1])], 1)
        m = np.stack([method[rng.integers(0, len(method), len(method)), t] for t in range(method.shape[1])], 1)
        ratio = sample_efficiency_ratio(steps, b.mean((0, 1)), m.mean((0, 1)), fraction)
        values.append(ratio["ratio"])
        bounds += ratio["bound"] == "<"
    low, high = np.quantile(values, [0.025, 0.975], method="inverted_cdf")
    return float(low), float(high), bounds / reps


# --------------------------------------------------------------------------------------
# From runs to score matrices


@dataclass
class Scores:
    """The normalised curves of one algorithm's variants, on a common step grid."""

    algo: str
    steps: np.ndarray
    curves: dict[str, dict[str, np.ndarray]]  # variant -> env -> (seeds, steps), normalised
    raw: dict[str, dict[str, np.ndarray]]  # the same, in returns
    runs: dict[str, dict[str, list[Run]]]  # variant -> env -> its runs, in seed order
    too_short: list[Run] = field(default_factory=list)  # finished, but under half the longest: left out

    def envs(self, *variants: str) -> list[str]:
        """The envs every one of ``variants`` has runs on."""
        common = None
        for variant in variants:
            have = set(self.curves.get(variant, {}))
            common = have if common is None else common & have
        return sorted(common or ())

    def matrix(self, variant: str, envs: Sequence[str], final: bool = False) -> np.ndarray:
        """``(runs, tasks, steps)`` (or ``(runs, tasks)`` of final scores), with as many runs
        per env as the env with the fewest (rliable's bootstrap needs a full matrix)."""
        n = min(len(self.curves[variant][env]) for env in envs)
        m = np.stack([self.curves[variant][env][:n] for env in envs], axis=1)
        if final:
            return np.apply_along_axis(lambda c: final_score(self.steps, c), 2, m)
        return m


def build_scores(runs: list[Run], references: dict[str, dict[str, Any]], algo: str) -> Scores:
    """Group ``algo``'s finished runs by variant and env, on the steps they all have."""
    mine = [r for r in runs if r.algo == algo and r.finished]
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
        raise ValueError(f"the finished {algo} runs have fewer than two evaluation steps in common "
                         f"(evaluated every {sorted({int(r.config.get('eval_every', 0)) for r in mine})} steps): "
                         "report runs evaluated on the same steps")  # fmt: skip
    grid = np.array(sorted(common))
    curves: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    raw: dict[str, dict[str, list[np.ndarray]]] = defaultdict(lambda: defaultdict(list))
    grouped: dict[str, dict[str, list[Run]]] = defaultdict(lambda: defaultdict(list))
    for run in sorted(mine, key=lambda r: (r.variant, r.env_id, r.seed)):
        returns = np.interp(grid, run.steps, run.returns)
        ref = references[run.env_id]
        raw[run.variant][run.env_id].append(returns)
        curves[run.variant][run.env_id].append(normalise(returns, ref["random"], ref["teacher"]))
        grouped[run.variant][run.env_id].append(run)
    stack = lambda d: {v: {e: np.stack(c) for e, c in envs.items()} for v, envs in d.items()}  # noqa: E731
    return Scores(algo, grid, stack(curves), stack(raw), {v: dict(e) for v, e in grouped.items()}, too_short)


# --------------------------------------------------------------------------------------
# Figures

# Names of the paper's aggregate curves (paper_aggregate_curves.json) for ours.
PAPER_NAMES = {"td3": {"baseline": "TD3", "srl": "SnapshotRL+TD3", "s3rl": "S3RL+TD3"},
               "sac": {"baseline": "SAC", "srl": "SnapshotRL+SAC", "s3rl": "S3RL+SAC"},
               "ppo": {"baseline": "PPO(fix)", "srl": "SnapshotRL+PPO", "s3rl": "S3RL+PPO"}}  # fmt: skip


def paper_curves() -> dict[str, Any]:
    """The paper's aggregate curves, digitised from its project page (shipped with the package)."""
    text = resources.files("snapshotrl").joinpath("data/paper_aggregate_curves.json").read_text()
    return json.loads(text)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colors(variants: Sequence[str]) -> dict[str, Any]:
    plt = _pyplot()
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fixed = {"baseline": "0.35", "s3rl": cycle[3], "jsrl": cycle[2]}
    others = iter(c for c in cycle if c not in fixed.values())
    return {v: fixed.get(v) or next(others, None) for v in variants}


def _mean_ci(matrix: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs (axis 0) and a 95% percentile-bootstrap interval of it."""
    rng = np.random.default_rng(seed)
    n = len(matrix)
    if n == 1:
        return matrix[0], matrix[0], matrix[0]
    means = np.stack([matrix[rng.integers(0, n, n)].mean(0) for _ in range(reps)])
    low, high = np.quantile(means, [0.025, 0.975], axis=0)
    return matrix.mean(0), low, high


def _smoothed(matrix: np.ndarray) -> np.ndarray:
    """Each run's curve (the last axis) as a running mean over SMOOTH evaluations, for figures:
    one TD3 evaluation swings too much to see a trend in (tables use the raw evaluations)."""
    return np.apply_along_axis(smooth, -1, matrix)


def _phase(scores: Scores, variants: Sequence[str]) -> int:
    for variant in variants:
        if variant != "baseline":
            for runs in scores.runs.get(variant, {}).values():
                return int(runs[0].config.get("phase_steps", 0))
    return 0


def legend_panels(labels: Sequence[Sequence[str]]) -> list[int]:
    """The panels that need a legend: the first, and any whose curves are not the first's (jsrl
    or the ablation on Hopper only, say, or another number of seeds), so that no curve goes unnamed.

    >>> legend_panels([["baseline", "s3rl"], ["baseline", "s3rl"], ["baseline", "s3rl", "jsrl"]])
    [0, 2]
    """
    return [i for i, panel in enumerate(labels) if i == 0 or list(panel) != list(labels[0])]


def plot_env_curves(scores: Scores, variants: Sequence[str], references: dict[str, Any], out: Path) -> Path:
    """One panel per env: returns (mean over seeds, 95% bootstrap band), the phase shaded."""
    plt = _pyplot()
    envs = sorted({e for v in variants for e in scores.raw.get(v, {})})
    fig, axes = plt.subplots(1, len(envs), figsize=(max(4.6 * len(envs), 6.4), 3.9), dpi=120, squeeze=False)
    colors, phase, k = _colors(variants), _phase(scores, variants), scores.steps / 1000
    for ax, env in zip(axes[0], envs):
        if phase:
            ax.axvspan(0, phase / 1000, color="0.92", label="snapshot phase")
        for variant in variants:
            if env not in scores.raw.get(variant, {}):
                continue
            matrix = scores.raw[variant][env]
            mean, low, high = _mean_ci(_smoothed(matrix))
            ax.plot(k, mean, color=colors[variant], label=f"{variant} ({len(matrix)} seeds)")
            ax.fill_between(k, low, high, color=colors[variant], alpha=0.2, linewidth=0)
        ref = references[env]
        ax.axhline(ref["teacher"], color="k", linestyle=":", linewidth=1, label="teacher")
        ax.axhline(ref["random"], color="k", linestyle="--", linewidth=0.6, label="random")
        ax.set_title(env)
        ax.set_xlabel("the student's environment steps (thousands)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("evaluation return")
    labels = [ax.get_legend_handles_labels()[1] for ax in axes[0]]
    for index in legend_panels(labels):
        axes[0][index].legend(loc="upper left", fontsize=7)
    fig.suptitle(f"{scores.algo.upper()}: learning curves\nmean over seeds, 95% bootstrap CI; running mean "
                 f"over {SMOOTH} evaluations", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_aggregate(scores: Scores, variants: Sequence[str], out: Path, *, reps: int, paper: bool) -> Path:
    """Mean and IQM of normalised scores over envs and seeds, with stratified bootstrap CIs."""
    plt = _pyplot()
    envs = scores.envs(*variants)
    estimates = interval_estimates({v: _smoothed(scores.matrix(v, envs)) for v in variants}, reps=reps)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), dpi=120)
    colors, phase, k = _colors(variants), _phase(scores, variants), scores.steps / 1000
    reference = paper_curves() if paper else None
    for ax, name in zip(axes, ("Mean", "IQM")):
        if phase:
            ax.axvspan(0, phase / 1000, color="0.92", label="snapshot phase")
        for variant in variants:
            point, low, high = estimates[variant][name]
            ax.plot(k, point, color=colors[variant], label=variant)
            ax.fill_between(k, low, high, color=colors[variant], alpha=0.2, linewidth=0)
            label = PAPER_NAMES.get(scores.algo, {}).get(variant)
            if reference and label and label in reference.get(scores.algo, {}).get(name, {}):
                xs = np.array(reference["steps"]) / 1000
                keep = xs <= k[-1] * 1.05
                ax.plot(xs[keep], np.array(reference[scores.algo][name][label])[keep], color=colors[variant],
                        linestyle="--", linewidth=1, label=f"{label}, paper (6 envs)")  # fmt: skip
        ax.set_title(f"{name} normalised score", fontsize=10)
        ax.set_xlabel("the student's environment steps (thousands)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised score (0: random, 1: teacher)")
    axes[0].legend(loc="upper left", fontsize=7)
    # The envs go in one title over both panels: in each panel's, three or more run into each other.
    fig.suptitle(f"{scores.algo.upper()} over {', '.join(envs)}: 95% stratified bootstrap CIs; "
                 f"running mean over {SMOOTH} evaluations", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_ablation(scores: Scores, variants: Sequence[str], out: Path, *, reps: int) -> Path:
    """The ablation: normalised curves (left) and final scores, IQM with 95% CI (right)."""
    plt = _pyplot()
    envs = scores.envs(*variants)
    curves = interval_estimates({v: _smoothed(scores.matrix(v, envs)) for v in variants}, reps=reps)
    finals = interval_estimates({v: scores.matrix(v, envs, final=True) for v in variants}, reps=reps)
    fig, (left, right) = plt.subplots(1, 2, figsize=(10.5, 3.8), dpi=120, gridspec_kw={"width_ratios": [1.6, 1]})
    colors, phase, k = _colors(variants), _phase(scores, variants), scores.steps / 1000
    if phase:
        left.axvspan(0, phase / 1000, color="0.92", label="snapshot phase")
    for i, variant in enumerate(variants):
        point, low, high = curves[variant]["Mean"]
        left.plot(k, point, color=colors[variant], label=variant)
        left.fill_between(k, low, high, color=colors[variant], alpha=0.12, linewidth=0)
        f_point, f_low, f_high = (float(np.ravel(x)[0]) for x in finals[variant]["IQM"])
        right.barh(i, f_point, color=colors[variant])
        right.errorbar(f_point, i, xerr=[[f_point - f_low], [f_high - f_point]], color="k", capsize=3)
    left.set_title(f"Mean normalised score, {', '.join(envs)} (running mean over {SMOOTH} evaluations)", fontsize=8)
    left.set_xlabel("the student's environment steps (thousands)")
    left.grid(alpha=0.3)
    left.legend(loc="upper left", fontsize=7)
    right.set_yticks(range(len(variants)), variants)
    right.invert_yaxis()
    right.set_title("final score (last 10% of steps): IQM, 95% CI", fontsize=9)
    right.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_parameter(points: list[tuple[float, float, float, float, str]], xlabel: str, title: str, out: Path) -> Path:
    """Final score against a parameter: (x, mean, low, high, method) points, one line per method."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=120)
    methods = sorted({p[4] for p in points})
    colors = _colors(methods)
    for method in methods:
        mine = sorted(p for p in points if p[4] == method)
        xs, ys = [p[0] for p in mine], [p[1] for p in mine]
        err = [[p[1] - p[2] for p in mine], [p[3] - p[1] for p in mine]]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, color=colors[method], label=method)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("final normalised score (mean, 95% CI)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------
# The report

from .wrappers import ABLATION, METHODS  # noqa: E402

HEADLINE = ("baseline", "s3rl", "jsrl", "srl")  # the untagged methods of the main figures, in this order


def _fmt(point: float, low: float, high: float, digits: int = 2, seeds: int = 2) -> str:
    """``point [low, high]``; with one seed per env there is nothing to resample: no interval."""
    if seeds < 2:
        return f"{point:.{digits}f} (1 seed: no interval)"
    return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _ratio_text(ratio: dict[str, float], interval: tuple[float, float, float] | None = None) -> str:
    text = f"{'<' if ratio['bound'] == '<' else ''}{ratio['ratio']:.2f}×"
    if interval is not None:
        text += f" [{interval[0]:.2f}, {interval[1]:.2f}]"
        if interval[2] > 0:
            text += f" ({interval[2]:.0%} of resamples never reached it)"
    return text


def _difference_ci(x: np.ndarray, y: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean(x) - mean(y) of two sets of final scores, with a 95% bootstrap interval over runs."""
    rng = np.random.default_rng(seed)
    diffs = [x[rng.integers(0, len(x), len(x))].mean() - y[rng.integers(0, len(y), len(y))].mean() for _ in range(reps)]
    low, high = np.quantile(diffs, [0.025, 0.975])
    return float(x.mean() - y.mean()), float(low), float(high)


def _variant_order(variants: Iterable[str]) -> list[str]:
    rank = {m: i for i, m in enumerate(METHODS)}

    def numbers_as_numbers(variant: str) -> list[tuple[int, Any]]:  # "s3rl [K2]" before "s3rl [K10]"
        return [(1, float(part)) if i % 2 else (0, part) for i, part in enumerate(re.split(r"(\d+(?:\.\d+)?)", variant))]

    return sorted(variants, key=lambda v: (rank.get(v.split(" ")[0], len(rank)), numbers_as_numbers(v)))


def write_report(roots: Sequence[str | Path], out: str | Path, *, baseline: str = "baseline", reps: int = 2000,
                 paper: bool = True, references_path: str | Path | None = None, command: str = "") -> Path:  # fmt: skip
    """Read the runs under ``roots``, write ``out/report.md`` and its figures; returns its path."""
    try:
        import matplotlib  # noqa: F401
        import rliable  # noqa: F401
    except ImportError:
        raise MissingDependencyError("snapshotrl report needs rliable and matplotlib: pip install 'snapshotrl[experiments]'") from None
    out = Path(out)
    runs = find_runs(roots)
    if not runs:
        raise ValueError(f"no runs (config.json + evaluations.csv) under {', '.join(map(str, roots))}")
    variants = sorted({r.variant for r in runs})
    if baseline != "baseline" and baseline not in variants:  # asked for by name: a typo, most likely
        raise ValueError(f"no {baseline!r} runs to compare with; the variants here: {', '.join(variants)}")
    out.mkdir(parents=True, exist_ok=True)
    references = reference_scores({r.env_id for r in runs}, references_path or out / "reference_scores.json")
    unfinished = [r for r in runs if not r.finished]
    md: list[str] = [
        "# snapshotrl report", "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} from {len(runs)} runs in "
        + ", ".join(f"`{r}`" for r in roots) + (f" with `{command}`" if command else "") + ".", "",
        "## How the numbers are made", "",
        "- **Normalised score** = (return − random) / (teacher − random), per env: 0 is random play, "
        "1 the teacher. `random`: mean return of uniform random actions; `teacher`: the built-in teacher's card "
        "(both below, stored in `reference_scores.json`).",
        "- A run's **score at a step** is its evaluation there (mean of its deterministic evaluation episodes); "
        "its **final score** is the mean of its evaluations in the last 10% of its steps.",
        "- **Mean** and **IQM** (interquartile mean) over envs and seeds with **95% stratified bootstrap CIs** "
        f"({reps} resamples of the seeds within each env, `rliable`). **P(improvement)**: the probability that a "
        "run of the method beats a run of the baseline on the same env.",
        f"- **Few seeds.** A bootstrap interval over n seeds cannot be wider than their range (with 2 seeds it *is* "
        f"the range), so with fewer than 5 seeds per env read the intervals as rough; the env-by-env verdicts "
        f"need at least {MIN_SEEDS_FOR_A_VERDICT} seeds on each side.",
        "- **Steps** are the student's environment steps. S3RL's snapshots come from teacher episodes collected "
        "before training, and JSRL's teacher roll-ins happen inside `reset()`: neither is counted.",
        "- **Sample-efficiency ratio** = steps the baseline needs to reach a score ÷ steps the method needs, at the "
        "baseline's final score and at 50% of it, on curves averaged over seeds (and envs, for the aggregate) and "
        f"smoothed over {SMOOTH} evaluations; 95% CI from resampling seeds. `<x` : the method never reached the "
        "score (x is what the ratio would be had it reached it right after its last step).",
        "",
        "| env | random | teacher |", "|---|---|---|",
        *[f"| {e} | {references[e]['random']:.1f} | {references[e]['teacher']:.1f} |"
          for e in sorted({r.env_id for r in runs})],
        "",
    ]  # fmt: skip
    if unfinished:
        md += [f"**Not finished, left out ({len(unfinished)}):** "
               + ", ".join(f"`{r.path.name}` ({int(r.steps[-1]) if len(r.steps) else 0:,} of "
                           f"{int(r.config['total_timesteps']):,} steps)" for r in unfinished), ""]  # fmt: skip
    headline: dict[str, Any] = {}
    for algo in sorted({r.algo for r in runs if r.finished}):
        scores = build_scores(runs, references, algo)
        md += _algo_section(scores, references, out, baseline=baseline, reps=reps, paper=paper, headline=headline)
    md += ["## Versions", "", *_versions_section(runs), ""]
    (out / "report.md").write_text("\n".join(md))
    (out / "headline.json").write_text(json.dumps(headline, indent=2) + "\n")
    return out / "report.md"


def _versions_section(runs: Sequence[Run]) -> list[str]:
    """One line per set of package versions with the runs made under it; the snapshotrl commits
    each started from (many, over a reproduction made in several sessions) go on a line below,
    and a resume under other versions says only what it changed."""
    groups: dict[str, dict[str, Any]] = {}
    for run in runs:
        path = run.path / "versions.json"
        if not path.exists():
            continue
        versions = json.loads(path.read_text())
        resumes = versions.pop("resumed_with", [])
        commit = versions.pop("snapshotrl_commit", None)
        line = ", ".join(f"{k} {versions[k]}" for k in versions)
        group = groups.setdefault(line, {"runs": 0, "commits": Counter(), "resumes": []})
        group["runs"] += 1
        if commit:
            group["commits"][commit[:7]] += 1
        started = {**versions, "snapshotrl_commit": commit}
        for later in resumes:  # only what the resume changed
            changed = [_version_text(k, later[k]) for k in later if later[k] != started.get(k)]
            group["resumes"].append(f"  - {run.path.name} resumed with {', '.join(changed) or 'the same versions'}")
    md = []
    for line, group in sorted(groups.items()):
        md.append(f"- {line}: {group['runs']} run{'s' if group['runs'] != 1 else ''}")
        if group["commits"]:
            md.append("  - snapshotrl commits: " + ", ".join(f"{c} ({n})" for c, n in sorted(group["commits"].items())))
        md += sorted(group["resumes"])
    return md


def _version_text(key: str, value: Any) -> str:
    return f"commit {str(value)[:7]}" if key == "snapshotrl_commit" else f"{key} {value}"


def _algo_section(scores: Scores, references: dict[str, Any], out: Path, *, baseline: str, reps: int,
                  paper: bool, headline: dict[str, Any]) -> list[str]:  # fmt: skip
    algo = scores.algo
    variants = _variant_order(scores.curves)
    md = [f"## {algo.upper()}", ""]
    longer = sorted({int(r.steps[-1]) for rs in scores.runs.values() for e in rs.values() for r in e} - {int(scores.steps[-1])})
    if longer:
        md += [f"Runs longer than {int(scores.steps[-1]):,} steps ({', '.join(f'{s:,}' for s in longer)}) are cut to "
               f"{int(scores.steps[-1]):,}, the last step all runs were evaluated at, so that all are compared on "
               "the same steps; report them apart for their whole length.", ""]  # fmt: skip
    if scores.too_short:
        longest = max(int(r.steps[-1]) for rs in scores.runs.values() for e in rs.values() for r in e)
        md += [f"**Shorter than half the longest run ({longest:,} steps), left out ({len(scores.too_short)}):** "
               + ", ".join(f"`{r.path.name}` ({int(r.steps[-1]):,} steps)" for r in scores.too_short)
               + "; report them apart.", ""]  # fmt: skip
    md += ["### Runs", "", "| variant | env | seeds | steps | settings off their defaults |", "|---|---|---|---|---|"]
    for variant in variants:
        for env, runs in sorted(scores.runs[variant].items()):
            off = sorted({r.tag for r in runs})
            md.append(f"| {variant} | {env} | {', '.join(str(r.seed) for r in runs)} | {int(scores.steps[-1]):,} | "
                      f"{'; '.join(t.replace('__', ', ') for t in off if t) or 'none'} |")  # fmt: skip
    md.append("")

    # Per-env final scores.
    md += ["### Final scores per env", "",
           "Return: mean ± std over seeds; normalised: mean [95% bootstrap CI over seeds].", "",
           "| variant | " + " | ".join(sorted({e for v in variants for e in scores.raw[v]})) + " |",
           "|---|" + "---|" * len({e for v in variants for e in scores.raw[v]})]  # fmt: skip
    all_envs = sorted({e for v in variants for e in scores.raw[v]})
    for variant in variants:
        cells = []
        for env in all_envs:
            if env not in scores.raw[variant]:
                cells.append("–")
                continue
            raw = np.array([final_score(scores.steps, c) for c in scores.raw[variant][env]])
            norm = np.array([final_score(scores.steps, c) for c in scores.curves[variant][env]])
            mean, low, high = _mean_ci(norm[:, None], reps=reps)
            spread = f" ± {raw.std():.0f}" if len(raw) > 1 else ""
            cells.append(f"{raw.mean():.0f}{spread} ({_fmt(float(mean[0]), float(low[0]), float(high[0]), seeds=len(raw))})")
        md.append(f"| {variant} | " + " | ".join(cells) + " |")
    md.append("")

    figures: list[tuple[str, str]] = []
    main = [v for v in HEADLINE if v in scores.curves]
    if main:
        path = plot_env_curves(scores, main, references, out / f"{algo}_learning_curves.png")
        figures.append((path.name, "Learning curves per env"))
    if baseline not in scores.curves:
        md += [f"No `{baseline}` runs for {algo}: no comparisons.", ""]
        return md + [f"![{t}]({n})" for n, t in figures] + [""]

    # Aggregates, probability of improvement, sample efficiency: each method against the baseline.
    md += ["### Against the baseline", "",
           f"Over the envs both have runs on. Normalised final scores; ratio = {baseline}'s steps ÷ the method's. "
           "Aggregates take the same number of seeds on every env (rliable's stratified bootstrap needs a full "
           "matrix): the first n by seed, n = the fewest any of these envs has (`runs` = n × envs); the "
           "per-env tables use all.", "",
           "| variant | envs | runs | Mean | IQM | P(variant > baseline) | ratio at baseline's final | ratio at 50% of it |",
           "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    observations = []
    for variant in variants:
        envs = scores.envs(variant, baseline)
        if not envs:
            continue
        finals = interval_estimates({"x": scores.matrix(variant, envs, final=True)}, reps=reps)["x"]
        mean, iqm_ = (tuple(float(np.ravel(a)[0]) for a in finals[k]) for k in ("Mean", "IQM"))
        seeds = scores.matrix(variant, envs).shape[0]
        n_runs = seeds * len(envs)
        row = f"| {variant} | {', '.join(envs)} | {n_runs} | {_fmt(*mean, seeds=seeds)} | {_fmt(*iqm_, seeds=seeds)} |"
        if variant == baseline:
            md.append(row + " – | – | – |")
            continue
        x, y = scores.matrix(variant, envs, final=True), scores.matrix(baseline, envs, final=True)
        poi = probability_of_improvement(x, y, reps=reps)
        b_curves, m_curves = scores.matrix(baseline, envs), scores.matrix(variant, envs)
        ratios = {}
        for fraction in (1.0, 0.5):
            ratio = sample_efficiency_ratio(scores.steps, b_curves.mean((0, 1)), m_curves.mean((0, 1)), fraction)
            ratios[fraction] = (ratio, bootstrap_ratio(scores.steps, b_curves, m_curves, fraction, reps=reps))
        few = min(seeds, y.shape[0]) < 2  # one seed a side: no interval to speak of
        md.append(row + f" {_fmt(*poi, seeds=1 if few else 2)} | {_ratio_text(ratios[1.0][0], None if few else ratios[1.0][1])} | "
                  f"{_ratio_text(ratios[0.5][0], None if few else ratios[0.5][1])} |")  # fmt: skip
        if variant in HEADLINE:
            step = int(scores.steps[-1])
            headline[f"{algo}/{variant}"] = {
                "envs": envs, "runs": n_runs, "steps": step,
                "final_mean": mean, "final_iqm": iqm_,
                "baseline_final_mean": tuple(float(np.ravel(a)[0]) for a in
                    interval_estimates({"b": y}, reps=reps)["b"]["Mean"]),  # noqa: E131
                "probability_of_improvement": poi,
                "ratio_at_baseline_final": {**ratios[1.0][0], "ci": ratios[1.0][1][:2], "never_reached_fraction": ratios[1.0][1][2]},
                "ratio_at_half": {**ratios[0.5][0], "ci": ratios[0.5][1][:2], "never_reached_fraction": ratios[0.5][1][2]},
            }  # fmt: skip
        for env in envs:
            xb = np.array([final_score(scores.steps, c) for c in scores.curves[variant][env]])
            yb = np.array([final_score(scores.steps, c) for c in scores.curves[baseline][env]])
            d, low, high = _difference_ci(xb, yb, reps=reps)
            if min(len(xb), len(yb)) < MIN_SEEDS_FOR_A_VERDICT:
                verdict = f"too few seeds to tell (fewer than {MIN_SEEDS_FOR_A_VERDICT} on a side)"
            else:
                verdict = "higher" if low > 0 else "lower" if high < 0 else "not clearly different (the CI spans 0)"
            reached = []
            for fraction, what in ((1.0, "final score"), (0.5, "half of it")):
                b_env, m_env = scores.curves[baseline][env], scores.curves[variant][env]
                r = sample_efficiency_ratio(scores.steps, b_env.mean(0), m_env.mean(0), fraction)
                if min(len(b_env), len(m_env)) < 2:
                    interval = None
                elif envs == [env]:  # the aggregate above is this env, on all its seeds: same interval
                    interval = ratios[fraction][1]
                else:
                    interval = bootstrap_ratio(scores.steps, b_env[:, None], m_env[:, None], fraction, reps=reps)
                steps = "not within the run" if r["bound"] == "<" else f"{r['method_steps'] / 1000:.0f}k steps"
                reached.append(f"{what} {_ratio_text(r, interval)} as fast ({steps} vs "
                               f"{r['baseline_steps'] / 1000:.0f}k)")  # fmt: skip
            observations.append(f"- {env}, {variant}: final normalised score {xb.mean():.2f} vs {yb.mean():.2f} for "
                                f"{baseline}: {d:+.2f} [{low:+.2f}, {high:+.2f}], {verdict}; reaches {baseline}'s "
                                f"{reached[0]}, {reached[1]} ({len(xb)} vs {len(yb)} seeds).")  # fmt: skip
    md += ["", "### What the numbers show, env by env", "",
           "Generated from the runs: differences of final normalised scores with 95% bootstrap CIs over seeds.", "",
           *observations, ""]  # fmt: skip

    main_with_baseline = [v for v in main if scores.envs(v, baseline)]
    # The aggregate is over the envs the baseline and s3rl share; a method run on fewer envs (jsrl
    # on Hopper only, say) stays out of it rather than shrinking it to those envs.
    core = [v for v in main_with_baseline if v in (baseline, "s3rl")]
    envs = scores.envs(*(core if len(core) > 1 else main_with_baseline))
    shown = [v for v in main_with_baseline if set(envs) <= set(scores.envs(v))]
    left_out = [v for v in main_with_baseline if v not in shown]
    if len(shown) > 1:
        path = plot_aggregate(scores, shown, out / f"{algo}_aggregate.png", reps=reps, paper=paper)
        caption = "Aggregate Mean and IQM normalised scores" + (" (dashed: the paper's, digitised)" if paper else "")
        if left_out:
            caption += f"; {', '.join(left_out)} left out: not run on all of {', '.join(envs)}"
        figures.append((path.name, caption))
        if paper and algo in paper_curves():
            md += _paper_comparison(scores, shown, baseline)
    ablation = [v for v in ABLATION if v in scores.curves]
    if len(ablation) >= 3 and scores.envs(*ablation):
        path = plot_ablation(scores, ablation, out / f"{algo}_ablation.png", reps=reps)
        figures.append((path.name, f"Ablation on {', '.join(scores.envs(*ablation))}"))
    for name, caption in _parameter_figures(scores, references, out):
        figures.append((name, caption))
    md += ["### Figures", ""] + [f"**{caption}**\n\n![{caption}]({name})\n" for name, caption in figures]
    return md


def _paper_comparison(scores: Scores, variants: Sequence[str], baseline: str) -> list[str]:
    reference = paper_curves()
    names = PAPER_NAMES.get(scores.algo, {})
    steps = np.array(reference["steps"])
    step = int(scores.steps[-1])
    at = int(np.argmin(np.abs(steps - step)))
    envs = scores.envs(*variants)
    spacing = float(np.median(np.diff(steps)))
    if at == 0 or step > steps[-1] + 1.5 * spacing:  # far shorter or longer than the curves (1M steps is in)
        return ["### Next to the paper", "",
                f"Not compared: the paper's curves are digitised every {spacing:,.0f} steps from "
                f"{int(steps[0]):,} to {int(steps[-1]):,}, and these runs end at {step:,}.", ""]  # fmt: skip
    md = ["### Next to the paper", "",
          f"Mean normalised score at step {step:,}: ours is the final score (the evaluations of the last 10% of the "
          f"steps) over {', '.join(envs)}; the paper's is its aggregate over six envs "
          f"(Hopper, Walker2d, HalfCheetah, Ant, Swimmer, Humanoid), digitised at {int(steps[at]):,} steps; the paper "
          "does not say how it normalises, so compare the gap more than the levels.", "",
          "| method | ours | paper |", "|---|---|---|"]  # fmt: skip
    for variant in variants:
        ours = float(np.mean(scores.matrix(variant, envs, final=True)))
        label = names.get(variant)
        theirs = reference[scores.algo]["Mean"].get(label, [None] * len(steps))[at] if label else None
        md.append(f"| {variant} | {ours:.2f} | {'–' if theirs is None else f'{theirs:.2f} ({label})'} |")
    return md + [""]


def _varied(points: list[tuple[float, float, float, float, str]]) -> list[tuple[float, float, float, float, str]]:
    """The points of the lines (methods) that have more than one x: a sweep, not a single run."""
    xs: dict[str, set[float]] = defaultdict(set)
    for point in points:
        xs[point[4]].add(round(point[0], 6))
    return [p for p in points if len(xs[p[4]]) > 1]


def _parameter_figures(scores: Scores, references: dict[str, Any], out: Path) -> list[tuple[str, str]]:
    """Final score against K, T and the teacher's score, for the variants a sweep made."""
    figures = []
    for key, prefix, label in (("clusters", "K", "K (value clusters)"), ("truncate", "T", "T (truncation length)")):
        points = []
        for method in ABLATION:
            for variant, envs in scores.curves.items():
                if variant.split(" ")[0] != method:
                    continue
                tag = variant[len(method):].strip(" []")
                if tag and not (tag.startswith(prefix) and "," not in tag and tag[len(prefix):].isdigit()):
                    continue
                runs = [r for rs in scores.runs[variant].values() for r in rs]
                finals = np.array([final_score(scores.steps, c) for env in envs for c in envs[env]])
                mean, low, high = _mean_ci(finals[:, None])
                points.append((float(runs[0].config[key]), float(mean[0]), float(low[0]), float(high[0]), method))
        points = _varied(points)
        if points:
            name = f"{scores.algo}_sweep_{prefix}.png"
            plot_parameter(points, label, f"{scores.algo.upper()}: final score against {prefix}", out / name)
            figures.append((name, f"Final score against {label}"))
    points = []
    for variant, envs in scores.curves.items():
        method = variant.split(" ")[0]
        tag = variant[len(method):].strip(" []")
        if method == "baseline" or (tag and not tag.startswith("teacher-")):
            continue
        for env, curves in envs.items():
            sources = scores.runs[variant][env][0].sources
            teacher = sources.get("teacher_episode_return", sources.get("teacher_card_return"))
            if teacher is None:
                continue
            ref = references[env]
            finals = np.array([final_score(scores.steps, c) for c in curves])
            mean, low, high = _mean_ci(finals[:, None])
            x = float(normalise(np.array([teacher]), ref["random"], ref["teacher"])[0])
            points.append((x, float(mean[0]), float(low[0]), float(high[0]), f"{method} ({env})"))
    points = _varied(points)
    if points:
        name = f"{scores.algo}_sweep_teacher.png"
        plot_parameter(points, "the teacher's normalised score", f"{scores.algo.upper()}: final score against the teacher",
                       out / name)  # fmt: skip
        figures.append((name, "Final score against the teacher's score"))
    return figures
