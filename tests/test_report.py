"""Reports: the statistics on curves whose answer is known, and a whole report from fixture runs."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rliable")
from snapshotrl import report  # noqa: E402
from snapshotrl.cli import main  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def test_iqm_is_the_mean_of_the_middle_half():
    scores = np.arange(12.0).reshape(4, 3)  # 0..11: the middle half is 3..8
    assert report.iqm(scores) == pytest.approx(np.mean(np.arange(3, 9)))
    with_outliers = np.array([[0.4, 0.5], [0.5, 0.6], [0.45, 0.55], [100.0, -100.0]])
    # sorted: -100, 0.4, 0.45, 0.5, 0.5, 0.55, 0.6, 100: the middle four average 0.5; the mean is 0.375
    assert report.iqm(with_outliers) == pytest.approx(0.5)
    assert with_outliers.mean() == pytest.approx(0.375)


def test_the_95_percent_intervals_contain_the_true_mean_about_95_percent_of_the_time():
    rng = np.random.default_rng(0)
    truth, hits, trials = 0.5, {"Mean": 0, "IQM": 0}, 40
    for trial in range(trials):
        scores = rng.normal(
            truth, 0.1, size=(10, 3)
        )  # 10 seeds x 3 envs, symmetric: IQM's truth is 0.5 too
        estimates = report.interval_estimates({"m": scores}, reps=300, seed=trial)["m"]
        for name in hits:
            point, low, high = (float(np.ravel(a)[0]) for a in estimates[name])
            assert low <= point <= high
            hits[name] += low <= truth <= high
    for name, count in hits.items():
        assert 0.8 <= count / trials <= 1.0, (name, count)


def test_intervals_of_curves_are_per_step():
    steps = 7
    curves = np.broadcast_to(np.linspace(0, 1, steps), (5, 2, steps)) + np.random.default_rng(
        1
    ).normal(0, 0.01, (5, 2, steps))
    point, low, high = report.interval_estimates({"m": curves}, reps=200)["m"]["Mean"]
    assert point.shape == low.shape == high.shape == (steps,)
    np.testing.assert_allclose(point, np.linspace(0, 1, steps), atol=0.02)
    assert np.all(low <= point) and np.all(point <= high)


def test_probability_of_improvement():
    better, worse = np.full((4, 3), 0.9), np.full((4, 3), 0.1)
    assert report.probability_of_improvement(better, worse, reps=100)[0] == 1.0
    assert report.probability_of_improvement(worse, better, reps=100)[0] == 0.0
    assert report.probability_of_improvement(worse, worse, reps=100)[0] == 0.5  # ties count half


def test_the_fast_statistics_are_scipys_and_rliables_bit_for_bit():
    """iqm, the P(improvement) metric and smooth are written for speed; their numbers are those
    of scipy's trim_mean, rliable's metric and the mean of each window, exactly."""
    from rliable import metrics
    from scipy.stats import trim_mean

    from snapshotrl.report import stats

    rng = np.random.default_rng(7)
    for trial in range(200):
        n, steps = int(rng.integers(1, 30)), int(rng.integers(1, 40))
        a = rng.normal(size=(n, steps)) * 10 ** rng.uniform(-3, 4)
        if trial % 2:
            a = np.round(a, 1)  # ties
        for axis, arr in ((0, a), (0, a[:, 0]), (None, a), (1, a)):
            ours, scipys = stats.iqm(arr, axis=axis), trim_mean(arr, 0.25, axis=axis)
            assert np.shape(ours) == np.shape(scipys)
            np.testing.assert_array_equal(ours, scipys)
        tasks = int(rng.integers(1, 6))
        x = np.round(rng.normal(size=(int(rng.integers(1, 10)), tasks)), trial % 3)
        y = np.round(rng.normal(size=(int(rng.integers(1, 10)), tasks)) + 0.3, trial % 3)
        if trial % 10 == 0:
            y = x.copy()  # equal columns: rliable's 0.5 without a test
        assert stats._improvement(x, y) == metrics.probability_of_improvement(x, y)
        for window in (1, 2, 5, 9):
            curve = a[0]
            expected = [curve[max(0, i - window + 1) : i + 1].mean() for i in range(len(curve))]
            np.testing.assert_array_equal(stats.smooth(curve, window), np.array(expected))
    assert np.isnan(stats.iqm(np.array([1.0, np.nan, 2.0, 3.0])))
    assert np.isnan(stats.iqm(np.array([])))  # (scipy's NaN, without its warning)


def test_sample_efficiency_ratio_of_a_method_twice_as_fast():
    steps = np.arange(0, 300_001, 5_000)
    baseline = np.minimum(steps / 200_000, 1.0)
    twice_as_fast = np.minimum(steps / 100_000, 1.0)
    ratio = report.sample_efficiency_ratio(steps, baseline, twice_as_fast, window=1)
    assert (ratio["target"], ratio["baseline_steps"], ratio["method_steps"], ratio["ratio"]) == (
        1.0,
        200_000,
        100_000,
        2.0,
    )
    half = report.sample_efficiency_ratio(steps, baseline, twice_as_fast, fraction=0.5, window=1)
    assert (half["baseline_steps"], half["method_steps"], half["ratio"]) == (100_000, 50_000, 2.0)
    # Slower: a ratio below 1. Never there: an upper bound, marked as such.
    assert report.sample_efficiency_ratio(steps, twice_as_fast, baseline, window=1)["ratio"] == 0.5
    never = report.sample_efficiency_ratio(steps, baseline, 0.5 * baseline, window=1)
    assert never["bound"] == "<" and never["ratio"] == pytest.approx(200_000 / 305_000)
    # Smoothing delays a noisy curve's first crossing: one lucky evaluation does not count.
    spiky = baseline.copy()
    spiky[4] = 1.0  # a single evaluation at the target at 20k steps
    assert report.sample_efficiency_ratio(steps, baseline, spiky, window=1)["ratio"] == 10.0
    assert report.sample_efficiency_ratio(steps, baseline, spiky, window=5)["ratio"] < 1.5


def test_scores_are_normalised_between_random_and_teacher():
    np.testing.assert_allclose(
        report.normalise(np.array([-50.0, 0.0, 1000.0]), random=0.0, teacher=1000.0), [-0.05, 0, 1]
    )


# --------------------------------------------------------------------------------------
# A whole report from fixture runs

REFERENCES = {
    "Hopper-v4": {"random": 20.0, "teacher": 3500.0},
    "Walker2d-v4": {"random": 0.0, "teacher": 4000.0},
}
STEPS = np.arange(0, 200_001, 5_000)


def write_run(
    root,
    env,
    method,
    seed,
    curve,
    *,
    tag="",
    config=None,
    sources=None,
    total=200_000,
    teacher_steps=None,
    phase=None,
):
    name = f"{env}__td3__{method}__seed{seed}" + (f"__{tag}" if tag else "")
    run_dir = root / name
    run_dir.mkdir(parents=True)
    settings = {
        "algorithm": "td3",
        "env_id": env,
        "method": method,
        "seed": seed,
        "total_timesteps": total,
        "phase_steps": 50_000,
        "clusters": 6,
        "truncate": 100,
        # what today's code writes (a jsrl config.json without them is from before)
        **({"jsrl_curriculum": "return", "jsrl_teacher_samples": True} if method == "jsrl" else {}),
        **(config or {}),
    }
    (run_dir / "config.json").write_text(json.dumps(settings))
    (run_dir / "versions.json").write_text(json.dumps({"snapshotrl": "test"}))
    ref = REFERENCES[env]
    # Without teacher_steps, the columns of the files made before it was recorded.
    lines = ["step,return_mean,return_std,episode_lengths,returns,wall_time,in_phase"]
    lines[0] += ",teacher_steps" if teacher_steps is not None else ""
    for i, (step, score) in enumerate(zip(STEPS[: len(curve)], curve)):
        ret = ref["random"] + score * (ref["teacher"] - ref["random"])
        lines.append(f"{step},{ret:.4f},0,1000,{ret:.4f},{step / 100:.1f},{int(step < 50_000)}")
        lines[-1] += f",{teacher_steps[i]}" if teacher_steps is not None else ""
    (run_dir / "evaluations.csv").write_text("\n".join(lines) + "\n")
    if sources is not None:
        (run_dir / "sources.json").write_text(json.dumps(sources))
    if len(curve) == len(STEPS):  # it got to its end
        done = {"steps": total, "total_timesteps": total} | ({"phase": phase} if phase else {})
        (run_dir / "done.json").write_text(json.dumps(done))


def report_of(root, tmp_path):
    """``snapshotrl report`` of the runs in ``root``, normalised by REFERENCES, 200 resamples,
    nothing of the paper's: the folder it wrote."""
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    argv = ["report", str(root), "--out", str(out), "--reps", "200", "--references", str(refs)]
    assert main([*argv, "--no-paper"]) == 0
    return out


