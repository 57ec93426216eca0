"""The markdown of reports: how the numbers are made, each algorithm's tables and observations."""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..runs import RunDir
from .figures import PAPER_NAMES, aggregate_variants, paper_curves
from .parameters import SETTINGS, Line, setting_lines, teacher_lines, trend
from .scores import HEADLINE, MIXED, MIXED_AGAINST, Run, Scores, Variant, card_of
from .stats import (
    MIN_SEEDS_FOR_A_VERDICT,
    SMOOTH,
    bootstrap_ratio,
    final_score,
    interval_estimates,
    probability_of_improvement,
    sample_efficiency_ratio,
    score_at,
    t_interval,
    welch_interval,
)

MAIN = tuple(Variant(m) for m in HEADLINE)  # the variants with a line in headline.json

Interval = tuple[float, float, float]


def _count(n: int, noun: str) -> str:
    """``n`` and ``noun``, plural unless ``n`` is 1: "1 run", "3 runs"."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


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
            share = "<1%" if interval[2] < 0.005 else f"{interval[2]:.0%}"
            text += f" ({share} of resamples never reached it)"
    return text


def _references_table(
    runs: Sequence[Run], references: dict[str, dict[str, dict[str, Any]]]
) -> list[str]:
    """Each env's random return and, per algorithm with runs there, the teacher's return that
    normalises them (and whose card it is)."""
    algos = sorted({r.algo for r in runs})
    lines = [
        "| env | random | " + " | ".join(f"teacher ({a.upper()} runs)" for a in algos) + " |",
        "|---|---|" + "---|" * len(algos),
    ]
    for env in sorted({r.env_id for r in runs}):
        mine = {a: references[a][env] for a in algos if env in references.get(a, {})}
        random = next(iter(mine.values()))["random"]
        cells = [
            f"{mine[a]['teacher']:.1f} ({card_of(mine[a])})" if a in mine else "–" for a in algos
        ]
        lines.append(f"| {env} | {random:.1f} | " + " | ".join(cells) + " |")
    return lines


def header_section(
    runs: Sequence[Run],
    roots: Sequence[str | Path],
    references: dict[str, dict[str, dict[str, Any]]],
    *,
    reps: int,
    command: str,
    x: str = "student-steps",
    left_out: Mapping[str, int] | None = None,
) -> list[str]:
    """The report's title, how its numbers are made, the references, and the runs left out:
    unfinished ones, and those of the envs in ``left_out`` (env -> its runs; no teacher's return
    to normalise them with)."""
    unfinished = [r for r in runs if not r.finished]
    md: list[str] = [
        "# snapshotrl report",
        "",
        f"Generated {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} from {len(runs)} runs in "
        + ", ".join(f"`{r}`" for r in roots)
        + (f" with `{command}`" if command else "")
        + ".",
        "",
        "## How the numbers are made",
        "",
        "- **Normalised score** = (return − random) / (teacher − random), per env: 0 is random play, "
        "1 the teacher. `random`: mean return of uniform random actions; `teacher`: the card of the built-in teacher that "
        "`--teacher builtin` gives a student of the run's algorithm, the one its s3rl runs learn from (its own algorithm's where one "
        "ships, else the first shipped of TD3's, SAC's and PPO's). Both are below, stored in `reference_scores.json`.",
        "- A run's **score at a step** is its evaluation there (mean of its deterministic evaluation episodes); "
        "its **final score** is the mean of its evaluations in the last 10% of its steps.",
        "- **Mean** and **IQM** (interquartile mean) over envs and seeds with **95% stratified bootstrap CIs** "
        f"({reps} resamples of the seeds within each env, `rliable`). **P(improvement)**: the probability that a "
        "run of the method beats a run of the baseline on the same env.",
        "- **Per env**, where there are only a few seeds, intervals are Student / Welch t intervals, with n (the runs "
        "they rest on) beside each: a bootstrap over 3 seeds cannot be wider than their range and would be far too "
        "narrow. A per-env verdict (*higher*, *lower*) needs Welch's 95% interval of the difference to exclude 0 "
        f"and at least {MIN_SEEDS_FOR_A_VERDICT} runs a side.",
        *_steps_lines(x),
        "- **Sample-efficiency ratio** = steps the baseline needs to reach a score ÷ steps the method needs, at the "
        "baseline's final score and at 50% of it, on curves averaged over seeds (and envs, for the aggregate) and "
        f"smoothed over {SMOOTH} evaluations; 95% CI from resampling seeds. `<x` : the method never reached the "
        "score (x is what the ratio would be had it reached it right after its last step).",
        "",
        *_references_table(runs, references),
        "",
    ]
    if left_out:
        md += [
            f"**Envs left out ({len(left_out)}):** "
            + ", ".join(f"{e} ({n} runs)" for e, n in sorted(left_out.items()))
            + ": no teacher's return to normalise their runs with (no built-in teacher with a "
            "score on its card; give one "
            'in a `--references` file, `{"<env>": {"teacher": <return>}}`, or for one algorithm '
            '`{"<env>": {"td3": {"teacher": <return>}}}`).',
            "",
        ]
    if unfinished:
        md += [
            f"**Not finished, left out ({len(unfinished)}):** "
            + ", ".join(
                f"`{r.path.name}` ({int(r.steps[-1]) if len(r.steps) else 0:,} of "
                f"{int(r.config['total_timesteps']):,} steps)"
                for r in unfinished
            ),
            "",
        ]
    return md


def _steps_lines(x: str) -> list[str]:
    """What the report's steps count."""
    if x == "all-steps":
        return [
            "- **Steps are all environment steps**: the student's, the teacher's online (JSRL's roll-ins, "
            "`teacher_steps` in evaluations.csv) and the teacher's collection episodes before training (the "
            "snapshot methods' dataset, `teacher_env_steps` in sources.json). Each run's evaluations are placed at "
            "their count of all steps; a curve's value at a step is its last evaluation at or before it.",
        ]
    return [
        "- **Steps are the student's environment steps** (`--x student-steps`). Not counted: the teacher's "
        "collection episodes of the snapshot methods (taken once, before training) and JSRL's teacher roll-ins "
        "(online, inside `reset()`); `--x all-steps` counts them.",
    ]


