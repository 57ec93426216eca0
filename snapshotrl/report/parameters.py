"""Final score against a setting that a sweep varied (K, T, the teacher): its cells and its trend.

A *line* is one method on one env; a *cell* of it is one value of the setting, with the final
scores of its runs. The method's own runs (its defaults) are the cell of the default value, on
that env only. The figures draw the cells (``figures._parameter_figures``); the report's table
gives them in numbers, with the trend over the line's runs (``trend``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .scores import Scores, normalise
from .stats import MIN_SEEDS_FOR_A_VERDICT

# The settings a sweep varies, with what the report calls them: (config key, short name, label).
SETTINGS = (
    ("clusters", "K", "K (value clusters)"),
    ("truncate", "T", "T (truncation length)"),
)


@dataclass
class Cell:
    x: float  # the setting's value (for the teacher: its normalised score)
    finals: np.ndarray  # the final normalised score of each of its runs


@dataclass
class Line:
    method: str
    env: str
    cells: list[Cell]
    log2: bool  # its trend is on log2 of the setting (K, T: per doubling), else on the setting

    @property
    def name(self) -> str:
        return f"{self.method} ({self.env})"

    @property
    def runs(self) -> int:
        return sum(len(c.finals) for c in self.cells)

    @property
    def decides(self) -> bool:
        """Whether its trend may be called: at least two values with MIN_SEEDS_FOR_A_VERDICT
        runs or more each."""
        return sum(len(c.finals) >= MIN_SEEDS_FOR_A_VERDICT for c in self.cells) >= 2


def _lines(cells: dict[tuple[str, str], dict[float, list[float]]], log2: bool) -> list[Line]:
    """The lines with more than one value of the setting: a sweep, not a single cell."""
    return [
        Line(method, env, [Cell(x, np.array(ys)) for x, ys in sorted(found.items())], log2)
        for (method, env), found in sorted(cells.items())
        if len(found) > 1
    ]


def setting_lines(scores: Scores, key: str) -> list[Line]:
    """Final score against the setting ``key`` (``clusters``, ``truncate``): a line per method
    and env, a cell per value of ``key`` among the variants of the method that nothing but
    ``key`` tells from its defaults. Each run is placed by the value its config.json records;
    a run that records none is left out."""
    cells: dict[tuple[str, str], dict[float, list[float]]] = {}
    for name in scores.curves:
        variant = scores.variants[name]
        if not variant.varies_only(key):
            continue
        for env, runs in scores.runs[name].items():
            for run, final in zip(runs, scores.finals(name, env)):
                if run.config.get(key) is not None:  # else from before it was recorded
                    line = cells.setdefault((variant.method, env), {})
                    line.setdefault(round(float(run.config[key]), 6), []).append(float(final))
    return _lines(cells, log2=True)


def teacher_lines(scores: Scores, references: dict[str, Any]) -> list[Line]:
    """Final score against the teacher's normalised score: a line per method (but the
    baseline) and env, a cell per variant that nothing but its teacher tells from the method's
    defaults (the defaults' cell is the built-in teacher's), with all its runs. The cell's x is
    the mean teacher's return (``Run.teacher_return``) of those of its runs that know it (they
    all learned from the same teacher); a variant none of whose runs knows it is left out."""
    cells: dict[tuple[str, str], dict[float, list[float]]] = {}
    for name in scores.curves:
        variant = scores.variants[name]
        if variant.method == "baseline" or not variant.varies_only("teacher"):
            continue
        for env, runs in scores.runs[name].items():
            known = [r.teacher_return for r in runs if r.teacher_return is not None]
            if not known:
                continue
            ref = references[env]
            x = float(normalise(np.array([np.mean(known)]), ref["random"], ref["teacher"])[0])
            line = cells.setdefault((variant.method, env), {})
            line.setdefault(round(x, 6), []).extend(scores.finals(name, env).tolist())
    return _lines(cells, log2=False)


@dataclass
class Trend:
    slope: float
    low: float  # its 95% t interval
    high: float


def trend(line: Line) -> Trend | None:
    """The least-squares slope of the runs' final scores on the setting (on log2 of it where
    ``line.log2``: the change per doubling), with its 95% t interval (n - 2 degrees of
    freedom); None with fewer than 3 runs, where the interval has no degrees of freedom."""
    from scipy import stats

    xs = np.concatenate([np.full(len(c.finals), c.x) for c in line.cells])
    ys = np.concatenate([c.finals for c in line.cells])
    if len(ys) < 3:
        return None
    fit = stats.linregress(np.log2(xs) if line.log2 else xs, ys)
    half = float(stats.t.ppf(0.975, len(ys) - 2)) * fit.stderr
    return Trend(float(fit.slope), float(fit.slope - half), float(fit.slope + half))