@pytest.fixture(scope="module")
def fixture_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    rng = np.random.default_rng(0)
    speed = {
        "baseline": 150_000,
        "baseline+stt": 160_000,
        "srl": 120_000,
        "srl+sc": 110_000,
        "srl+stt": 90_000,
        "s3rl": 75_000,
        "jsrl": 100_000,
    }  # steps to the plateau: s3rl twice as fast as the baseline
    for env in REFERENCES:
        for method, to_plateau in speed.items():
            if env != "Hopper-v4" and method not in ("baseline", "s3rl"):
                continue  # the ablation and jsrl only on Hopper, as in the reproduction
            for seed in (1, 2, 3):
                curve = 0.8 * np.minimum(STEPS / to_plateau, 1.0) + rng.normal(0, 0.01, len(STEPS))
                write_run(root, env, method, seed, curve)
    for k, scale in ((2, 0.6), (10, 0.9)):
        for seed in (1, 2, 3):
            write_run(
                root,
                "Hopper-v4",
                "s3rl",
                seed,
                scale * np.minimum(STEPS / 75_000, 1.0),
                tag=f"K{k}",
                config={"clusters": k},
            )
    for t in (50, 200):
        write_run(
            root,
            "Hopper-v4",
            "s3rl",
            1,
            0.7 * np.minimum(STEPS / 75_000, 1.0),
            tag=f"T{t}",
            config={"truncate": t},
        )
    for teacher, level in (("weak", 1200.0), ("mid", 2400.0)):
        write_run(
            root,
            "Hopper-v4",
            "s3rl",
            1,
            level / 3500 * np.minimum(STEPS / 75_000, 1.0),
            tag=f"teacher-{teacher}",
            sources={"teacher": f"{teacher}.pt", "teacher_episode_return": level},
        )
    for seed in (1, 2):  # a variant no sweep figure draws: its own figure, on its env only
        write_run(
            root,
            "Walker2d-v4",
            "s3rl",
            seed,
            0.7 * np.minimum(STEPS / 100_000, 1.0),
            tag="learning_rate0.001",
            config={"learning_rate": 0.001},
        )
    (root / "Hopper-v4__td3__s3rl__seed1").joinpath("sources.json").write_text(
        json.dumps({"teacher": "builtin", "teacher_episode_return": 3500.0})
    )
    write_run(
        root, "Walker2d-v4", "s3rl", 4, np.zeros(10)
    )  # killed at 45k steps: left out, and said so
    (root / "Hopper-v4__td3__baseline__seed2" / "versions.json").write_text(
        json.dumps(
            {
                "snapshotrl": "test",
                "torch": "2.13.0",
                "snapshotrl_commit": "abcdef0123",
                "resumed_with": [
                    {"snapshotrl": "test", "torch": "2.14.0", "snapshotrl_commit": "9876543210"}
                ],
            }
        )
    )
    return root


def test_a_report_from_fixture_runs_has_every_table_and_figure(fixture_runs, tmp_path):
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    assert (
        main(
            [
                "report",
                str(fixture_runs),
                "--out",
                str(out),
                "--reps",
                "200",
                "--references",
                str(refs),
            ]
        )
        == 0
    )
    text = (out / "report.md").read_text()
    for heading in (
        "## How the numbers are made",
        "### Final scores per env",
        "### Against the baseline",
        "### What the numbers show, env by env",
        "### At the end of the snapshot phase",
        "### Next to the paper",
        "### Final score against K, T and the teacher",
        "### Figures",
    ):
        assert heading in text, heading
    assert "(return − random) / (teacher − random)" in text
    # K: 0.6, 0.8 and 0.9 at K = 2, 6 and 10, 3 runs each: it rises. T: 1 run at 50 and 200
    # beside the default's 3, too few to tell. The teachers: 1 run each beside the built-in's 3.
    (k_row,) = [line for line in text.splitlines() if line.startswith("| K | s3rl (Hopper-v4)")]
    assert "2: 0.60 [0.60, 0.60], n = 3; 6: 0.8" in k_row and "**rises**" in k_row, k_row
    (t_row,) = [line for line in text.splitlines() if line.startswith("| T | s3rl (Hopper-v4)")]
    assert "50: 0.70 (1 seed: no interval), n = 1" in t_row and "too few seeds to tell" in t_row
    (teacher_row,) = [line for line in text.splitlines() if line.startswith("| teacher |")]
    assert teacher_row.startswith("| teacher | s3rl (Hopper-v4) | 0.34: 0.34 (1 seed"), teacher_row
    assert teacher_row.endswith("| 5 | too few seeds to tell (fewer than 2 values with 3 runs) |")
    assert "`Walker2d-v4__td3__s3rl__seed4` (45,000 of 200,000 steps)" in text
    # How long runs took (the fixture's clock: 100 steps a second): Walker2d's 6 runs and 2
    # variant runs, not the killed one
    assert "| td3 | Walker2d-v4 | not recorded | 8 | 200,000 | 33 (33-33) | 100 |" in text
    assert (
        "- snapshotrl test, torch 2.13.0: 1 run\n  - snapshotrl commits: abcdef0 (1)\n"
        "  - Hopper-v4__td3__baseline__seed2 resumed with torch 2.14.0, commit 9876543\n"
    ) in text
    for figure in (
        "td3_learning_curves.png",
        "td3_aggregate.png",
        "td3_ablation.png",
        "td3_sweep_K.png",
        "td3_sweep_T.png",
        "td3_sweep_teacher.png",
        "td3_variants.png",
    ):
        assert (out / figure).stat().st_size > 10_000, figure
        assert f"]({figure})" in text, figure
    assert "Variants: s3rl [learning_rate0.001], next to baseline, s3rl" in text

    headline = json.loads((out / "headline.json").read_text())
    s3rl = headline["td3/s3rl"]
    assert s3rl["envs"] == ["Hopper-v4", "Walker2d-v4"] and s3rl["runs"] == 6
    point, low, high = s3rl["final_mean"]
    assert low <= point <= high and point == pytest.approx(0.8, abs=0.02)
    # Both end on the same plateau: no better at the end (P ~ 0.5), but there much sooner.
    assert s3rl["probability_of_improvement"][0] == pytest.approx(0.5, abs=0.25)
    ratio = s3rl["ratio_at_baseline_final"]
    assert 1.6 < ratio["ratio"] < 2.4 and ratio["ci"][0] <= ratio["ratio"] <= ratio["ci"][1]
    assert 1.6 < s3rl["ratio_at_half"]["ratio"] < 2.4
    assert headline["td3/jsrl"]["ratio_at_baseline_final"]["ratio"] < ratio["ratio"]
    assert headline["td3/jsrl"]["envs"] == ["Hopper-v4"]
    # jsrl ran on Hopper only: the aggregate stays over both envs, without it.
    assert "jsrl, srl left out: not run on all of Hopper-v4, Walker2d-v4" in text
    assert "over Hopper-v4, Walker2d-v4; the paper's" in text
    # Each env's own ratio comes with its own interval, not only the aggregate's.
    line = next(x for x in text.splitlines() if x.startswith("- Walker2d-v4, s3rl:"))
    found = re.search(r"reaches baseline's final score ([\d.]+)× \[([\d.]+), ([\d.]+)\]", line)
    assert found, line
    point, low, high = map(float, found.groups())
    assert 1.6 < point < 2.4 and low <= point <= high


