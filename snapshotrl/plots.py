"""Learning-curve figures from runs' evaluations.csv files (needs matplotlib)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def read_curve(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean return, std of the episodes) of one run's evaluations.csv."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    steps = np.array([int(r["step"]) for r in rows])
    means = np.array([float(r["return_mean"]) for r in rows])
    stds = np.array([float(r["return_std"]) for r in rows])
    return steps, means, stds


def plot_curves(curves: dict[str, list[str | Path]], out: str | Path, *, title: str = "",
                phase_steps: int | None = None) -> Path:  # fmt: skip
    """One line per label: the mean over its runs, with a band of ±1 standard error (or, for a
    single run, ±1 std of its evaluation episodes); the snapshot phase shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
