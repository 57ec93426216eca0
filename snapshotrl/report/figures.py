"""The figures of reports (learning curves, aggregates, ablation, parameter sweeps) and of the demo.

matplotlib is imported by the functions that draw, so that reading runs does not need it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from ..runs import RunDir
from ..wrappers import ABLATION
from .parameters import SETTINGS, Line, setting_lines, teacher_lines
from .scores import HEADLINE, MIXED, MIXED_AGAINST, Scores, Variant
from .stats import SMOOTH, interval_estimates, mean_ci, smooth, t_interval

Point = tuple[float, float, float, float, str, int]  # x, final (mean, 95% t interval), line, runs

# Names of the paper's aggregate curves (paper_aggregate_curves.json) for ours.
PAPER_NAMES = {
    "td3": {"baseline": "TD3", "srl": "SnapshotRL+TD3", "s3rl": "S3RL+TD3"},
    "sac": {"baseline": "SAC", "srl": "SnapshotRL+SAC", "s3rl": "S3RL+SAC"},
    "ppo": {"baseline": "PPO(fix)", "srl": "SnapshotRL+PPO", "s3rl": "S3RL+PPO"},
}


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


def _smoothed(matrix: np.ndarray) -> np.ndarray:
    """Each run's curve (the last axis) as a running mean over SMOOTH evaluations, for figures:
    one TD3 evaluation swings too much to see a trend in (tables use the raw evaluations)."""
    return np.apply_along_axis(smooth, -1, matrix)


def _phase(scores: Scores, variants: Sequence[str]) -> int:
    """The snapshot phase to shade: that of the first of ``variants`` that is not a baseline."""
    return next(
        (scores.phase_steps(v) for v in variants if scores.variants[v].method != "baseline"), 0
    )


def legend_panels(labels: Sequence[Sequence[str]]) -> list[int]:
    """The panels that need a legend: the first, and any whose curves are not the first's (jsrl
    or the ablation on Hopper only, say, or another number of seeds), so that no curve goes unnamed.

    >>> legend_panels([["baseline", "s3rl"], ["baseline", "s3rl"], ["baseline", "s3rl", "jsrl"]])
    [0, 2]
    """
    return [i for i, panel in enumerate(labels) if i == 0 or list(panel) != list(labels[0])]


def plot_env_curves(
    scores: Scores,
    variants: Sequence[str],
    references: dict[str, Any],
    out: Path,
    *,
    envs: Sequence[str] = (),
    title: str = "learning curves",
) -> Path:
    """One panel per env (``envs``, or every env of ``variants``): returns (mean over seeds, 95%
    bootstrap band), the phase shaded."""
    plt = _pyplot()
    envs = sorted(envs or {e for v in variants for e in scores.raw.get(v, {})})
    fig, axes = plt.subplots(
        1, len(envs), figsize=(max(4.6 * len(envs), 6.4), 3.9), dpi=120, squeeze=False
    )
    colors, phase, k = _colors(variants), _phase(scores, variants), scores.steps / 1000
    for ax, env in zip(axes[0], envs):
        if phase:
            ax.axvspan(0, phase / 1000, color="0.92", label="snapshot phase")
        for variant in variants:
            if env not in scores.raw.get(variant, {}):
                continue
            matrix = scores.raw[variant][env]
            mean, low, high = mean_ci(_smoothed(matrix))
            seeds = f"{len(matrix)} seed" + ("" if len(matrix) == 1 else "s")
            ax.plot(k, mean, color=colors[variant], label=f"{variant} ({seeds})")
            ax.fill_between(k, low, high, color=colors[variant], alpha=0.2, linewidth=0)
        ref = references[env]
        ax.axhline(ref["teacher"], color="k", linestyle=":", linewidth=1, label="teacher")
        ax.axhline(ref["random"], color="k", linestyle="--", linewidth=0.6, label="random")
        ax.set_title(env)
        ax.set_xlabel(scores.x_label)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("evaluation return")
    labels = [ax.get_legend_handles_labels()[1] for ax in axes[0]]
    for index in legend_panels(labels):
        axes[0][index].legend(loc="upper left", fontsize=7)
    fig.suptitle(
        f"{scores.algo.upper()}: {title}\nmean over seeds, 95% bootstrap CI; running mean "
        f"over {SMOOTH} evaluations",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_aggregate(
    scores: Scores,
    variants: Sequence[str],
    out: Path,
    *,
    reps: int,
    paper: bool,
    envs: Sequence[str] | None = None,
) -> Path:
    """Mean and IQM of normalised scores over ``envs`` (default: Scores.aggregate_envs) and
    seeds, with stratified bootstrap CIs."""
    plt = _pyplot()
    envs = list(envs) if envs is not None else scores.aggregate_envs(*variants)
    estimates = interval_estimates(
        {v: _smoothed(scores.matrix(v, envs)) for v in variants}, reps=reps
    )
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
                ax.plot(
                    xs[keep],
                    np.array(reference[scores.algo][name][label])[keep],
                    color=colors[variant],
                    linestyle="--",
                    linewidth=1,
                    label=f"{label}, paper (6 envs)",
                )
        ax.set_title(f"{name} normalised score", fontsize=10)
        ax.set_xlabel(scores.x_label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised score (0: random, 1: teacher)")
    axes[0].legend(loc="upper left", fontsize=7)
    # The envs go in one title over both panels: in each panel's, three or more run into each other.
    fig.suptitle(
        f"{scores.algo.upper()} over {', '.join(envs)}: 95% stratified bootstrap CIs; "
        f"running mean over {SMOOTH} evaluations",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def plot_ablation(scores: Scores, variants: Sequence[str], out: Path, *, reps: int) -> Path:
    """The ablation: normalised curves (left) and final scores, IQM with 95% CI (right)."""
    plt = _pyplot()
    envs = scores.envs(*variants)
    curves = interval_estimates({v: _smoothed(scores.matrix(v, envs)) for v in variants}, reps=reps)
    finals = interval_estimates(
        {v: scores.matrix(v, envs, final=True) for v in variants}, reps=reps
    )
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(10.5, 3.8), dpi=120, gridspec_kw={"width_ratios": [1.6, 1]}
    )
    colors, phase, k = _colors(variants), _phase(scores, variants), scores.steps / 1000
    if phase:
        left.axvspan(0, phase / 1000, color="0.92", label="snapshot phase")
    for i, variant in enumerate(variants):
        point, low, high = curves[variant]["Mean"]
        left.plot(k, point, color=colors[variant], label=variant)
        left.fill_between(k, low, high, color=colors[variant], alpha=0.12, linewidth=0)
        f_point, f_low, f_high = (float(np.ravel(x)[0]) for x in finals[variant]["IQM"])
        right.barh(i, f_point, color=colors[variant])
        right.errorbar(
            f_point, i, xerr=[[f_point - f_low], [f_high - f_point]], color="k", capsize=3
        )
    left.set_title(
        f"Mean normalised score, {', '.join(envs)} (running mean over {SMOOTH} evaluations)",
        fontsize=8,
    )
    left.set_xlabel(scores.x_label)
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


def plot_parameter(
    points: list[Point],
    xlabel: str,
    title: str,
    out: Path,
    levels: dict[str, float] | None = None,
    log2: bool = False,
) -> Path:
    """Final score against a parameter: (x, mean, low, high, line, runs) points, one line per
    method and env (each point with its number of runs), ``levels`` as horizontal lines (the
    baseline's final score, say), and x on a log2 scale where ``log2`` (K and T, whose trend
    the report gives per doubling)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.6), dpi=120)
    methods = sorted({p[4] for p in points})
    colors = _colors(methods)
    for method in methods:
        mine = sorted(p for p in points if p[4] == method)
        xs, ys = [p[0] for p in mine], [p[1] for p in mine]
        err = [[p[1] - p[2] for p in mine], [p[3] - p[1] for p in mine]]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, color=colors[method], label=method)
        for x, y, *_, n in mine:
            ax.annotate(f"n={n}", (x, y), xytext=(4, 4), textcoords="offset points", fontsize=6)
    for (label, level), style in zip(sorted((levels or {}).items()), ("--", ":", "-.") * 9):
        ax.axhline(level, linestyle=style, linewidth=1, color="0.35", label=label)
    if log2:
        ax.set_xscale("log", base=2)
        values = sorted({p[0] for p in points})
        ax.set_xticks(values, [f"{v:g}" for v in values])
        ax.minorticks_off()
    ax.set_xlabel(xlabel)
    ax.set_ylabel("final normalised score\n(mean, 95% t interval over seeds)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------
# An algorithm's figures


def aggregate_variants(scores: Scores, baseline: str) -> tuple[list[str], list[str], list[str]]:
    """The main variants the aggregate sets side by side, those it leaves out, and its envs."""
    with_baseline = [v for v in scores.untagged(HEADLINE) if scores.envs(v, baseline)]
    # The aggregate is over the envs the baseline shares with the plain baseline and s3rl; a method
    # run on fewer envs (jsrl on Hopper only, say) stays out of it rather than shrinking it to
    # those envs. (With --baseline s3rl, over what s3rl shares with the plain baseline.)
    main = (Variant("baseline"), Variant("s3rl"))
    core = [v for v in with_baseline if v == baseline or scores.variants[v] in main]
    envs = scores.aggregate_envs(*(core if len(core) > 1 else with_baseline))
    shown = [v for v in with_baseline if set(envs) <= set(scores.envs(v))]
    return shown, [v for v in with_baseline if v not in shown], envs


def draw_figures(
    scores: Scores, references: dict[str, Any], out: Path, *, baseline: str, reps: int, paper: bool
) -> list[tuple[str, str]]:
    """Draw one algorithm's figures into ``out``: the (file name, caption) of each. Without runs
    of ``baseline`` to compare with, only the learning curves."""
    algo, figures = scores.algo, []
    main = scores.untagged(HEADLINE)
    if main:
        path = plot_env_curves(scores, main, references, out / f"{algo}_learning_curves.png")
        figures.append((path.name, "Learning curves per env"))
    if baseline not in scores.curves:
        return figures
    shown, left_out, envs = aggregate_variants(scores, baseline)
    if len(shown) > 1 and envs:
        path = plot_aggregate(
            scores, shown, out / f"{algo}_aggregate.png", reps=reps, paper=paper, envs=envs
        )
        caption = "Aggregate Mean and IQM normalised scores" + (
            " (dashed: the paper's, digitised)" if paper else ""
        )
        if left_out:
            caption += f"; {', '.join(left_out)} left out: not run on all of {', '.join(envs)}"
        if fewer := [env for env in scores.envs(*shown) if env not in envs]:
            caption += (
                f"; over {', '.join(envs)}: {', '.join(fewer)} left out, with fewer seeds so far"
            )
        figures.append((path.name, caption))
    ablation = scores.untagged(ABLATION)
    if len(ablation) >= 3 and scores.envs(*ablation):
        path = plot_ablation(scores, ablation, out / f"{algo}_ablation.png", reps=reps)
        figures.append((path.name, f"Ablation on {', '.join(scores.envs(*ablation))}"))
    return (
        figures
        + _parameter_figures(scores, references, out, baseline)
        + _variant_figures(scores, references, out, baseline)
        + _mixed_figures(scores, references, out, baseline, reps)
    )


SWEPT = ("clusters", "truncate", "teacher")  # the settings the parameter figures draw


def other_variants(scores: Scores) -> list[str]:
    """The variants made by settings no other figure draws (``s3rl [norm-frozen]``, jsrl's fixed
    schedule): all but the untagged methods and the K, T and teacher sweeps."""
    return [
        name
        for name, variant in scores.variants.items()
        if variant.parts and name in scores.raw and not variant.varies_only(*SWEPT)
    ]


def _variant_figures(
    scores: Scores, references: dict[str, Any], out: Path, baseline: str
) -> list[tuple[str, str]]:
    """Learning curves of the other variants next to their method and the baseline, on the envs
    they were run on."""
    others = other_variants(scores)
    if not others:
        return []
    methods = [scores.variants[v].method for v in others]
    context = [
        v for v in (baseline, *dict.fromkeys(methods)) if v in scores.raw and v not in others
    ]
    envs = sorted({e for v in others for e in scores.raw[v]})
    name = f"{scores.algo}_variants.png"
    plot_env_curves(
        scores, [*context, *others], references, out / name, envs=envs, title="variants"
    )
    return [(name, f"Variants: {', '.join(others)}, next to {', '.join(context)}")]


def _mixed_figures(
    scores: Scores, references: dict[str, Any], out: Path, baseline: str, reps: int
) -> list[tuple[str, str]]:
    """The mixed-starts variants next to the baseline and s3rl, over the most envs that one of
    them shares with both: the curves per env and the aggregate, the phase shaded. Those run on
    all of these envs are drawn (a pilot's variant run on fewer is in the variants figure, and
    in the mixed-starts table); the baseline and s3rl may have run on more envs."""
    reference = scores.untagged([MIXED_AGAINST])
    if not reference:
        return []
    candidates = [v for v in scores.ordered() if scores.variants[v].method in MIXED]
    shared = [scores.envs(baseline, reference[0], v) for v in candidates]
    envs = max(shared, key=len, default=[])
    mixed = [v for v, have in zip(candidates, shared) if envs and set(envs) <= set(have)]
    if not mixed:
        return []
    shown = [baseline, reference[0], *mixed]
    curves, aggregate = f"{scores.algo}_mixed_starts.png", f"{scores.algo}_mixed_aggregate.png"
    plot_env_curves(scores, shown, references, out / curves, envs=envs, title="mixed starts")
    plot_aggregate(scores, shown, out / aggregate, reps=reps, paper=False)
    named = f"{', '.join(mixed)} next to {baseline} and {reference[0]}"
    return [
        (curves, f"Mixed starts per env: {named}"),
        (
            aggregate,
            f"Mixed starts, Mean and IQM normalised scores over {', '.join(envs)}: {named}",
        ),
    ]


def _points(lines: list[Line]) -> tuple[list[Point], set[str], bool]:
    """The lines' cells as points (the mean with its t interval, as the per-env table has
    them), the envs of the lines, and whether their x is drawn on a log2 axis."""
    points = [
        (c.x, *t_interval(c.finals), line.name, len(c.finals)) for line in lines for c in line.cells
    ]
    return points, {line.env for line in lines}, any(line.log2 for line in lines)


def _baseline_levels(scores: Scores, baseline: str, envs: set[str]) -> dict[str, float]:
    """The baseline's mean final score on each of ``envs`` it ran on, with its number of runs."""
    levels = {}
    for env in sorted(envs & set(scores.envs(baseline))):
        finals = scores.finals(baseline, env)
        levels[f"{baseline} ({env}), n={len(finals)}"] = float(finals.mean())
    return levels


def _parameter_figures(
    scores: Scores, references: dict[str, Any], out: Path, baseline: str
) -> list[tuple[str, str]]:
    """Final score against K, T and the teacher's score, for the variants a sweep made."""
    figures = []
    for key, prefix, label in SETTINGS:
        points, envs, log2 = _points(setting_lines(scores, key))
        if points:
            name = f"{scores.algo}_sweep_{prefix}.png"
            plot_parameter(
                points,
                label,
                f"{scores.algo.upper()}: final score against {prefix}",
                out / name,
                levels=_baseline_levels(scores, baseline, envs),
                log2=log2,
            )
            figures.append((name, f"Final score against {label}"))
    points, envs, log2 = _points(teacher_lines(scores, references))
    if points:
        name = f"{scores.algo}_sweep_teacher.png"
        plot_parameter(
            points,
            "the teacher's normalised score",
            f"{scores.algo.upper()}: final score against the teacher",
            out / name,
            levels=_baseline_levels(scores, baseline, envs),
            log2=log2,
        )
        figures.append((name, "Final score against the teacher's score"))
    return figures


# --------------------------------------------------------------------------------------
# Any runs' learning curves (the demo's)


def read_curve(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean return, std of the episodes) of one run's evaluations.csv."""
    steps, means, stds = RunDir(Path(path).parent).curve()
    return np.array(steps), np.array(means), np.array(stds)


def plot_curves(
    curves: dict[str, list[str | Path]],
    out: str | Path,
    *,
    title: str = "",
    phase_steps: int | None = None,
) -> Path:
    """One line per label: the mean over its runs, with a band of ±1 standard error (or, for a
    single run, ±1 std of its evaluation episodes); the snapshot phase shaded."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    if phase_steps:
        ax.axvspan(0, phase_steps, color="0.9", label="snapshot phase")
    for label, paths in curves.items():
        runs = [read_curve(p) for p in paths]
        length = min(len(r[0]) for r in runs)
        steps = runs[0][0][:length]
        means = np.stack([r[1][:length] for r in runs])
        mean = means.mean(0)
        band = means.std(0, ddof=1) / np.sqrt(len(runs)) if len(runs) > 1 else runs[0][2][:length]
        (line,) = ax.plot(steps, mean, label=f"{label} ({len(runs)} run{'s' * (len(runs) > 1)})")
        ax.fill_between(steps, mean - band, mean + band, color=line.get_color(), alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out)
    plt.close(fig)
    return out