def test_a_report_can_take_some_envs_or_algorithms_only(fixture_runs, tmp_path, capsys):
    # Say the envs with 5 seeds, where the whole report's aggregate takes more envs at fewer seeds.
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "walker"
    args = ["report", str(fixture_runs), "--references", str(refs), "--reps", "50", "--no-paper"]
    assert main([*args, "--out", str(out), "--env", "Walker2d-v4", "--algo", "td3"]) == 0
    text = (out / "report.md").read_text()
    # Walker2d's 3 + 3 runs, its 2 of a variant and the killed one; the command says which envs.
    assert re.search(r"from 9 runs in `[^`]+` with `[^`]* --env Walker2d-v4 --algo td3`", text)
    assert "Hopper-v4" not in text
    assert "| s3rl | Walker2d-v4 | 3 |" in text
    for flag, error in (
        (
            "--env Ant-v4",
            "no runs of env Ant-v4 here; the envs of these runs: Hopper-v4, Walker2d-v4",
        ),
        ("--algo sac", "no runs of algorithm sac here; the algorithms of these runs: td3"),
    ):
        assert main([*args, "--out", str(tmp_path / "r"), *flag.split()]) == 2
        assert error in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # refused before anything is written


def test_reference_scores_are_measured_once_and_stored(tmp_path):
    path = tmp_path / "refs.json"
    first = report.reference_scores(["Hopper-v4"], path)
    assert first["Hopper-v4"]["teacher"] > 3000 and -50 < first["Hopper-v4"]["random"] < 100
    stored = json.loads(path.read_text())
    stored["Hopper-v4"]["random"] = 12.5  # a stored value is used as it is, not measured again
    path.write_text(json.dumps(stored))
    assert report.reference_scores(["Hopper-v4"], path)["Hopper-v4"]["random"] == 12.5


def test_a_stored_reference_from_a_built_in_card_follows_the_card(tmp_path, capsys):
    # Ant-v4 was normalised by its PPO teacher's card until its TD3 teacher shipped; a return
    # given by hand stays as it is.
    path = tmp_path / "refs.json"
    how = "the card of the built-in PPO teacher: 10 deterministic episodes, seeds 0-9"
    path.write_text(
        json.dumps(
            {
                "Ant-v4": {"random": -47.0, "teacher": 3659.11, "teacher_how": how},
                "Hopper-v4": {"random": 17.0, "teacher": 1234.0, "teacher_how": "my own teacher"},
            }
        )
    )
    refs = report.reference_scores(["Ant-v4", "Hopper-v4"], path)
    card = json.loads((REPO / "snapshotrl/builtin_teachers/Ant-v4-td3.json").read_text())
    assert refs["Ant-v4"]["teacher"] == card["eval_return_mean"] != 3659.11
    assert refs["Ant-v4"]["teacher_how"].startswith("the card of the built-in TD3 teacher")
    assert refs["Ant-v4"]["random"] == -47.0 and refs["Hopper-v4"]["teacher"] == 1234.0
    assert "Ant-v4's teacher's return for td3 runs is now" in capsys.readouterr().err
    stored = json.loads(path.read_text())
    assert stored["Ant-v4"]["td3"]["teacher"] == card["eval_return_mean"]
    assert "teacher" not in stored["Ant-v4"]  # the one-for-all return from a card is gone
    report.reference_scores(["Ant-v4"], path)  # stored and current agree: nothing to say
    assert capsys.readouterr().err == ""


def _card_return(name):
    return json.loads((REPO / f"snapshotrl/builtin_teachers/{name}.json").read_text())[
        "eval_return_mean"
    ]


def test_each_algorithms_runs_are_normalised_by_the_teacher_its_students_learn_from(tmp_path):
    # Swimmer-v4's TD3 teacher scores 58, its PPO teacher 303: PPO's runs there measured
    # against the TD3 card would score about 5 times as far from 0, and outweigh PPO's other
    # envs in its aggregate. Humanoid-v4 has no SAC teacher: SAC's runs there take the one
    # `--teacher builtin` gives them (TD3's).
    path = tmp_path / "refs.json"  # random returns given, not measured (that takes a while)
    path.write_text(
        json.dumps({e: {"random": 1.0} for e in ("Swimmer-v4", "Hopper-v4", "Humanoid-v4")})
    )
    pairs = [("Swimmer-v4", "td3"), ("Swimmer-v4", "ppo"), ("Hopper-v4", "sac")]
    refs = report.references_by_algorithm([*pairs, ("Humanoid-v4", "sac")], path)
    assert refs["td3"]["Swimmer-v4"]["teacher"] == _card_return("Swimmer-v4-td3")
    assert refs["ppo"]["Swimmer-v4"]["teacher"] == _card_return("Swimmer-v4-ppo")
    assert refs["sac"]["Hopper-v4"]["teacher"] == _card_return("Hopper-v4-sac")
    assert refs["sac"]["Humanoid-v4"]["teacher"] == _card_return("Humanoid-v4-td3")
    assert refs["sac"]["Humanoid-v4"]["teacher_how"].startswith("the card of the built-in TD3")
    assert refs["td3"]["Swimmer-v4"]["random"] == refs["ppo"]["Swimmer-v4"]["random"]
    # One algorithm's and one env's returns given by hand are kept; the rest follow the cards.
    stored = json.loads(path.read_text())
    stored["Swimmer-v4"]["ppo"] = {"teacher": 250.0}
    stored["Hopper-v4"]["teacher"] = 2000.0
    path.write_text(json.dumps(stored))
    again = report.references_by_algorithm([*pairs, ("Hopper-v4", "td3")], path)
    assert again["ppo"]["Swimmer-v4"]["teacher"] == 250.0
    assert again["td3"]["Swimmer-v4"]["teacher"] == _card_return("Swimmer-v4-td3")
    assert again["sac"]["Hopper-v4"]["teacher"] == again["td3"]["Hopper-v4"]["teacher"] == 2000.0
    assert (
        report.reference_scores(["Swimmer-v4"], path, algorithm="ppo")["Swimmer-v4"]["teacher"]
        == 250.0
    )


def test_an_older_files_return_from_a_card_that_is_gone_holds_for_every_algorithm(tmp_path):
    # Files of before per-algorithm references held one return for all; where no card is left
    # to read (an env whose teacher was taken out), it stays, for TD3's runs and PPO's alike.
    path = tmp_path / "refs.json"
    how = "the card of the built-in TD3 teacher: 10 deterministic episodes, seeds 0-9"
    env = "InvertedDoublePendulum-v4"
    path.write_text(json.dumps({env: {"random": 1.0, "teacher": 100.0, "teacher_how": how}}))
    for algo in ("td3", "ppo"):
        assert report.reference_scores([env], path, algorithm=algo)[env]["teacher"] == 100.0