def _versions_section(runs: Sequence[Run]) -> list[str]:
    """One line per set of package versions with the runs made under it; the snapshotrl commits
    each started from (many, over a reproduction made in several sessions) go on a line below,
    and a resume under other versions says only what it changed."""
    groups: dict[str, dict[str, Any]] = {}
    for run in runs:
        path = RunDir(run.path).versions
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
            group["resumes"].append(
                f"  - {run.path.name} resumed with {', '.join(changed) or 'the same versions'}"
            )
    md = []
    for line, group in sorted(groups.items()):
        md.append(f"- {line}: {_count(group['runs'], 'run')}")
        if group["commits"]:
            md.append(
                "  - snapshotrl commits: "
                + ", ".join(f"{c} ({n})" for c, n in sorted(group["commits"].items()))
            )
        md += sorted(group["resumes"])
    return md


def _run_times_section(runs: Sequence[Run]) -> list[str]:
    """How long the finished runs took, by algorithm, env and processor: to plan a sweep by."""
    times: dict[tuple[str, str, str], list[tuple[float, int]]] = {}
    for run in runs:
        timing = RunDir(run.path).timing()
        if timing is not None:
            cpu, seconds, steps = timing
            times.setdefault((run.algo, run.env_id, cpu), []).append((seconds, steps))
    if not times:
        return []
    md = [
        "Wall time of each finished run, as its `evaluations.csv` records it (training, "
        "evaluations and checkpoints; a resumed run's parts added up), by the processor its "
        "`versions.json` names. What else ran on the machine meanwhile is not known: for "
        "planning, not for benchmarks (`benchmarks/`).",
        "",
        "| algo | env | processor | runs | steps | minutes a run, median (range) | steps/s, median |",
        "|---|---|---|---|---|---|---|",
    ]
    for (algo, env_id, cpu), done in sorted(times.items()):
        minutes = np.array([seconds for seconds, _ in done]) / 60
        rates = [steps / seconds for seconds, steps in done]
        steps = sorted({steps for _, steps in done})
        md.append(
            f"| {algo} | {env_id} | {cpu} | {len(done)} | "
            + ", ".join(f"{s:,}" for s in steps)
            + f" | {np.median(minutes):.0f} ({minutes.min():.0f}-{minutes.max():.0f}) "
            f"| {np.median(rates):.0f} |"
        )
    return md


def _version_text(key: str, value: Any) -> str:
    return f"commit {str(value)[:7]}" if key == "snapshotrl_commit" else f"{key} {value}"


# --------------------------------------------------------------------------------------
# One algorithm's section


