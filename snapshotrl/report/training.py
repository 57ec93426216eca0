"""Teachers' training curves, a run continued with ``--init-from`` placed where its model left off.

A teacher too long to train in one go is trained in parts: each part starts from the model
the part before exported (``teacher train --init-from MODEL``), whose card says how many steps
it had been trained for in all. :func:`training_curves` reads every run under some folders
and puts each part at that offset; :func:`plot_training` draws one panel per algorithm and
env, with the shipped teacher's card return for scale. ``snapshotrl teacher curves`` is the
command.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..runs import CONFIG, RunDir


@dataclass
class TrainingCurve:
    """A run's evaluations, and the steps its starting model had been trained for."""

    run: Path
    algo: str
    env_id: str
    start: int | None  # 0: from scratch; None: an --init-from model whose card was not found
    steps: list[int] = field(default_factory=list)
    means: list[float] = field(default_factory=list)
    stds: list[float] = field(default_factory=list)

    @property
    def steps_in_all(self) -> np.ndarray:
        return np.asarray(self.steps) + (self.start or 0)


def training_curves(folders: list[str | os.PathLike]) -> list[TrainingCurve]:
    """Every run under ``folders`` (a directory with ``config.json`` and ``evaluations.csv``, at
    any depth), each with the steps its ``init_from`` model had behind it (:func:`model_steps`).
    A run whose files cannot be read is left out; no run at all is an error."""
    curves, seen = [], set()
    for folder in folders:
        if not Path(folder).is_dir():
            raise FileNotFoundError(f"{folder}: no such folder")
        for config_path in sorted(Path(folder).rglob(CONFIG)):
            if config_path.resolve() in seen:  # folders that hold one another: each run once
                continue
            seen.add(config_path.resolve())
            run = RunDir(config_path.parent)
            if not run.evaluations.exists():
                continue
            try:
                config = run.read_config() or {}
                steps, means, stds = run.curve()
            except (ValueError, KeyError, OSError):
                continue
            if not steps or not config.get("algorithm") or not config.get("env_id"):
                continue
            start = model_steps(
                config.get("init_from"), config["algorithm"], config["env_id"], folders
            )
            curves.append(
                TrainingCurve(
                    run.root, config["algorithm"], config["env_id"], start, steps, means, stds
                )
            )
    if not curves:
        names = ", ".join(str(f) for f in folders)
        raise ValueError(f"no run (config.json and evaluations.csv) under {names}")
    return curves


def model_steps(
    init_from: object, algo: str, env_id: str, folders: list[str | os.PathLike]
) -> int | None:
    """The steps in all that the model ``init_from`` had been trained for: 0 for none, else its
    card's ``steps`` (the JSON beside it), found at the path the run was given (relative to
    where the command runs) or by name under ``folders``, and of ``algo`` on ``env_id``; None
    if no such card is found."""
    if not init_from:
        return 0
    try:
        card_name = Path(str(init_from)).with_suffix(".json")
    except ValueError:  # "/", ".": no file name to look for
        return None
    cards = [card_name] + [p for f in folders for p in sorted(Path(f).rglob(card_name.name))]
    for card in cards:
        try:
            record = json.loads(card.read_text())
            steps = record.get("steps")
        except (OSError, ValueError, AttributeError):
            continue
        if (record.get("algorithm"), record.get("env_id")) != (algo, env_id):
            continue  # a card of that name, another model's
        if isinstance(steps, int) and steps >= 0:
            return steps
    return None


def plot_training(curves: list[TrainingCurve], out: str | os.PathLike) -> Path:
    """One panel per algorithm and env: each run's mean evaluation return (± the episodes'
    standard deviation, shaded) against its steps in all, its best evaluation marked, and the
    card return of the teacher the package ships for that algorithm and env, if any."""
    from ..builtin import shipped
    from .figures import _pyplot

    if not curves:
        raise ValueError("no training curves to draw")
    plt = _pyplot()
    groups: dict[tuple[str, str], list[TrainingCurve]] = defaultdict(list)
    for curve in curves:
        groups[(curve.algo, curve.env_id)].append(curve)
    cols = min(3, len(groups))
    rows = math.ceil(len(groups) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 3.8 * rows), squeeze=False)
    teachers = shipped()
    for ax, ((algo, env_id), group) in zip(axes.flat, sorted(groups.items())):
        for curve in sorted(group, key=lambda c: (c.start or 0, c.run.name)):
            x, mean, std = curve.steps_in_all, np.asarray(curve.means), np.asarray(curve.stds)
            label = curve.run.name + ("" if curve.start is not None else " (start not known)")
            (line,) = ax.plot(x, mean, linewidth=1.2, label=label)
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.15)
            best = int(np.argmax(mean))
            ax.plot(x[best], mean[best], "o", color=line.get_color(), markersize=4)
        score = _card_return(teachers.get((env_id, algo)))
        if score is not None:
            ax.axhline(score, color="k", linestyle=":", linewidth=1, label=f"shipped ({score:.0f})")
        ax.set_title(f"{algo.upper()} {env_id}")
        ax.set_xlabel("steps in all")
        ax.xaxis.set_major_formatter(_thousands)
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(groups) :]:
        ax.set_visible(False)
    fig.tight_layout()
    out = Path(out) if Path(out).suffix else Path(out).with_suffix(".png")  # as savefig names it
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _thousands(x: float, _: object = None) -> str:
    """An axis's steps as ``250k``, ``1M``: full numbers run into each other."""
    return f"{x / 1e6:g}M" if abs(x) >= 1e6 else f"{x / 1e3:g}k" if x else "0"


def _card_return(model: Path | None) -> float | None:
    """The return on the card beside a shipped model, if it says one."""
    if model is None or not model.with_suffix(".json").is_file():
        return None
    score = json.loads(model.with_suffix(".json").read_text()).get("eval_return_mean")
    return float(score) if isinstance(score, (int, float)) else None