def test_no_runs_is_a_clear_error(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r")]) == 2
    assert "no runs" in capsys.readouterr().err
    assert math.isinf(report.steps_to_reach(np.array([0, 1]), np.array([0.0, 0.1]), 1.0))


def test_runs_are_known_by_their_config_not_their_directory_name(tmp_path):
    root = tmp_path / "runs"
    curve = np.linspace(0, 0.5, len(STEPS))
    write_run(root, "Hopper-v4", "s3rl", 1, curve)
    write_run(
        root, "Hopper-v4", "s3rl", 2, curve, config={"clusters": 3}
    )  # an untagged name, but K=3
    write_run(
        root, "Hopper-v4", "baseline", 1, curve, config={"init_from": "teacher.pt"}
    )  # a teacher's fine-tuning
    write_run(
        root, "Hopper-v4", "baseline", 2, curve, config={"init_buffer": "teacher.buffer.npz"}
    )  # a run that started with another run's transitions
    runs = report.find_runs([root])
    assert sorted(r.variant for r in runs) == ["s3rl", "s3rl [K3]"]
    assert all(r.finished for r in runs)
    copy = tmp_path / "copy"
    write_run(copy, "Hopper-v4", "s3rl", 1, curve)
    with pytest.raises(ValueError, match="the same run"):
        report.find_runs([root, copy])  # one run twice would count as two seeds


def test_one_seed_gets_no_interval():
    assert report._fmt(0.5, 0.4, 0.6, seeds=1) == "0.50 (1 seed: no interval)"
    assert report._fmt(0.5, 0.4, 0.6, seeds=3) == "0.50 [0.40, 0.60]"


def test_a_smoke_test_run_left_in_the_folder_does_not_cut_the_others(tmp_path):
    root = tmp_path / "runs"
    for method, speed in (("baseline", 150_000), ("s3rl", 75_000)):
        for seed in (1, 2):
            write_run(root, "Hopper-v4", method, seed, 0.8 * np.minimum(STEPS / speed, 1.0))
    write_run(root, "Hopper-v4", "jsrl", 1, np.array([0.0, 0.01]), total=5_000)
    (root / "Hopper-v4__td3__jsrl__seed1" / "done.json").write_text(
        '{"steps": 5000, "total_timesteps": 5000}'
    )
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    assert (
        main(["report", str(root), "--out", str(out), "--reps", "100", "--references", str(refs)])
        == 0
    )
    text = (out / "report.md").read_text()
    assert "left out (1):** `Hopper-v4__td3__jsrl__seed1` (5,000 steps)" in text
    assert "| s3rl | Hopper-v4 | 1, 2 | 200,000 |" in text

    # A run evaluated half as often: the runs are compared where all were evaluated.
    sparse = root / "Hopper-v4__td3__s3rl__seed2" / "evaluations.csv"
    lines = sparse.read_text().splitlines()
    sparse.write_text("\n".join([lines[0], *lines[1::2]]) + "\n")
    scores = report.build_scores(report.find_runs([root]), REFERENCES, "td3")
    assert scores.steps.tolist() == STEPS[::2].tolist() and [
        r.path.name for r in scores.too_short
    ] == ["Hopper-v4__td3__jsrl__seed1"]


def test_runs_that_differ_only_in_their_dataset_are_two_variants(tmp_path):
    curve = np.linspace(0, 0.5, len(STEPS))
    write_run(tmp_path, "Hopper-v4", "s3rl", 1, curve)
    write_run(
        tmp_path,
        "Hopper-v4",
        "s3rl",
        1,
        curve,
        tag="snapshots-mine",
        sources={"snapshots": "data/mine.npz"},
    )
    assert sorted(r.variant for r in report.find_runs([tmp_path])) == [
        "s3rl",
        "s3rl [snapshots-mine]",
    ]


def test_a_baseline_asked_for_by_name_must_be_there(tmp_path, capsys):
    write_run(tmp_path / "runs", "Hopper-v4", "s3rl", 1, np.linspace(0, 0.5, len(STEPS)))
    argv = ["report", str(tmp_path / "runs"), "--out", str(tmp_path / "r"), "--baseline", "basline"]
    assert main(argv) == 2
    assert "no 'basline' runs to compare with; the variants here: s3rl" in capsys.readouterr().err


def test_variants_sort_by_method_then_by_number():
    variants = [
        report.Variant("s3rl", ("K10",)),
        report.Variant("jsrl"),
        report.Variant("s3rl", ("K2",)),
        report.Variant("s3rl"),
        report.Variant("baseline"),
    ]
    assert [v.name for v in report._variant_order(variants)] == [
        "baseline",
        "s3rl",
        "s3rl [K2]",
        "s3rl [K10]",
        "jsrl",
    ]


def test_a_variant_is_named_as_the_report_always_named_it(tmp_path):
    curve = np.linspace(0, 0.5, len(STEPS))
    write_run(tmp_path, "Hopper-v4", "s3rl", 1, curve)
    write_run(tmp_path, "Hopper-v4", "s3rl", 2, curve, config={"clusters": 3, "truncate": 50})
    write_run(tmp_path, "Hopper-v4", "s3rl", 3, curve, sources={"teacher": "weak.pt"})
    untagged, tagged, teacher = sorted(report.find_runs([tmp_path]), key=lambda r: r.seed)
    assert (untagged.kind.name, tagged.kind.name, teacher.kind.name) == (
        "s3rl",
        "s3rl [K3, T50]",
        "s3rl [teacher-weak]",
    )
    assert untagged.kind == report.Variant("s3rl") and untagged.variant == "s3rl"
    assert (
        tagged.kind == report.Variant("s3rl", ("K3", "T50")) and tagged.variant == "s3rl [K3, T50]"
    )
    # What tells a variant apart is data, not something to read back out of its name.
    assert tagged.kind.settings == {"clusters": 3, "truncate": 50} and teacher.kind.settings == {
        "teacher": "weak.pt"
    }
    assert teacher.kind.varies_only("teacher") and not tagged.kind.varies_only("clusters")


def test_short_runs_are_not_set_next_to_the_paper_at_step_zero(tmp_path):
    root = tmp_path / "runs"
    for method in ("baseline", "s3rl"):
        write_run(root, "Hopper-v4", method, 1, np.linspace(0, 0.3, 5), total=20_000)
        (root / f"Hopper-v4__td3__{method}__seed1" / "done.json").write_text(
            '{"steps": 20000, "total_timesteps": 20000}'
        )
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    assert (
        main(
            [
                "report",
                str(root),
                "--out",
                str(tmp_path / "r"),
                "--reps",
                "50",
                "--references",
                str(refs),
            ]
        )
        == 0
    )
    text = (tmp_path / "r" / "report.md").read_text()
    assert (
        "Not compared: the paper's curves are digitised every" in text
        and "these runs end at 20,000" in text
    )


def test_runs_of_the_papers_length_are_set_next_to_it():
    steps = np.arange(0, 1_000_001, 5_000)
    scores = report.Scores(
        "td3", steps, {"s3rl": {"Hopper-v4": np.full((2, len(steps)), 0.5)}}, {}, {}
    )
    text = "\n".join(report._paper_comparison(scores, ["s3rl"], ["Hopper-v4"]))
    assert "digitised at 948,100 steps" in text and "| s3rl | 0.50 |" in text
    assert "| method | ours, 1 env | paper, 6 envs |" in text


def test_next_to_the_papers_six_envs_ours_are_also_taken_over_all_six_at_their_common_seeds():
    # Three envs at 3 seeds and three just begun at 1: the aggregates keep the three, and the
    # comparison with the paper's six-env aggregate adds all six at their first seed.
    from snapshotrl.report import markdown

    steps = np.arange(0, 300_001, 5_000)
    first = {"Hopper-v4": 3, "Walker2d-v4": 3, "HalfCheetah-v4": 3}
    later = {"Ant-v4": 1, "Swimmer-v4": 1, "Humanoid-v4": 1}
    curves = {
        variant: {
            env: np.stack([np.full(len(steps), level + 0.1 * seed) for seed in range(n)])
            for env, n in (first | later).items()
        }
        for variant, level in (("baseline", 0.4), ("s3rl", 0.6))
    }
    for variant in curves:  # the later envs' one seed is lower than the first three's mean
        for env in later:
            curves[variant][env] = curves[variant][env] - 0.3
    scores = report.Scores("td3", steps, curves, {}, {})
    envs = scores.aggregate_envs("s3rl", "baseline")
    assert envs == sorted(first)
    text = "\n".join(markdown._paper_comparison(scores, ["baseline", "s3rl"], envs))
    assert "| method | ours, 3 envs | ours, 6 envs (1 seed each) | paper, 6 envs |" in text
    assert "at the first seed of each" in text and "Humanoid-v4" in text
    # baseline: 3 envs at seeds 0-2 average 0.5; 6 envs at seed 0, (3 x 0.4 + 3 x 0.1) / 6
    assert "| baseline | 0.50 | 0.25 | 0.45 (TD3) |" in text
    assert "| s3rl | 0.70 | 0.45 | 0.76 (S3RL+TD3) |" in text
    # With every env in the aggregate, one column of ours, as before.
    alone = "\n".join(markdown._paper_comparison(scores, ["s3rl"], sorted(first | later)))
    assert "| method | ours, 6 envs | paper, 6 envs |" in alone


def test_an_env_with_fewer_seeds_so_far_stays_out_of_the_aggregate_not_in_it_at_one_seed():
    # Three envs at 3 seeds, a fourth just begun at 1: the aggregate keeps the three at 3 seeds
    # (9 runs, not 4 envs x 1), and the fourth still gets its own line.
    from snapshotrl.report import markdown

    steps = np.arange(0, 100_001, 5_000)
    ramp = np.linspace(0, 1, len(steps))
    envs = {"Hopper-v4": 3, "Walker2d-v4": 3, "HalfCheetah-v4": 3, "Ant-v4": 1}
    curves = {
        variant: {env: np.stack([ramp * level] * n) for env, n in envs.items()}
        for variant, level in (("baseline", 0.5), ("s3rl", 0.8))
    }
    scores = report.Scores("td3", steps, curves, {}, {})
    assert scores.aggregate_envs("s3rl", "baseline") == [
        "HalfCheetah-v4",
        "Hopper-v4",
        "Walker2d-v4",
    ]
    c = markdown._compare(scores, "s3rl", "baseline", reps=50)
    assert (c.seeds, c.all_envs) == (3, sorted(envs))
    table = "\n".join(markdown._against_baseline_table(scores, [c], "baseline", reps=50))
    assert "| s3rl | HalfCheetah-v4, Hopper-v4, Walker2d-v4 | 9 |" in table
    assert "- s3rl: Ant-v4 left out of the aggregates (1 run a side, against 3 in them)" in table
    lines = "\n".join(markdown._observations(scores, [c], "baseline", reps=50))
    assert "- Ant-v4, s3rl: final normalised score 0.78 vs 0.49" in lines
    # Unequal sides are counted each, in the singular where one run is all it has.
    curves["baseline"]["Ant-v4"] = np.stack([ramp * 0.5] * 2)
    c = markdown._compare(scores, "s3rl", "baseline", reps=50)
    table = "\n".join(markdown._against_baseline_table(scores, [c], "baseline", reps=50))
    assert "- s3rl: Ant-v4 left out of the aggregates (1 run of it, 2 of baseline, against" in table
    # Once the fourth has as many seeds, it is in; at a tie of runs, more envs win.
    for variant in curves:
        curves[variant]["Ant-v4"] = np.stack([ramp] * 3)
    assert len(scores.aggregate_envs("s3rl", "baseline")) == 4
    curves["s3rl"]["Ant-v4"] = np.stack([ramp] * 2)  # 4 envs x 2 = 8 < 3 x 3 = 9
    assert "Ant-v4" not in scores.aggregate_envs("s3rl", "baseline")
    curves["s3rl"]["Swimmer-v4"] = curves["baseline"]["Swimmer-v4"] = np.stack([ramp] * 2)
    assert len(scores.aggregate_envs("s3rl", "baseline")) == 5  # 5 x 2 = 10 > 9


def test_against_s3rl_the_aggregate_is_over_the_envs_it_shares_with_the_baseline():
    # `--baseline s3rl` on the reproduction: jsrl on Hopper only and s3rl+mix on two other envs
    # share no env with each other, so an aggregate over every method's common envs had none
    # (and the report stopped at min() of nothing). It is over s3rl's envs with the baseline.
    from snapshotrl.report.figures import aggregate_variants

    steps = np.arange(0, 100_001, 5_000)
    ramp = np.stack([np.linspace(0, 1, len(steps))] * 3)
    runs_on = {
        "baseline": ["HalfCheetah-v4", "Hopper-v4", "Walker2d-v4"],
        "s3rl": ["HalfCheetah-v4", "Hopper-v4", "Walker2d-v4"],
        "jsrl": ["Hopper-v4"],
        "s3rl+mix": ["HalfCheetah-v4", "Walker2d-v4"],
    }
    curves = {v: {env: ramp for env in envs} for v, envs in runs_on.items()}
    variants = {v: report.Variant(v) for v in runs_on}
    scores = report.Scores("td3", steps, curves, {}, {}, variants=variants)
    for baseline in ("s3rl", "baseline"):
        shown, left_out, envs = aggregate_variants(scores, baseline)
        assert envs == runs_on["s3rl"], baseline
        assert set(shown) == {"baseline", "s3rl"} and set(left_out) == {"jsrl", "s3rl+mix"}


def test_the_teacher_figure_has_the_built_in_teachers_point_and_the_baselines_level(
    tmp_path, monkeypatch
):
    """Runs from before sources.json: their teacher's return is read from the dataset they
    kept, so the method's own cell (the built-in teacher) is a point of the teacher sweep."""
    from snapshotrl.report import figures

    for seed in (1, 2, 3):
        write_run(tmp_path, "Hopper-v4", "baseline", seed, np.full(len(STEPS), 0.2))
        write_run(tmp_path, "Hopper-v4", "s3rl", seed, np.full(len(STEPS), 0.8))
        kept = tmp_path / f"Hopper-v4__td3__s3rl__seed{seed}" / "snapshots.npz"
        np.savez(kept, episode_returns=np.array([3400.0, 3620.0]), episode_lengths=[1000, 1000])
    write_run(
        tmp_path,
        "Hopper-v4",
        "s3rl",
        1,
        np.full(len(STEPS), 0.5),
        tag="teacher-weak",
        sources={"teacher": "weak.pt", "teacher_episode_return": 1760.0},
    )
    drawn = {}
    monkeypatch.setattr(
        figures,
        "plot_parameter",
        lambda points, *a, levels=None, log2=None: drawn.update(
            points=points, levels=levels, log2=log2
        ),
    )
    scores = report.build_scores(report.find_runs([tmp_path]), REFERENCES, "td3")
    figures._parameter_figures(scores, REFERENCES, tmp_path, "baseline")
    ref = REFERENCES["Hopper-v4"]
    normalised = [(r - ref["random"]) / (ref["teacher"] - ref["random"]) for r in (1760, 3510)]
    assert [(round(x, 6), round(y, 6), n) for x, y, *_, n in sorted(drawn["points"])] == [
        (round(normalised[0], 6), 0.5, 1),
        (round(normalised[1], 6), 0.8, 3),
    ]
    assert drawn["levels"] == {"baseline (Hopper-v4), n=3": pytest.approx(0.2)}
    assert drawn["log2"] is False  # the teacher's score on a linear axis, its slope per unit


def write_flat_variant(root, seed, final, tag, config, **kwargs):
    """An s3rl run on Hopper-v4 of the variant ``tag`` whose score is ``final`` throughout."""
    write_run(
        root,
        "Hopper-v4",
        "s3rl",
        seed,
        np.full(len(STEPS), final),
        tag=tag,
        config=config,
        **kwargs,
    )


def test_the_k_figure_draws_each_env_apart_from_the_default_cells_runs_on_it(tmp_path, monkeypatch):
    """The default cell (K = 6) is a point of the K sweep with its runs on the sweep's env only:
    s3rl's runs on the other envs it ran on (here Walker2d, far lower) stay out of the point.
    Its bars are the per-env table's t intervals over seeds, not a bootstrap's (too narrow at
    3 seeds)."""
    from snapshotrl.report import figures

    for seed, final in zip((1, 2, 3), (0.7, 0.8, 0.9)):
        write_run(tmp_path, "Hopper-v4", "baseline", seed, np.full(len(STEPS), 0.3))
        write_run(tmp_path, "Hopper-v4", "s3rl", seed, np.full(len(STEPS), final))
        write_run(tmp_path, "Walker2d-v4", "s3rl", seed, np.full(len(STEPS), 0.1))
        write_flat_variant(tmp_path, seed, 0.5, "K2", {"clusters": 2})
    drawn = {}
    monkeypatch.setattr(
        figures,
        "plot_parameter",
        lambda points, label, *a, levels=None, log2=False: drawn.setdefault(
            label, (points, levels, log2)
        ),
    )
    scores = report.build_scores(report.find_runs([tmp_path]), REFERENCES, "td3")
    figures._parameter_figures(scores, REFERENCES, tmp_path, "baseline")
    points, levels, log2 = drawn["K (value clusters)"]
    assert log2  # K on a log2 axis, as the table's slope is per doubling
    assert sorted((x, round(y, 6), line, n) for x, y, _, _, line, n in points) == [
        (2.0, 0.5, "s3rl (Hopper-v4)", 3),
        (6.0, 0.8, "s3rl (Hopper-v4)", 3),
    ]
    (low, high), *_ = [(lo, hi) for x, _, lo, hi, *_ in points if x == 6.0]
    assert (low, high) == pytest.approx(report.t_interval(np.array([0.7, 0.8, 0.9]))[1:])
    assert low < 0.6 and high > 1.0  # 4.30 standard errors either side at 2 degrees of freedom
    assert levels == {"baseline (Hopper-v4), n=3": pytest.approx(0.3)}
    assert "T (truncation length)" not in drawn  # no T variant: no T figure


def test_a_run_whose_config_does_not_record_the_setting_is_no_cell_of_its_sweep(tmp_path):
    from snapshotrl.report.parameters import setting_lines

    for seed in (1, 2, 3):
        write_run(tmp_path, "Hopper-v4", "s3rl", seed, np.full(len(STEPS), 0.8))
        write_flat_variant(tmp_path, seed, 0.5, "K2", {"clusters": 2})

    def cells():
        scores = report.build_scores(report.find_runs([tmp_path]), REFERENCES, "td3")
        return [
            [(c.x, len(c.finals)) for c in line.cells] for line in setting_lines(scores, "clusters")
        ]

    assert cells() == [[(2.0, 3), (6.0, 3)]]
    for seeds, left in (((2,), [[(2.0, 3), (6.0, 2)]]), ((1, 2, 3), [])):
        for seed in seeds:  # the defaults' runs, as if from before K was recorded
            config = tmp_path / f"Hopper-v4__td3__s3rl__seed{seed}" / "config.json"
            settings = json.loads(config.read_text())
            settings.pop("clusters", None)
            config.write_text(json.dumps(settings))
        # seed 2 alone is left out, not its cell; then none is left but K = 2: no sweep
        assert cells() == left, seeds


def test_the_sweep_table_calls_a_slope_only_where_its_interval_excludes_0(tmp_path):
    """K: 0.9, 0.7 and 0.6 at K = 2, 6 and 10, 3 runs each, falls. T: flat but noisy, no
    clear slope. A variant that changes the teacher as well as K is no cell of the K line."""
    from snapshotrl.report.markdown import _parameter_table

    rng = np.random.default_rng(3)
    for seed in (1, 2, 3):
        noise = rng.normal(0, 0.01)
        write_flat_variant(tmp_path, seed, 0.7 + noise, "", {})
        for tag, config, final in (
            ("K2", {"clusters": 2}, 0.9),
            ("K10", {"clusters": 10}, 0.6),
            ("T50", {"truncate": 50}, 0.7 + rng.normal(0, 0.2)),
            ("T400", {"truncate": 400}, 0.7 + rng.normal(0, 0.2)),
        ):
            write_flat_variant(tmp_path, seed, final + noise, tag, config)
        write_flat_variant(
            tmp_path,
            seed,
            0.0,
            "K4__teacher-weak",
            {"clusters": 4},
            sources={"teacher": "weak.pt", "teacher_episode_return": 900.0},
        )
    scores = report.build_scores(report.find_runs([tmp_path]), REFERENCES, "td3")
    rows = {
        row.split(" | ")[0]: row
        for row in _parameter_table(scores, REFERENCES)
        if row.startswith("| ")
    }
    k_row, t_row = rows["| K"], rows["| T"]
    assert k_row.count(", n = 3") == 3 and "4: " not in k_row and "**falls**" in k_row, k_row
    assert "no clear slope (the interval spans 0)" in t_row, t_row


def test_a_sweeps_slope_is_the_least_squares_one_per_doubling_with_its_t_interval():
    """By hand: on log2 x = 1, 2, 3 the finals 1, 2, 4 have the slope 1.5, residuals 1/6, -1/3,
    1/6, s^2 = (1/6) / 1, se = sqrt(s^2 / 2), and t(0.975, 1 degree of freedom) = 12.706."""
    from snapshotrl.report.parameters import Cell, Line, trend

    cells = [Cell(x, np.array([y])) for x, y in ((2, 1), (4, 2), (8, 4))]
    found = trend(Line("s3rl", "Hopper-v4", cells, log2=True))
    half = 12.7062 * math.sqrt((1 / 6) / 2)
    assert (found.slope, found.low, found.high) == pytest.approx(
        (1.5, 1.5 - half, 1.5 + half), abs=1e-3
    )
    on_x = trend(Line("s3rl", "Hopper-v4", cells, log2=False))
    assert on_x.slope == pytest.approx(0.5)  # on x itself: y = x / 2
    assert trend(Line("s3rl", "Hopper-v4", cells[:2], log2=True)) is None  # 2 runs


def test_every_curve_of_the_learning_curves_is_named_in_a_legend(tmp_path, monkeypatch):
    # jsrl ran on one env only, and not the one that sorts first: a legend on the first panel
    # alone left it unnamed (the reproduction's jsrl on Hopper, after HalfCheetah).
    import matplotlib.figure

    for env, methods in (
        ("Hopper-v4", ("baseline", "s3rl")),
        ("Walker2d-v4", ("baseline", "s3rl", "jsrl")),
    ):
        for method in methods:
            for seed in (1, 2):
                write_run(tmp_path, env, method, seed, np.minimum(STEPS / 100_000, 1.0))
    scores = report.build_scores(report.find_runs([tmp_path]), REFERENCES, "td3")
    shown = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: shown.append(fig))
    report.plot_env_curves(
        scores, ["baseline", "s3rl", "jsrl"], REFERENCES, tmp_path / "curves.png"
    )
    (fig,) = shown
    first = fig.axes[0].get_legend()
    for ax in fig.axes:
        curves = {line.get_label() for line in ax.get_lines() if "seeds" in line.get_label()}
        legend = ax.get_legend() or first
        assert curves and curves <= {t.get_text() for t in legend.get_texts()}, ax.get_title()