def algo_section(
    scores: Scores,
    figures: list[tuple[str, str]],
    *,
    baseline: str,
    reps: int,
    paper: bool,
    references: dict[str, Any],
) -> tuple[list[str], dict[str, Any]]:
    """One algorithm's section of the report (its figures already drawn), and its headline
    numbers. ``references``: the envs' random and teacher returns, for the teacher sweep's x."""
    variants = scores.ordered()
    md = [
        f"## {scores.algo.upper()}",
        "",
        *_runs_left_out(scores),
        *_runs_table(scores, variants),
        *_final_scores_table(scores, variants, reps),
    ]
    if baseline not in scores.curves:
        md += [f"No `{baseline}` runs for {scores.algo}: no comparisons.", ""]
        return md + [f"![{t}]({n})" for n, t in figures] + [""], {}
    comparisons = [
        _compare(scores, v, baseline, reps) for v in variants if scores.envs(v, baseline)
    ]
    md += (
        _against_baseline_table(scores, comparisons, baseline, reps=reps)
        + _observations(scores, comparisons, baseline, reps)
        + _phase_end_table(scores, comparisons, baseline)
        + _mixed_starts_table(scores, baseline)
        + _phase_split_table(scores)
        + _parameter_table(scores, references)
    )
    shown, _, envs = aggregate_variants(scores, baseline)
    if len(shown) > 1 and envs and paper and scores.algo in paper_curves():
        md += _paper_comparison(scores, shown, envs)
    headline = {
        f"{scores.algo}/{c.variant}": _headline_entry(scores, c, baseline, reps)
        for c in comparisons
        if c.poi is not None and scores.variants[c.variant] in MAIN
    }
    md += ["### Figures", ""] + [
        f"**{caption}**\n\n![{caption}]({name})\n" for name, caption in figures
    ]
    return md, headline


