"""Final score against a setting that a sweep varied (K, T, the teacher): its cells and its trend.

A *line* is one method on one env; a *cell* of it is one value of the setting, with the final
scores of its runs. The method's own runs (its defaults) are the cell of the default value, on
that env only. The figures draw the cells (``figures._parameter_figures``); the report's table
gives them in numbers, with the trend over the line's runs (``trend``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..wrappers import ABLATION
from .scores import Scores, normalise
from .stats import final_score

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

    @property
    def name(self) -> str:
        return f"{self.method} ({self.env})"

    @property
    def runs(self) -> int:
        return sum(len(c.finals) for c in self.cells)


def _lines(cells: dict[tuple[str, str], list[Cell]]) -> list[Line]:
    """The lines with more than one value of the setting: a sweep, not a single cell."""
    lines = []
    for (method, env), found in sorted(cells.items()):
        if len({round(c.x, 6) for c in found}) > 1:
            lines.append(Line(method, env, sorted(found, key=lambda c: c.x)))
    return lines


def setting_lines(scores: Scores, key: str) -> list[Line]:
    """Final score against the setting ``key`` (``clusters``, ``truncate``): a line per method
    of the ablation and env, a cell per variant of it that nothing but ``key`` tells from the
    method's defaults."""
    cells: dict[tuple[str, str], list[Cell]] = {}
    for name, envs in scores.curves.items():
        variant = scores.variants[name]
        if variant.method not in ABLATION or not variant.varies_only(key):
            continue
        for env, curves in envs.items():
            value = scores.runs[name][env][0].config.get(key)
            if value is None:  # a config.json from before the setting was recorded
                continue
            x = float(value)
            finals = np.array([final_score(scores.steps, c) for c in curves])
            cells.setdefault((variant.method, env), []).append(Cell(x, finals))
    return _lines(cells)


def teacher_lines(scores: Scores, references: dict[str, Any]) -> list[Line]:
    """Final score against the teacher's normalised score: a line per method (but the
    baseline) and env, a cell per variant that nothing but its teacher tells from the method's
    defaults (the defaults' cell is the built-in teacher's). The teacher's score is the mean
    over the cell's runs of their teacher's return (``Run.teacher_return``); runs that do not
    know it are left out."""
    cells: dict[tuple[str, str], list[Cell]] = {}
    for name, envs in scores.curves.items():
        variant = scores.variants[name]
        if variant.method == "baseline" or not variant.varies_only("teacher"):
            continue
        for env, curves in envs.items():
            known = [
                r.teacher_return for r in scores.runs[name][env] if r.teacher_return is not None
            ]
            if not known:
                continue
            ref = references[env]
            x = float(normalise(np.array([np.mean(known)]), ref["random"], ref["teacher"])[0])
            finals = np.array([final_score(scores.steps, c) for c in curves])
            cells.setdefault((variant.method, env), []).append(Cell(x, finals))
    return _lines(cells)


@dataclass
class Trend:
    slope: float
    low: float  # its 95% t interval
    high: float
    runs: int


def trend(line: Line, log2: bool) -> Trend | None:
    """The least-squares slope of the runs' final scores on the setting (on log2 of it where
    ``log2``: the change per doubling), with its 95% t interval (n - 2 degrees of freedom);
    None with fewer than 3 runs, where the interval has no degrees of freedom."""
    from scipy import stats

    xs = np.concatenate([np.full(len(c.finals), c.x) for c in line.cells])
    ys = np.concatenate([c.finals for c in line.cells])
    if len(ys) < 3:
        return None
    fit = stats.linregress(np.log2(xs) if log2 else xs, ys)
    half = float(stats.t.ppf(0.975, len(ys) - 2)) * fit.stderr
    if not math.isfinite(half):
        half = 0.0  # every run on the line (no spread around it)
    return Trend(float(fit.slope), float(fit.slope - half), float(fit.slope + half), len(ys))