NO_TORCH = """
import sys

class NoTorch:  # as if torch were not installed, and noting who asks for it
    asked = []

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] == "torch":
            self.asked.append(name)
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None

sys.meta_path.insert(0, NoTorch())
from snapshotrl.cli import main

code = main(sys.argv[1:])
assert not NoTorch.asked, f"the report imported {NoTorch.asked}"
sys.exit(code)
"""


def test_a_report_needs_no_torch(fixture_runs, tmp_path):
    # (sys.modules["torch"] = None would not do: scipy takes whatever is in sys.modules["torch"]
    # for the module and fails on None.)
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    argv = [
        "report",
        str(fixture_runs),
        "--out",
        str(out),
        "--reps",
        "20",
        "--references",
        str(refs),
    ]
    done = subprocess.run(
        [sys.executable, "-c", NO_TORCH, *argv], capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr
    assert (
        "### Against the baseline" in (out / "report.md").read_text()
        and (out / "td3_sweep_K.png").exists()
    )


def test_per_env_verdicts_rest_on_welch_intervals_that_3_seeds_can_carry(tmp_path):
    """3 vs 3 seeds: a percentile bootstrap calls the spread-out s3rl runs higher; Welch's
    interval (what the report uses) does not. The tight srl runs are higher by either."""
    baseline, spread, tight = [0.3, 0.4, 0.5], [0.9, 1.0, 1.6], [0.80, 0.81, 0.82]
    _, boot_low, _ = report.difference_ci(np.array(spread), np.array(baseline))
    d, welch_low, welch_high = report.welch_interval(np.array(spread), np.array(baseline))
    assert boot_low > 0 > welch_low
    root = tmp_path / "runs"
    for method, finals in (("baseline", baseline), ("s3rl", spread), ("srl", tight)):
        for seed, final in enumerate(finals, 1):
            write_run(root, "Hopper-v4", method, seed, final * np.minimum(STEPS / 50_000, 1.0))
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    argv = ["report", str(root), "--out", str(out), "--reps", "200", "--references", str(refs)]
    assert main([*argv, "--no-paper"]) == 0
    lines = {x.split(":")[0]: x for x in (out / "report.md").read_text().splitlines()}
    s3rl, srl = lines["- Hopper-v4, s3rl"], lines["- Hopper-v4, srl"]
    assert "(n = 3 vs 3), not clearly different (the interval spans 0)" in s3rl
    assert "(n = 3 vs 3), **higher**" in srl
    assert f"{d:+.2f} [{welch_low:+.2f}, {welch_high:+.2f}] (n = 3 vs 3)" in s3rl
    # The per-env final scores: t intervals, with the runs they rest on.
    text = (out / "report.md").read_text()
    table = text[text.index("### Final scores per env") :].splitlines()
    srl_row = next(x for x in table if x.startswith("| srl |"))
    mean, low, high = report.t_interval(np.array(tight))
    assert f"({mean:.2f} [{low:.2f}, {high:.2f}], n = 3)" in srl_row


def test_all_steps_counts_the_teachers_steps_too(tmp_path):
    """--x all-steps: jsrl's roll-ins (teacher_steps) and a dataset's collection episodes
    (sources.json) move a run's evaluations right; runs whose teacher steps are unknown are
    left out, and said so."""
    root = tmp_path / "runs"
    for seed in (1, 2, 3):
        write_run(root, "Hopper-v4", "baseline", seed, 0.8 * np.minimum(STEPS / 150_000, 1.0))
        # jsrl reaches the plateau in 50k student steps, with as many teacher steps again
        write_run(
            root,
            "Hopper-v4",
            "jsrl",
            seed,
            0.8 * np.minimum(STEPS / 50_000, 1.0),
            teacher_steps=[int(min(s, 50_000)) for s in STEPS],
        )
        write_run(
            root,
            "Hopper-v4",
            "s3rl",
            seed,
            0.8 * np.minimum(STEPS / 50_000, 1.0),
            sources={"teacher": "builtin", "teacher_env_steps": 25_000},
        )
    write_run(root, "Hopper-v4", "jsrl", 9, 0.8 * np.minimum(STEPS / 50_000, 1.0))  # unknown
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    headlines, texts = {}, {}
    for x in ("student-steps", "all-steps"):
        out = tmp_path / x
        argv = ["report", str(root), "--out", str(out), "--reps", "200", "--references", str(refs)]
        assert main([*argv, "--x", x]) == 0
        headlines[x] = json.loads((out / "headline.json").read_text())
        texts[x] = (out / "report.md").read_text()
    ratio = {
        (x, m): headlines[x][f"td3/{m}"]["ratio_at_half"]["ratio"]
        for x in headlines
        for m in ("jsrl", "s3rl")
    }
    # At half the baseline's final score (75k steps): 25k student steps, 50k all steps for jsrl,
    # 25k + 25k collection steps for s3rl.
    assert ratio["student-steps", "jsrl"] == pytest.approx(3.0, rel=0.25)
    assert ratio["all-steps", "jsrl"] == pytest.approx(1.5, rel=0.25)
    assert ratio["all-steps", "s3rl"] == pytest.approx(1.5, rel=0.25)
    assert "**Steps are all environment steps**" in texts["all-steps"]
    assert (
        "Teacher steps not known, left out (1):** `Hopper-v4__td3__jsrl__seed9`"
        in texts["all-steps"]
    )
    assert "**Steps are the student's environment steps**" in texts["student-steps"]


def test_envs_with_no_teacher_to_normalise_with_are_left_out_and_named(tmp_path, capsys):
    """A report of runs on an env without a built-in teacher (InvertedDoublePendulum-v4: none
    ships for it) reports the others, and says which env it left out, and why; with only such
    runs, it is a one-line error."""
    root = tmp_path / "runs"
    curve = np.minimum(STEPS / 50_000, 1.0)
    for method in ("baseline", "s3rl"):
        write_run(root, "Hopper-v4", method, 1, 0.5 * curve)
    other = root / "InvertedDoublePendulum-v4__td3__baseline__seed1"
    shutil.copytree(root / "Hopper-v4__td3__baseline__seed1", other)
    config = json.loads((other / "config.json").read_text())
    (other / "config.json").write_text(
        json.dumps({**config, "env_id": "InvertedDoublePendulum-v4"})
    )
    refs = tmp_path / "refs.json"
    # Its random return is given (measuring it is slow): its teacher's is what is missing.
    refs.write_text(
        json.dumps(
            {"Hopper-v4": REFERENCES["Hopper-v4"], "InvertedDoublePendulum-v4": {"random": 1.0}}
        )
    )
    out = tmp_path / "report"
    argv = ["report", str(root), "--out", str(out), "--reps", "100", "--references", str(refs)]
    assert main([*argv, "--no-paper"]) == 0
    text = (out / "report.md").read_text()
    assert "**Envs left out (1):** InvertedDoublePendulum-v4 (1 runs): no teacher's return" in text
    assert "from 2 runs" in text and "| InvertedDoublePendulum-v4 |" not in text
    # Its stored entry is kept as it was; its teacher is still unknown.
    assert json.loads(refs.read_text())["InvertedDoublePendulum-v4"] == {"random": 1.0}
    # With a teacher's return given for PPO's runs only, TD3's are what is left out.
    ppo = root / "InvertedDoublePendulum-v4__ppo__baseline__seed1"
    shutil.copytree(other, ppo)
    (ppo / "config.json").write_text(
        json.dumps({**config, "env_id": "InvertedDoublePendulum-v4", "algorithm": "ppo"})
    )
    per_algo = tmp_path / "per_algo.json"
    per_algo.write_text(
        json.dumps(
            {
                "Hopper-v4": REFERENCES["Hopper-v4"],
                "InvertedDoublePendulum-v4": {"random": 1.0, "ppo": {"teacher": 50.0}},
            }
        )
    )
    argv2 = ["report", str(root), "--out", str(tmp_path / "r3"), "--reps", "100"]
    assert main([*argv2, "--references", str(per_algo), "--no-paper"]) == 0
    text = (tmp_path / "r3" / "report.md").read_text()
    assert "**Envs left out (1):** InvertedDoublePendulum-v4, TD3 runs (1 runs)" in text
    assert "| InvertedDoublePendulum-v4 | 1.0 | 50.0 (given) | – |" in text
    shutil.rmtree(ppo)
    only = tmp_path / "only"
    shutil.copytree(other, only / other.name)
    argv = ["report", str(only), "--out", str(tmp_path / "r2"), "--references", str(refs)]
    assert main(argv) == 2
    assert (
        'no teacher\'s return to normalise InvertedDoublePendulum-v4 with: give it in a --references file ({"InvertedDoublePendulum-v4"'
        in (capsys.readouterr().err)
    )


def test_the_dip_at_the_end_of_the_phase_is_measured_where_the_phase_ends(tmp_path):
    """s3rl learns nothing the plain starts would show until its phase ends at 50k, then
    catches up: lower than the baseline by then, whatever the final scores say."""
    root = tmp_path / "runs"
    for seed, noise in enumerate((0.0, 0.01, -0.01), 1):
        write_run(root, "Hopper-v4", "baseline", seed, 0.8 * np.minimum(STEPS / 150_000, 1) + noise)
        dip = np.where(STEPS <= 50_000, 0.0, 0.8 * np.minimum((STEPS - 50_000) / 50_000, 1))
        write_run(root, "Hopper-v4", "s3rl", seed, dip + noise)
    out = report_of(root, tmp_path)
    text = (out / "report.md").read_text()
    table = text[text.index("### At the end of the snapshot phase") :].splitlines()
    row = next(x for x in table if x.startswith("| s3rl | Hopper-v4 |"))
    # by 50k: the mean of the evaluations at 30k-50k, 0.8 * 40k / 150k for the baseline
    baseline = report.score_at(STEPS, 0.8 * np.minimum(STEPS / 150_000, 1), 50_000)
    assert baseline == pytest.approx(0.8 * 40 / 150)
    assert f"| 50,000 | 0.00 | {baseline:.2f} | {-baseline:+.2f} [" in row
    assert "**lower** | 3 vs 3 |" in row
    assert not any(x.startswith("| baseline |") for x in table[:8])
    end = json.loads((out / "headline.json").read_text())["td3/s3rl"]["phase_end"]["Hopper-v4"]
    assert end["steps"] == 50_000 and end["runs"] == [3, 3]
    assert end["difference"] == pytest.approx(-baseline) and end["ci"][0] < end["ci"][1] < 0


def test_the_runs_table_gives_each_runs_final_return_so_an_outlier_is_found_by_its_seed(tmp_path):
    root = tmp_path / "runs"
    for seed, end in ((1, 0.8), (2, 0.1), (3, 0.8)):  # seed 2 collapses over its last 20k steps
        write_run(root, "Hopper-v4", "baseline", seed, np.where(STEPS < 180_000, 0.8, end))
    text = (report_of(root, tmp_path) / "report.md").read_text()
    # the final return: the mean of the last 10% of the evaluations (180k-200k), in returns
    ref = REFERENCES["Hopper-v4"]
    high, low = (ref["random"] + x * (ref["teacher"] - ref["random"]) for x in (0.8, 0.1))
    row = f"| baseline | Hopper-v4 | 1, 2, 3 | 200,000 | {high:.0f}, {low:.0f}, {high:.0f} | none |"
    assert row in text.splitlines()


def test_a_folder_of_links_to_runs_is_a_folder_of_runs(tmp_path):
    kept = tmp_path / "kept"
    for seed in (1, 2):
        write_run(kept, "Hopper-v4", "s3rl", seed, np.minimum(STEPS / 50_000, 1.0))
    links = tmp_path / "links"
    links.mkdir()
    for run in kept.iterdir():
        (links / run.name).symlink_to(run, target_is_directory=True)
    (links / "loop").symlink_to(links, target_is_directory=True)  # a link back up the tree
    runs = report.find_runs([links])
    assert sorted(r.seed for r in runs) == [1, 2]
    assert all(r.path.parent == links for r in runs)


def test_mixed_starts_are_held_to_the_baseline_at_the_phase_end_and_to_s3rl_at_the_end(
    tmp_path, monkeypatch
):
    """s3rl dips by the phase's end (50k) and ends higher than the baseline; s3rl+mix keeps the
    baseline's score at 50k and ends between the two. Its row says so per env and over both."""
    root = tmp_path / "runs"
    monkeypatch.setitem(REFERENCES, "Ant-v4", {"random": 0.0, "teacher": 5000.0})
    rising = 0.6 * np.minimum(STEPS / 150_000, 1)
    for seed, noise in enumerate((0.0, 0.01, -0.01), 1):
        for env, lift in (("Hopper-v4", 0.0), ("Walker2d-v4", 0.1)):
            write_run(root, env, "baseline", seed, rising + lift + noise)
            dip = np.where(STEPS <= 50_000, 0.0, 0.9 * np.minimum((STEPS - 50_000) / 100_000, 1))
            write_run(root, env, "s3rl", seed, dip + lift + noise)
            mixed = np.where(STEPS <= 50_000, rising, 0.8 * np.minimum(STEPS / 150_000, 1))
            split = {
                "snapshot_starts": 3 * seed,
                "plain_starts": 2,
                "snapshot_steps": 10_000 * seed,
            }
            split["plain_steps"] = 50_000 - split["snapshot_steps"]
            mixed_run = mixed + lift + noise
            phase = split if env == "Hopper-v4" else None  # recorded by the runs of one env
            write_run(root, env, "s3rl+mix", seed, mixed_run, config={"mix_from": 0.0}, phase=phase)
            all_snapshots = {"snapshot_starts": 500, "plain_starts": 0, "snapshot_steps": 50_000}
            all_snapshots["plain_steps"] = 0
            s3rl_run = root / f"{env}__td3__s3rl__seed{seed}" / "done.json"
            if env == "Hopper-v4":
                s3rl_run.write_text(
                    json.dumps(json.loads(s3rl_run.read_text()) | {"phase": all_snapshots})
                )
        write_run(root, "Hopper-v4", "s3rl+stall", seed, rising + 0.3 + noise)  # one env only
        for method in ("baseline", "s3rl"):  # an env the mixed starts did not run on
            write_run(root, "Ant-v4", method, seed, rising + noise)
    refs = tmp_path / "refs.json"
    refs.write_text(json.dumps(REFERENCES))
    out = tmp_path / "report"
    argv = ["report", str(root), "--out", str(out), "--reps", "200", "--references", str(refs)]
    assert main([*argv, "--no-paper"]) == 0
    text = (out / "report.md").read_text()
    mixed_section = text.index("### Mixed starts against their two targets")
    table = text[mixed_section : text.index("**Where the phase's steps went.**")].splitlines()
    rows = {x.split(" | ")[1]: x for x in table if x.startswith("| s3rl+mix |")}
    assert set(rows) == {"Hopper-v4", "Walker2d-v4", "mean of 2 envs"}
    at_end = report.score_at(STEPS, rising, 50_000)  # the same for both: no dip
    for where, lift in (("Hopper-v4", 0.0), ("Walker2d-v4", 0.1), ("mean of 2 envs", 0.05)):
        cells = rows[where].split(" | ")
        assert cells[2:5] == ["50,000", f"{at_end + lift:.2f}", f"{at_end + lift:.2f}"]
        assert cells[5].startswith("+0.00 [") and "not clearly different" in cells[5]
        assert cells[6] == "3 vs 3"
        # final: 0.8 against s3rl's 0.9, lower by 0.10 with the same noise on both sides
        assert cells[7:9] == [f"{0.8 + lift:.2f}", f"{0.9 + lift:.2f}"]
        assert cells[9].startswith("-0.10 [") and "**lower**" in cells[9]
    # s3rl+stall, snapshot starts on the student's stalls, is held to the same two numbers
    (stall,) = [x for x in table if x.startswith("| s3rl+stall |")]
    assert stall.split(" | ")[1] == "Hopper-v4" and "**higher**" in stall.split(" | ")[5]
    # where the phase's steps went: from the runs that recorded it, Hopper's
    split = text[text.index("**Where the phase's steps went.**") :].splitlines()
    (row,) = [x for x in split if x.startswith("| s3rl+mix |")]
    # snapshot steps 10k, 20k, 30k of 50,000; starts 3/5, 6/8, 9/11
    starts = np.mean([3 / 5, 6 / 8, 9 / 11])
    assert row == f"| s3rl+mix | Hopper-v4 | 40% (20% to 60%) | {starts:.0%} | 3 of 3 |"
    assert "| s3rl | Hopper-v4 | 100% (100% to 100%) | 100% | 3 of 3 |" in split
    # its figures: s3rl+mix (on both its envs) next to baseline and s3rl, per env and
    # aggregated over those two, though baseline and s3rl ran on Ant-v4 too; s3rl+stall, on
    # Hopper only, is left to the variants' figure
    for name, caption in (
        ("td3_mixed_starts.png", "Mixed starts per env: s3rl+mix next to baseline and s3rl"),
        ("td3_mixed_aggregate.png", "over Hopper-v4, Walker2d-v4: s3rl+mix next to baseline"),
    ):
        assert (out / name).stat().st_size > 10_000 and caption in text and name in text
    # a report without s3rl+mix or s3rl+stall runs has no such section, and its figures are
    # gone from the folder, where a figure of the user's (not in report.md) stays
    for run in [*root.glob("*s3rl+mix*"), *root.glob("*s3rl+stall*")]:
        shutil.rmtree(run)
    (out / "td3_mine.png").write_bytes(b"not the report's")
    (out / "td3_folder.png").mkdir()  # listed in report.md, but a folder: it stays
    with (out / "report.md").open("a") as md:
        md.write("\n![a folder](td3_folder.png)\n")
    assert main([*argv, "--no-paper"]) == 0
    assert (out / "td3_folder.png").is_dir()
    assert "### Mixed starts" not in (out / "report.md").read_text()
    assert "Mixed starts per env" not in (out / "report.md").read_text()
    assert not (out / "td3_mixed_starts.png").exists()
    assert not (out / "td3_mixed_aggregate.png").exists()
    assert (out / "td3_mine.png").read_bytes() == b"not the report's"
    assert (out / "td3_learning_curves.png").stat().st_size > 10_000  # drawn again
    assert "Where the phase's steps went" not in (out / "report.md").read_text()  # s3rl's alone


def test_a_variant_row_over_other_envs_than_the_baselines_gets_the_baselines_mean_on_its_envs():
    # The baseline has Ant-v4 at 3 seeds, s3rl at 1: the baseline's own row is over 4 envs, s3rl's
    # over 3. Its row is to be read against the baseline on those 3 (0.5 a run), not on 4.
    from snapshotrl.report import markdown

    steps = np.arange(0, 100_001, 5_000)
    ramp = np.linspace(0, 1, len(steps))
    three = ("Hopper-v4", "Walker2d-v4", "HalfCheetah-v4")
    curves = {
        "baseline": {env: np.stack([ramp * 0.5] * 3) for env in three},
        "s3rl": {env: np.stack([ramp * 0.8] * 3) for env in three},
    }
    curves["baseline"]["Ant-v4"] = np.stack([ramp * 0.1] * 3)
    curves["s3rl"]["Ant-v4"] = np.stack([ramp * 0.8])
    scores = report.Scores("td3", steps, curves, {}, {})
    rows = [markdown._compare(scores, v, "baseline", reps=50) for v in ("baseline", "s3rl")]
    table = "\n".join(markdown._against_baseline_table(scores, rows, "baseline", reps=50))
    assert "| baseline | Ant-v4, HalfCheetah-v4, Hopper-v4, Walker2d-v4 | 12 |" in table
    note = [line for line in table.splitlines() if "not the baseline row's" in line]
    assert len(note) == 1 and note[0].startswith(
        "- On HalfCheetah-v4, Hopper-v4, Walker2d-v4 (the envs of s3rl;"
    )
    assert "baseline's Mean is 0.49 [" in note[0] and note[0].endswith("(9 runs)")
    # Over the same envs and seeds as the baseline's row: no such line.
    curves["s3rl"]["Ant-v4"] = np.stack([ramp * 0.8] * 3)
    rows = [markdown._compare(scores, v, "baseline", reps=50) for v in ("baseline", "s3rl")]
    assert "not the baseline row's" not in "\n".join(
        markdown._against_baseline_table(scores, rows, "baseline", reps=50)
    )