def _parameter_table(scores: Scores, references: dict[str, Any]) -> list[str]:
    """Final score against K, T and the teacher's score, where a sweep varied them: each cell in
    numbers, and the trend over the line's runs."""
    rows = []
    lines: list[tuple[str, Line]] = [
        (short, line) for key, short, _ in SETTINGS for line in setting_lines(scores, key)
    ]
    lines += [("teacher", line) for line in teacher_lines(scores, references)]
    for setting, line in lines:
        cells = "; ".join(
            f"{c.x:{'g' if line.log2 else '.2f'}}: "
            f"{_fmt(*t_interval(c.finals), seeds=len(c.finals))}, n = {len(c.finals)}"
            for c in line.cells
        )
        found = trend(line)
        if found is None:
            slope, verdict = "–", "too few runs for a slope"
        else:
            slope = f"{found.slope:+.3f} [{found.low:+.3f}, {found.high:+.3f}]"
            if not line.decides:
                fewest = MIN_SEEDS_FOR_A_VERDICT
                verdict = f"too few seeds to tell (fewer than 2 values with {fewest} runs)"
            else:
                verdict = _verdict(found.low, found.high, "rises", "falls", "no clear slope")
        rows.append(f"| {setting} | {line.name} | {cells} | {slope} | {line.runs} | {verdict} |")
    if not rows:
        return []
    return [
        "### Final score against K, T and the teacher",
        "",
        "Each value of a setting a sweep varied, with the final normalised score of its runs: "
        "mean [95% t interval], n = its runs; the method's own runs on the env are the cell of "
        "its defaults (for the teacher: the built-in one). Slope: the least-squares slope of "
        "the runs' final scores on log2 K or log2 T (the change per doubling), or on the "
        "teacher's normalised score (the change from a teacher at 0 to one at 1), with its 95% t "
        "interval over the line's runs; *rises* or *falls* only where the interval excludes 0 "
        f"and at least two values have {MIN_SEEDS_FOR_A_VERDICT} runs or more. A variant that "
        "changes more than one setting (a K x T grid's off-axis cells) is in the per-env table "
        "only; runs whose config.json does not record the setting are left out.",
        "",
        "| setting | method (env) | final score at each value | slope [95% t] | runs | verdict |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _runs_left_out(scores: Scores) -> list[str]:
    """What became of the runs longer than the rest, and of those far shorter."""
    last = int(scores.steps[-1])
    ends = [int(r.steps[-1]) for rs in scores.runs.values() for e in rs.values() for r in e]
    md = []
    longer = sorted(set(ends) - {last})
    if scores.x == "all-steps":
        md += [
            f"Counting all env steps, the runs are compared up to {last:,}, as far as every run's count "
            "reaches: a run whose teacher took more steps has taken fewer student steps by then.",
            "",
        ]
        if scores.steps_unknown:
            md += [
                f"**Teacher steps not known, left out ({len(scores.steps_unknown)}):** "
                + ", ".join(f"`{r.path.name}`" for r in scores.steps_unknown)
                + " (made before evaluations.csv recorded `teacher_steps`).",
                "",
            ]
    elif longer:
        md += [
            f"Runs longer than {last:,} steps ({', '.join(f'{s:,}' for s in longer)}) are cut to "
            f"{last:,}, the last step all runs were evaluated at, so that all are compared on "
            "the same steps; report them apart for their whole length.",
            "",
        ]
    if scores.too_short:
        md += [
            f"**Shorter than half the longest run ({max(ends):,} steps), left out ({len(scores.too_short)}):** "
            + ", ".join(f"`{r.path.name}` ({int(r.steps[-1]):,} steps)" for r in scores.too_short)
            + "; report them apart.",
            "",
        ]
    return md


def _runs_table(scores: Scores, variants: Sequence[str]) -> list[str]:
    """Each variant's runs per env: their seeds, steps, each run's final return (an outlier
    shows here, where a mean ± std hides which run it was) and settings."""
    md = [
        "### Runs",
        "",
        "| variant | env | seeds | steps | final return, seed by seed | settings off their defaults |",
        "|---|---|---|---|---|---|",
    ]
    for variant in variants:
        for env, runs in sorted(scores.runs[variant].items()):
            off = sorted({r.tag for r in runs})
            finals = ", ".join(f"{x:.0f}" for x in scores.finals(variant, env, raw=True))
            md.append(
                f"| {variant} | {env} | {', '.join(str(r.seed) for r in runs)} | {int(scores.steps[-1]):,} | "
                f"{finals} | {'; '.join(t.replace('__', ', ') for t in off if t) or 'none'} |"
            )
    return md + [""]


def _final_scores_table(scores: Scores, variants: Sequence[str], reps: int) -> list[str]:
    """Each variant's final score on each env, in returns and normalised."""
    all_envs = sorted({e for v in variants for e in scores.raw[v]})
    md = [
        "### Final scores per env",
        "",
        "Return: mean ± std over seeds; normalised: mean [95% t interval over seeds], n = its runs.",
        "",
        "| variant | " + " | ".join(all_envs) + " |",
        "|---|" + "---|" * len(all_envs),
    ]
    for variant in variants:
        cells = []
        for env in all_envs:
            if env not in scores.raw[variant]:
                cells.append("–")
                continue
            raw, norm = scores.finals(variant, env, raw=True), scores.finals(variant, env)
            spread = f" ± {raw.std():.0f}" if len(raw) > 1 else ""
            interval = _fmt(*t_interval(norm), seeds=len(raw))
            n = f", n = {len(raw)}" if len(raw) > 1 else ""
            cells.append(f"{raw.mean():.0f}{spread} ({interval}{n})")
        md.append(f"| {variant} | " + " | ".join(cells) + " |")
    return md + [""]


@dataclass
class _Comparison:
    """A variant against the baseline, aggregated over the envs both have runs on."""

    variant: str
    envs: list[str]  # the aggregates' (Scores.aggregate_envs)
    all_envs: list[str]  # every env both have runs on: the per-env lines
    seeds: int  # per env, in the aggregates
    mean: Interval  # of the final normalised scores: point and 95% CI
    iqm: Interval
    poi: Interval | None = None  # P(variant > baseline); None for the baseline itself
    # fraction of the baseline's final score -> (sample-efficiency ratio, its bootstrap interval)
    ratios: dict[float, tuple[dict[str, Any], Interval]] = field(default_factory=dict)
    few: bool = False  # one seed on a side: no interval to speak of


def _mean_iqm(finals: np.ndarray, reps: int) -> tuple[Interval, Interval]:
    """The Mean and IQM of a ``(runs, tasks)`` matrix of final scores, each with its interval."""
    estimates = interval_estimates({"x": finals}, reps=reps)["x"]
    mean, iqm_ = (tuple(float(np.ravel(a)[0]) for a in estimates[k]) for k in ("Mean", "IQM"))
    return mean, iqm_


def _compare(scores: Scores, variant: str, baseline: str, reps: int) -> _Comparison:
    """The aggregates of ``variant`` (over Scores.aggregate_envs) and, unless it is the
    baseline, how it does against it."""
    envs = scores.aggregate_envs(variant, baseline)
    mean, iqm_ = _mean_iqm(scores.matrix(variant, envs, final=True), reps)
    seeds = scores.matrix(variant, envs).shape[0]
    comparison = _Comparison(variant, envs, scores.envs(variant, baseline), seeds, mean, iqm_)
    if variant == baseline:
        return comparison
    x, y = scores.matrix(variant, envs, final=True), scores.matrix(baseline, envs, final=True)
    comparison.poi = probability_of_improvement(x, y, reps=reps)
    b_curves, m_curves = scores.matrix(baseline, envs), scores.matrix(variant, envs)
    for fraction in (1.0, 0.5):
        ratio = sample_efficiency_ratio(
            scores.steps, b_curves.mean((0, 1)), m_curves.mean((0, 1)), fraction
        )
        comparison.ratios[fraction] = (
            ratio,
            bootstrap_ratio(scores.steps, b_curves, m_curves, fraction, reps=reps),
        )
    comparison.few = min(seeds, y.shape[0]) < 2
    return comparison


def _against_baseline_table(
    scores: Scores, comparisons: Sequence[_Comparison], baseline: str, *, reps: int
) -> list[str]:
    """A row per variant: its aggregates, P(improvement) and sample-efficiency ratios."""
    md = [
        "### Against the baseline",
        "",
        f"Normalised final scores; ratio = {baseline}'s steps ÷ the method's. Aggregates take the same "
        "number of seeds on every env (rliable's stratified bootstrap needs a full matrix): the first n "
        "by seed (`runs` = n × envs), over the envs both have at least n runs on, n chosen to keep the "
        "most runs (at a tie, more envs), so that an env with fewer seeds than the rest so far stays out "
        "rather than cutting every env to its seeds. The per-env tables and lines use all runs.",
        "",
        "| variant | envs | runs | Mean | IQM | P(variant > baseline) | ratio at baseline's final | ratio at 50% of it |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in comparisons:
        row = (
            f"| {c.variant} | {', '.join(c.envs)} | {c.seeds * len(c.envs)} | {_fmt(*c.mean, seeds=c.seeds)} | "
            f"{_fmt(*c.iqm, seeds=c.seeds)} |"
        )
        if c.poi is None:
            md.append(row + " – | – | – |")
            continue
        at, half = (
            _ratio_text(c.ratios[f][0], None if c.few else c.ratios[f][1]) for f in (1.0, 0.5)
        )
        md.append(row + f" {_fmt(*c.poi, seeds=1 if c.few else 2)} | {at} | {half} |")
    notes = [
        f"- {c.variant}: {env} left out of the aggregates ({_seed_counts(scores, c, env, baseline)}, "
        f"against {c.seeds} in them)"
        for c in comparisons
        for env in c.all_envs
        if env not in c.envs
    ]
    notes += _baseline_on_other_envs(scores, comparisons, baseline, reps)
    return md + ([""] + notes if notes else [])


def _baseline_on_other_envs(
    scores: Scores, comparisons: Sequence[_Comparison], baseline: str, reps: int
) -> list[str]:
    """A line per set of envs that variants' rows are over and the baseline's own row is not (or
    not at the same seeds): the baseline's Mean and IQM there, what those rows read against."""
    own = next((c for c in comparisons if c.variant == baseline), None)
    groups: dict[tuple[str, ...], list[str]] = {}
    for c in comparisons:
        if c.variant != baseline:
            groups.setdefault(tuple(c.envs), []).append(c.variant)
    lines = []
    for envs, variants in groups.items():
        finals = scores.matrix(baseline, envs, final=True)
        seeds = finals.shape[0]
        if own is not None and (own.envs, own.seeds) == (list(envs), seeds):
            continue
        mean, iqm_ = _mean_iqm(finals, reps)
        lines.append(
            f"- On {', '.join(envs)} (the envs of {', '.join(variants)}; not the {baseline} "
            f"row's): {baseline}'s Mean is {_fmt(*mean, seeds=seeds)} and its IQM "
            f"{_fmt(*iqm_, seeds=seeds)} ({seeds * len(envs)} runs)"
        )
    return lines


def _seed_counts(scores: Scores, c: _Comparison, env: str, baseline: str) -> str:
    counts = [len(scores.curves[v][env]) for v in (c.variant, baseline)]
    if counts[0] == counts[1]:
        return f"{_count(counts[0], 'run')} a side"
    return f"{_count(counts[0], 'run')} of it, {counts[1]} of {baseline}"


def _headline_entry(scores: Scores, c: _Comparison, baseline: str, reps: int) -> dict[str, Any]:
    """The numbers headline.json keeps of a main variant against the baseline."""
    y = scores.matrix(baseline, c.envs, final=True)

    def ratio(fraction: float) -> dict[str, Any]:
        value, interval = c.ratios[fraction]
        return {**value, "ci": interval[:2], "never_reached_fraction": interval[2]}

    phase_end = {
        env: {
            "steps": end.steps,
            "score": end.score,
            "baseline": end.baseline,
            "difference": end.difference[0],
            "ci": None if min(end.runs) < 2 else end.difference[1:],
            "runs": end.runs,
        }
        for env in c.all_envs
        if (end := _phase_end(scores, c, env, baseline)) is not None
    }
    return {
        "envs": c.envs,
        "left_out_envs": [env for env in c.all_envs if env not in c.envs],
        "runs": c.seeds * len(c.envs),
        "steps": int(scores.steps[-1]),
        "final_mean": c.mean,
        "final_iqm": c.iqm,
        "baseline_final_mean": tuple(
            float(np.ravel(a)[0]) for a in interval_estimates({"b": y}, reps=reps)["b"]["Mean"]
        ),
        "probability_of_improvement": c.poi,
        "ratio_at_baseline_final": ratio(1.0),
        "ratio_at_half": ratio(0.5),
        "phase_end": phase_end,  # env -> the variant against the baseline where its phase ends
    }


def _observations(
    scores: Scores, comparisons: Sequence[_Comparison], baseline: str, reps: int
) -> list[str]:
    """A line per variant and env on which it was compared with the baseline."""
    lines = [
        _env_observation(scores, c, env, baseline, reps)
        for c in comparisons
        if c.poi is not None
        for env in c.all_envs
    ]
    return [
        "",
        "### What the numbers show, env by env",
        "",
        "Generated from the runs: differences of final normalised scores with 95% Welch t intervals over "
        f"seeds (n = runs of each side); *higher* or *lower* only where the interval excludes 0 and each side "
        f"has at least {MIN_SEEDS_FOR_A_VERDICT} runs. Speed: sample-efficiency ratios with 95% bootstrap "
        "intervals over seeds, rough at a few runs a side.",
        "",
        *lines,
        "",
    ]


def _env_observation(scores: Scores, c: _Comparison, env: str, baseline: str, reps: int) -> str:
    """How a variant's final score and its speed compare with the baseline's on one env."""
    xb, yb = scores.finals(c.variant, env), scores.finals(baseline, env)
    difference, verdict = _difference_text(_difference(xb, yb), min(len(xb), len(yb)))
    final, half = (
        f"{what} {_reached(scores, c, env, baseline, fraction, reps)}"
        for fraction, what in ((1.0, "final score"), (0.5, "half of it"))
    )
    return (
        f"- {env}, {c.variant}: final normalised score {xb.mean():.2f} vs {yb.mean():.2f} for "
        f"{baseline}: {difference} (n = {len(xb)} vs {len(yb)}), {verdict}; reaches {baseline}'s "
        f"{final}, {half}."
    )


def _difference(x: np.ndarray, y: np.ndarray) -> Interval:
    """Mean(x) - mean(y) with Welch's 95% interval (NaN bounds with one run on a side)."""
    if min(len(x), len(y)) < 2:
        return float(x.mean() - y.mean()), float("nan"), float("nan")
    return welch_interval(x, y)


def _difference_text(difference: Interval, fewest: int) -> tuple[str, str]:
    """A difference with its interval, and what the interval says given the runs of the smaller
    side."""
    d, low, high = difference
    if fewest < 2:
        text = f"{d:+.2f} (no interval with one run on a side)"
    else:
        text = f"{d:+.2f} [{low:+.2f}, {high:+.2f}]"
    if fewest < MIN_SEEDS_FOR_A_VERDICT:
        verdict = f"too few seeds to tell (fewer than {MIN_SEEDS_FOR_A_VERDICT} on a side)"
    else:
        verdict = _verdict(low, high, "higher", "lower", "not clearly different")
    return text, verdict


def _verdict(low: float, high: float, above: str, below: str, spans: str) -> str:
    """What a 95% interval says of 0: ``above`` or ``below`` it (in bold) where it excludes it."""
    if low > 0:
        return f"**{above}**"
    if high < 0:
        return f"**{below}**"
    return f"{spans} (the interval spans 0)"


@dataclass
class _PhaseEnd:
    """A variant against the baseline on one env, by the step its snapshot phase ends."""

    steps: int
    score: float  # the variant's mean normalised score by then
    baseline: float  # the baseline's
    difference: Interval  # with Welch's 95% interval (NaN bounds with one run on a side)
    runs: tuple[int, int]  # the variant's, the baseline's


def _phase_end(scores: Scores, c: _Comparison, env: str, baseline: str) -> _PhaseEnd | None:
    """``c.variant`` against the baseline on ``env`` where its phase ends (None: it has no phase
    inside the runs, or it is the baseline)."""
    phase = scores.phase_steps(c.variant) if c.poi is not None else 0
    if not phase or phase >= scores.steps[-1]:
        return None
    x, y = (
        np.array([score_at(scores.steps, curve, phase) for curve in scores.curves[v][env]])
        for v in (c.variant, baseline)
    )
    return _PhaseEnd(phase, float(x.mean()), float(y.mean()), _difference(x, y), (len(x), len(y)))


def _phase_end_table(
    scores: Scores, comparisons: Sequence[_Comparison], baseline: str
) -> list[str]:
    """Each variant with a snapshot phase against the baseline where its phase ends: the dip
    that starting from snapshots costs, if any, while the student is judged from the env's own
    starts."""
    rows = []
    for c in comparisons:
        for env in c.all_envs:
            if (end := _phase_end(scores, c, env, baseline)) is None:
                continue
            difference = ": ".join(_difference_text(end.difference, min(end.runs)))
            rows.append(
                f"| {c.variant} | {env} | {end.steps:,} | {end.score:.2f} | {end.baseline:.2f} | "
                f"{difference} | {end.runs[0]} vs {end.runs[1]} |"
            )
    if not rows:
        return []
    return [
        "### At the end of the snapshot phase",
        "",
        f"Normalised score by the step the phase ends (the mean of each run's last {SMOOTH} evaluations up "
        f"to it), against {baseline}'s by the same step; difference with a 95% Welch t interval over seeds. "
        "The student is evaluated from the env's own starts all along, so a negative difference is what "
        "the phase's snapshot starts cost it by then.",
        "",
        f"| variant | env | phase ends | score | {baseline} | difference | runs |",
        "|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _per_run(
    scores: Scores, variant: str, envs: Sequence[str], measure: Callable[[np.ndarray], float]
) -> np.ndarray:
    """``measure`` of each run of ``variant``, averaged over ``envs`` (as many runs per env as
    the env with the fewest, as in the aggregates)."""
    curves = scores.matrix(variant, envs)
    return np.array([np.mean([measure(curve) for curve in run]) for run in curves])


def _mixed_starts_table(scores: Scores, baseline: str) -> list[str]:
    """Each s3rl+mix and s3rl+stall variant against the two things plain starts in the phase are
    for: no dip where the phase ends (at least the baseline's score there) and at the end at
    least s3rl's final score; per env, and over the envs all three have runs on."""
    mixed = [v for v in scores.ordered() if scores.variants[v].method in MIXED]
    reference = scores.untagged([MIXED_AGAINST])
    if not mixed or not reference:
        return []
    reference, rows = reference[0], []
    for variant in mixed:
        envs = scores.envs(variant, baseline, reference)
        phase = scores.phase_steps(variant)
        if not phase or phase >= scores.steps[-1]:
            continue
        for group in [[env] for env in envs] + ([envs] if len(envs) > 1 else []):
            cells = []
            for other, measure in (
                (baseline, lambda c: score_at(scores.steps, c, phase)),
                (reference, lambda c: final_score(scores.steps, c)),
            ):
                x, y = (_per_run(scores, v, group, measure) for v in (variant, other))
                difference = ": ".join(_difference_text(_difference(x, y), min(len(x), len(y))))
                cells.append(
                    f"{x.mean():.2f} | {y.mean():.2f} | {difference} | {len(x)} vs {len(y)}"
                )
            where = group[0] if len(group) == 1 else f"mean of {len(group)} envs"
            rows.append(f"| {variant} | {where} | {phase:,} | {' | '.join(cells)} |")
    if not rows:
        return []
    return [
        "### Mixed starts against their two targets",
        "",
        f"Plain starts are mixed into the snapshot phase (`{MIXED[0]}` by a chance, `{MIXED[1]}` "
        f"whenever the student's plain returns stop rising) to remove the dip that the "
        f"phase's snapshot starts cost by its end without losing what they bring at the end. So each "
        f"variant is held to two numbers: its normalised score where its phase ends against "
        f"{baseline}'s (as in the table above), and its final score against {reference}'s. "
        f'Differences with a 95% Welch t interval over runs. A "mean of N envs" row averages each '
        f"run's score over the envs first (runs matched by their order, as many per env as the env "
        f"with the fewest).",
        "",
        f"| variant | env | phase ends | by then | {baseline} | difference | runs | final | "
        f"{reference} | difference | runs |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows,
        "",
    ]


def _phase_split_table(scores: Scores) -> list[str]:
    """How the phase's steps went between snapshot and plain starts, for the variants that mix
    the two (and s3rl's, all from snapshots, beside them), from the runs that recorded it."""
    rows, mixed = [], False
    for variant in scores.ordered():
        if scores.variants[variant].method not in (*MIXED, MIXED_AGAINST):
            continue
        for env, runs in sorted(scores.runs[variant].items()):
            split = [
                r.phase
                for r in runs
                if r.phase and r.phase["snapshot_steps"] + r.phase["plain_steps"]
            ]
            if not split:
                continue
            share = np.array(
                [p["snapshot_steps"] / (p["snapshot_steps"] + p["plain_steps"]) for p in split]
            )
            starts = np.array(
                [p["snapshot_starts"] / (p["snapshot_starts"] + p["plain_starts"]) for p in split]
            )
            mixed |= scores.variants[variant].method in MIXED
            rows.append(
                f"| {variant} | {env} | {share.mean():.0%} ({share.min():.0%} to "
                f"{share.max():.0%}) | {starts.mean():.0%} | {len(split)} of {len(runs)} |"
            )
    if not mixed:  # s3rl's alone: all its steps are from snapshots
        return []
    return [
        "**Where the phase's steps went.** The share of the phase's steps taken in episodes "
        "that started from a snapshot (mean over runs, and their range), and the share of the "
        "phase's episodes that did; a plain episode is as long as the env lets it be, a "
        "snapshot one at most T steps. From the runs whose `done.json` records it.",
        "",
        "| variant | env | snapshot steps | snapshot starts | runs |",
        "|---|---|---|---|---|",
        *rows,
        "",
    ]


def _reached(
    scores: Scores, c: _Comparison, env: str, baseline: str, fraction: float, reps: int
) -> str:
    """How fast a variant reaches ``fraction`` of the baseline's final score on one env."""
    b_env, m_env = scores.curves[baseline][env], scores.curves[c.variant][env]
    r = sample_efficiency_ratio(scores.steps, b_env.mean(0), m_env.mean(0), fraction)
    if min(len(b_env), len(m_env)) < 2:
        interval = None
    elif c.envs == [env]:  # the aggregate is this env, on all its seeds: same interval
        interval = c.ratios[fraction][1]
    else:
        interval = bootstrap_ratio(
            scores.steps, b_env[:, None], m_env[:, None], fraction, reps=reps
        )
    steps = "not within the run" if r["bound"] == "<" else f"{r['method_steps'] / 1000:.0f}k steps"
    return f"{_ratio_text(r, interval)} as fast ({steps} vs {r['baseline_steps'] / 1000:.0f}k)"


def _paper_comparison(scores: Scores, variants: Sequence[str], envs: Sequence[str]) -> list[str]:
    """Our mean final scores over ``envs`` next to the paper's aggregate at the same step, where
    its curves reach."""
    reference = paper_curves()
    names = PAPER_NAMES.get(scores.algo, {})
    steps = np.array(reference["steps"])
    step = int(scores.steps[-1])
    at = int(np.argmin(np.abs(steps - step)))
    spacing = float(np.median(np.diff(steps)))
    if (
        at == 0 or step > steps[-1] + 1.5 * spacing
    ):  # far shorter or longer than the curves (1M steps is in)
        return [
            "### Next to the paper",
            "",
            f"Not compared: the paper's curves are digitised every {spacing:,.0f} steps from "
            f"{int(steps[0]):,} to {int(steps[-1]):,}, and these runs end at {step:,}.",
            "",
        ]
    # Where the aggregate leaves envs out (fewer seeds so far), a second column takes every env
    # the variants share, at the seeds they all have: like for like with the paper's six, on
    # fewer runs, as soon as all six have one.
    every = scores.envs(*variants)
    seeds = min(len(scores.curves[v][e]) for v in variants for e in every)
    wider = sorted(every) != sorted(envs)
    md = [
        "### Next to the paper",
        "",
        f"Mean normalised score at step {step:,}: ours is the final score (the evaluations of the last 10% of the "
        f"steps) over {', '.join(envs)}"
        + (
            f" (the aggregates' envs), and over all {len(every)} envs these runs share, "
            f"{', '.join(every)}, at the first {f'{seeds} seeds' if seeds > 1 else 'seed'} of each"
            if wider
            else ""
        )
        + "; the paper's is its aggregate over six envs "
        f"(Hopper, Walker2d, HalfCheetah, Ant, Swimmer, Humanoid), digitised at {int(steps[at]):,} steps; the paper "
        "does not say how it normalises, so compare the gap more than the levels.",
        "",
        f"| method | ours, {_count(len(envs), 'env')} | "
        + (f"ours, {len(every)} envs ({_count(seeds, 'seed')} each) | " if wider else "")
        + "paper, 6 envs |",
        "|---|---|" + ("---|" if wider else "") + "---|",
    ]
    for variant in variants:
        ours = [float(np.mean(scores.matrix(variant, envs, final=True)))]
        if wider:
            ours.append(float(np.mean(scores.matrix(variant, every, final=True))))
        label = names.get(variant)
        theirs = (
            reference[scores.algo]["Mean"].get(label, [None] * len(steps))[at] if label else None
        )
        md.append(
            f"| {variant} | {' | '.join(f'{x:.2f}' for x in ours)} | "
            f"{'–' if theirs is None else f'{theirs:.2f} ({label})'} |"
        )
    return md + [""]
