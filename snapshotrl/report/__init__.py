"""Reports: how much faster does a method learn than the baseline, and how sure are we?

``snapshotrl report results/reproduction --out report`` reads every run directory under the
given folders (``config.json`` + ``evaluations.csv``, as ``snapshotrl train`` and ``snapshotrl
sweep`` write them) and writes ``report/report.md`` with its tables and PNG figures.

* **Normalised score** per env: ``(return - random) / (teacher - random)``, where ``random`` is
  the mean return of uniformly random actions (100 episodes, measured once and stored in
  ``reference_scores.json``) and ``teacher`` the score on the card of the built-in teacher
  that ``--teacher builtin`` gives a student of the run's algorithm (10 deterministic
  episodes): 0 is random play, 1 the teacher that algorithm's students learn from.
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

import json
import re
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import MissingDependencyError

# Also here for the code and tests that import them from snapshotrl.report, as from the module it was.
from .figures import (
    PAPER_NAMES,
    draw_figures,
    legend_panels,
    paper_curves,
    plot_ablation,
    plot_aggregate,
    plot_curves,
    plot_env_curves,
    plot_parameter,
    read_curve,
)  # noqa: F401
from .markdown import (  # noqa: F401
    _fmt,
    _paper_comparison,
    _ratio_text,
    _run_times_section,
    _versions_section,
    algo_section,
    header_section,
)
from .scores import (
    HEADLINE,
    RANDOM_EPISODES,
    X_AXES,
    Run,
    Scores,
    Variant,
    _variant_order,
    build_scores,
    find_runs,
    measure_random_return,
    normalise,
    reference_scores,
    references_by_algorithm,
    teacher_return,
)  # noqa: F401
from .stats import (  # noqa: F401
    FINAL_FRACTION,
    MIN_SEEDS_FOR_A_VERDICT,
    SMOOTH,
    bootstrap_ratio,
    difference_ci,
    final_score,
    interval_estimates,
    iqm,
    probability_of_improvement,
    sample_efficiency_ratio,
    score_at,
    smooth,
    steps_to_reach,
    t_interval,
    welch_interval,
)

__all__ = [
    "Run",
    "Variant",
    "find_runs",
    "reference_scores",
    "references_by_algorithm",
    "normalise",
    "iqm",
    "final_score",
    "score_at",
    "smooth",
    "interval_estimates",
    "probability_of_improvement",
    "sample_efficiency_ratio",
    "steps_to_reach",
    "bootstrap_ratio",
    "welch_interval",
    "t_interval",
    "write_report",
]


def write_report(
    roots: Sequence[str | Path],
    out: str | Path,
    *,
    baseline: str = "baseline",
    reps: int = 2000,
    paper: bool = True,
    references_path: str | Path | None = None,
    command: str = "",
    x: str = "student-steps",
    envs: Sequence[str] | None = None,
    algos: Sequence[str] | None = None,
) -> Path:
    """Read the runs under ``roots``, write ``out/report.md`` and its figures; returns its path.
    ``envs`` / ``algos``: only the runs on these env ids / of these algorithms (all by default),
    say the envs that have more seeds than the others, which the aggregate cuts to their seeds.
    A figure that the ``report.md`` already in ``out`` showed and this report no longer draws is
    removed, so that nothing links a figure of runs since changed; other files are left."""
    try:
        import matplotlib  # noqa: F401
        import rliable  # noqa: F401
    except ImportError:
        raise MissingDependencyError(
            "snapshotrl report needs rliable and matplotlib: pip install 'snapshotrl[experiments]'"
        ) from None
    out = Path(out)
    runs = find_runs(roots)
    if not runs:
        raise ValueError(
            f"no runs (config.json + evaluations.csv) under {', '.join(map(str, roots))}"
        )
    runs = _only(runs, "env_id", envs, "env")
    runs = _only(runs, "algo", algos, "algorithm")
    variants = sorted({r.variant for r in runs})
    if (
        baseline != "baseline" and baseline not in variants
    ):  # asked for by name: a typo, most likely
        raise ValueError(
            f"no {baseline!r} runs to compare with; the variants here: {', '.join(variants)}"
        )
    out.mkdir(parents=True, exist_ok=True)
    earlier = _figures_shown(out / "report.md")
    references = references_by_algorithm(
        {(r.env_id, r.algo) for r in runs},
        references_path or out / "reference_scores.json",
        skip_missing=True,
    )
    # An env with no teacher's return cannot be normalised: its runs are left out, and named
    # (with the algorithm, where only some of its algorithms' runs have one).
    known = lambda r: r.env_id in references.get(r.algo, {})  # noqa: E731
    some = {env for refs in references.values() for env in refs}
    left_out = Counter(
        r.env_id if r.env_id not in some else f"{r.env_id}, {r.algo.upper()} runs"
        for r in runs
        if not known(r)
    )
    if not any(known(r) for r in runs):
        missing = sorted({r.env_id for r in runs})
        raise ValueError(
            f"no teacher's return to normalise {', '.join(missing)} with: give it in a "
            f'--references file ({{"{missing[0]}": {{"teacher": ...}}}})'
        )
    runs = [r for r in runs if known(r)]
    if x not in X_AXES:
        raise ValueError(f"x must be one of {', '.join(X_AXES)}, got {x!r}")
    paper = paper and x == X_AXES[0]  # the paper's curves are over the student's steps
    md = header_section(runs, roots, references, reps=reps, command=command, x=x, left_out=left_out)
    headline: dict[str, Any] = {}
    drawn: set[str] = set()
    for algo in sorted({r.algo for r in runs if r.finished}):
        scores = build_scores(runs, references[algo], algo, x=x)
        figures = draw_figures(
            scores, references[algo], out, baseline=baseline, reps=reps, paper=paper
        )
        drawn.update(name for name, _ in figures)
        section, numbers = algo_section(
            scores, figures, baseline=baseline, reps=reps, paper=paper, references=references[algo]
        )
        md += section
        headline.update(numbers)
    times = _run_times_section(runs)
    md += ["## Run times", "", *times, ""] if times else []
    md += ["## Versions", "", *_versions_section(runs), ""]
    (out / "report.md").write_text("\n".join(md))
    (out / "headline.json").write_text(json.dumps(headline, indent=2) + "\n")
    for name in earlier - drawn:
        if (out / name).is_file():  # not a folder that happens to end in .png
            (out / name).unlink()
    return out / "report.md"


def _figures_shown(report_md: Path) -> set[str]:
    """The file names of the figures a report.md shows (``![caption](name.png)`` lines, names
    without a folder); none where there is no report.md."""
    if not report_md.is_file():
        return set()
    lines = report_md.read_text(errors="replace").splitlines()
    shown = (re.search(r"\]\(([^()/\\]+\.png)\)\s*$", x) for x in lines if x.startswith("!["))
    return {m.group(1) for m in shown if m}


def _only(runs: list[Run], field: str, wanted: Sequence[str] | None, what: str) -> list[Run]:
    """The runs whose ``field`` is one of ``wanted`` (all where it is None); a name no run has
    is an error that lists the ones there are."""
    if wanted is None:
        return runs
    there = sorted({getattr(r, field) for r in runs})
    if missing := [w for w in wanted if w not in there]:
        raise ValueError(
            f"no runs of {what} {', '.join(missing)} here; the {what}s of these runs: "
            + ", ".join(there)
        )
    return [r for r in runs if getattr(r, field) in wanted]
