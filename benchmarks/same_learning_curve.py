"""Does the fast code learn like the straightforward code? Learning curves, seeds, bands.

    python benchmarks/same_learning_curve.py [--reference 95ddb95] [--algo td3] [--env Hopper-v4]
        [--seeds 1 2 3] [--steps 100000] [--variant highest medium] [--parallel 2]
        [--out results/performance/same_learning_curve]

Runs ``--algo`` on ``--env`` for every seed twice over: once with the code at git commit
``--reference`` (the straightforward CleanRL formulation, before the speed work; checked out in
a temporary git worktree) and once with this checkout's code for each ``--variant`` of
``matmul_precision``. Runs go ``--parallel`` at a time, one torch thread each; a finished run
is skipped and a killed one resumes from its checkpoint. Then it writes ``curves.png`` (mean
and 95% bootstrap band over seeds for each code) and ``summary.json``, and prints, per
variant, the share of evaluation steps at which its mean lies inside the reference's band.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def reference_checkout(commit: str) -> Path:
    path = Path(tempfile.gettempdir()) / f"snapshotrl-reference-{commit}"
    if not path.exists():
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), commit],
            check=True,
            stdout=subprocess.DEVNULL,
        )
    return path


def run(
    code: Path, algo: str, env: str, seed: int, steps: int, out: Path, precision: str | None
) -> Path:
    out = out.resolve()  # the run's working directory is its code's checkout
    if (out / "model.pt").exists():
        return out
    command = [
        sys.executable,
        "-W",
        "ignore",
        "-m",
        f"snapshotrl.algos.{algo}",
        "--env-id",
        env,
        "--seed",
        str(seed),
        "--total-timesteps",
        str(steps),
        "--threads",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]
    if precision is not None:
        command += ["--matmul-precision", precision]
    if (out / "checkpoint.pt").exists():
        command.append("--resume")
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out.parent / f"{out.name}.log", "w") as log:
        subprocess.run(
            command,
            check=True,
            cwd=code,
            env={**os.environ, "PYTHONPATH": str(code)},
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    return out


def curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    with open(run_dir / "evaluations.csv") as f:
        rows = list(csv.DictReader(f))
    return np.array([int(r["step"]) for r in rows]), np.array(
        [float(r["return_mean"]) for r in rows]
    )


def bootstrap_band(
    curves: np.ndarray, rng: np.random.Generator, samples: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    """95% percentile-bootstrap interval of the mean over seeds, at each step."""
    picks = rng.integers(len(curves), size=(samples, len(curves)))
    means = curves[picks].mean(axis=1)
    return np.percentile(means, 2.5, axis=0), np.percentile(means, 97.5, axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--reference", default="95ddb95", help="git commit of the straightforward code"
    )
    parser.add_argument("--algo", default="td3", choices=["td3", "sac", "ppo"])
    parser.add_argument("--env", default="Hopper-v4")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument(
        "--variant", nargs="+", default=["highest"], choices=["highest", "high", "medium"]
    )
    parser.add_argument("--parallel", type=int, default=2)
    parser.add_argument("--out", default="results/performance/same_learning_curve")
    args = parser.parse_args()

    out = Path(args.out)
    reference = reference_checkout(args.reference)
    jobs = [(reference, "reference", None)] + [(ROOT, f"matmul-{v}", v) for v in args.variant]
    with ThreadPoolExecutor(args.parallel) as pool:
        futures = {
            (label, seed): pool.submit(
                run,
                code,
                args.algo,
                args.env,
                seed,
                args.steps,
                out / f"{label}__seed{seed}",
                precision,
            )
            for code, label, precision in jobs
            for seed in args.seeds
        }
        dirs = {key: future.result() for key, future in futures.items()}

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(0)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    summary = {
        "algo": args.algo,
        "env": args.env,
        "seeds": args.seeds,
        "steps": args.steps,
        "reference_commit": args.reference,
        "variants": {},
    }
    band = None
    for (_, label, _), color in zip(jobs, ("black", "tab:blue", "tab:orange", "tab:green")):
        steps, _ = curve(dirs[(label, args.seeds[0])])
        curves = np.stack([curve(dirs[(label, seed)])[1] for seed in args.seeds])
        low, high = bootstrap_band(curves, rng)
        ax.plot(
            steps, curves.mean(0), color=color, label=f"{label} (mean of {len(args.seeds)} seeds)"
        )
        ax.fill_between(steps, low, high, color=color, alpha=0.15)
        final = curves[:, -5:].mean(1)  # the last five evaluations of each seed
        entry = {"final_mean": float(final.mean()), "final_by_seed": final.round(1).tolist()}
        if band is None:
            band = (low, high)
        else:
            inside = (curves.mean(0) >= band[0]) & (curves.mean(0) <= band[1])
            entry["share_of_steps_inside_reference_band"] = float(inside.mean())
            print(
                f"{label}: mean curve inside the reference's 95% band at {inside.mean():.0%} of "
                f"{len(inside)} evaluation steps; final (last 5 evaluations) {final.mean():.0f} vs "
                f"reference {summary['variants']['reference']['final_mean']:.0f}"
            )
        summary["variants"][label] = entry
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    ax.set_title(f"{args.algo.upper()} on {args.env}: straightforward vs fast code")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=120)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(f"{out / 'curves.png'}, {out / 'summary.json'}")


if __name__ == "__main__":
    main()
