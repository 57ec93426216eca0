"""SnapshotReset: sampling, exact starts, truncation, weaning, vector envs, checkers, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from conftest import bits, first_difference, random_actions, rollout

import snapshotrl
from snapshotrl import SnapshotReset
from snapshotrl.demo import LinearPolicy


def collect(
    env_id: str, episodes: int = 3, every: int = 10, **make_kwargs
) -> snapshotrl.SnapshotDataset:
    env = gym.make(env_id, **make_kwargs)
    policy = LinearPolicy(env, seed=0)
    # A value that grows with the step, so the clusters are meaningful and unequal in size.
    return snapshotrl.collect(
        env,
        policy,
        episodes=episodes,
        every=every,
        seed=1,
        value_fn=lambda obs: float(np.square(obs).sum()),
    )


@pytest.fixture(scope="module")
def hopper_ds():
    return collect("Hopper-v4", episodes=6, every=5)


@pytest.fixture(scope="module")
def cheetah_ds():
    return collect("HalfCheetah-v5", episodes=2, every=10, max_episode_steps=200)


def run(env: gym.Env, steps: int, seed: int = 0) -> list[dict]:
    """Step with random actions; return one record per finished episode."""
    episodes, obs_info = [], env.reset(seed=seed)
    start_info, length = obs_info[1], 0
    for action in random_actions(env, steps, seed):
        _, _, terminated, truncated, info = env.step(action)
        length += 1
        if terminated or truncated:
            episodes.append(
                {
                    "start": start_info,
                    "length": length,
                    "terminated": terminated,
                    "truncated": truncated,
                    "info": info,
                }
            )
            start_info, length = env.reset()[1], 0
    return episodes


def test_clusters_are_drawn_about_equally(hopper_ds):
    env = SnapshotReset(
        gym.make("Hopper-v4"), hopper_ds, clusters=4, truncate=1, phase_steps=10**9, seed=0
    )
    clusters = []
    for _ in range(4000):
        clusters.append(env.reset()[1]["snapshot"]["cluster"])
        env.step(env.action_space.sample())
    shares = np.bincount(clusters, minlength=4) / len(clusters)
    sizes = np.bincount(env.labels, minlength=4)
    assert sizes.max() > 2 * sizes.min(), "the test needs unequal clusters to mean anything"
    assert np.allclose(shares, 0.25, atol=0.03)
    uniform = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, clusters=None, seed=0)
    drawn = [uniform.reset()[1]["snapshot"]["index"] for _ in range(4000)]
    assert np.allclose(
        np.bincount(env.labels[drawn], minlength=4) / 4000, sizes / sizes.sum(), atol=0.03
    )


def test_a_reset_puts_the_env_exactly_where_restoring_by_hand_does(hopper_ds):
    env = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, truncate=None, seed=3)
    for episode in range(3):
        obs, info = env.reset()
        index = info["snapshot"]["index"]
        assert info["snapshot"]["value"] == hopper_ds.values[index]
        assert info["snapshot"]["step"] == hopper_ds.step_index[index]
        by_hand = gym.make("Hopper-v4")
        hand_obs, _ = snapshotrl.restore(by_hand, hopper_ds[index], restore_rng=False)
        assert bits(obs) == bits(hand_obs)
        actions = random_actions(by_hand, 40, seed=episode)
        ours = [bits(env.step(a)[0]) for a in actions[:5]]  # the episode may end early:
        theirs = [bits(by_hand.step(a)[0]) for a in actions[:5]]  # compare its first steps
        assert ours == theirs


def test_stt_truncates_after_exactly_t_steps(cheetah_ds):
    env = SnapshotReset(
        gym.make("HalfCheetah-v5", max_episode_steps=200),
        cheetah_ds,
        truncate=25,
        phase_steps=10**9,
        seed=0,
    )
    episodes = run(env, 500)
    assert len(episodes) == 20  # HalfCheetah never terminates: every episode is T steps
    for e in episodes:  # late snapshots (step > 175 of 200) get their T steps too
        assert e["length"] == 25 and e["truncated"] and not e["terminated"]
    assert any(e["start"]["snapshot"]["step"] > 175 for e in episodes)


def test_terminated_episodes_are_not_relabelled(hopper_ds):
    env = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, truncate=100, phase_steps=10**9, seed=0)
    episodes = run(env, 600)
    falls = [e for e in episodes if e["terminated"]]
    assert falls and all(not e["truncated"] and e["length"] <= 100 for e in falls)


def test_no_stt_keeps_the_envs_own_horizon_from_the_teachers_start(cheetah_ds):
    env = SnapshotReset(
        gym.make("HalfCheetah-v5", max_episode_steps=200),
        cheetah_ds,
        truncate=None,
        phase_steps=10**9,
        seed=1,
    )
    episodes = run(env, 1500)
    assert len(episodes) >= 5
    for e in episodes:
        assert e["length"] == 200 - e["start"]["snapshot"]["step"] and e["truncated"]


def test_the_papers_srl_gives_each_snapshot_a_fresh_time_limit(cheetah_ds):
    """srl-paper: what the paper's code did, the whole 200-step limit counted from the snapshot."""
    settings = snapshotrl.method_settings("srl-paper")
    env = SnapshotReset(
        gym.make("HalfCheetah-v5", max_episode_steps=200),
        cheetah_ds,
        clusters=settings["clusters"],
        truncate=settings["truncate"],
        fresh_time_limit=settings["fresh_time_limit"],
        phase_steps=10**9,
        seed=1,
    )
    episodes = run(env, 1200)
    assert len(episodes) == 6 and any(e["start"]["snapshot"]["step"] > 100 for e in episodes)
    for e in episodes:  # HalfCheetah never terminates: every episode is the whole limit
        assert e["length"] == 200 and e["truncated"] and not e["terminated"]
        assert e["info"]["phase_episode"]["l"] == 200  # a snapshot episode, kept apart
    # After the phase the env's own limit is back, counted from the plain start.
    env.phase_steps = env.total_steps
    episodes = run(env, 400)
    assert all(e["length"] == 200 and "phase_episode" not in e["info"] for e in episodes[1:])


@pytest.mark.parametrize("phase_steps", [0, 1, 37, 250])
def test_the_phase_ends_at_exactly_phase_steps(hopper_ds, phase_steps):
    env = SnapshotReset(
        gym.make("Hopper-v4"), hopper_ds, truncate=30, phase_steps=phase_steps, seed=0
    )
    episodes = run(env, phase_steps + 400)
    phase_lengths, after = [], []
    steps = 0
    for e in episodes:
        (phase_lengths if "snapshot" in e["start"] else after).append(e)
        if "snapshot" in e["start"]:
            steps += e["length"]
    assert steps == phase_steps  # the episode running at the switch is cut there
    assert all(e["length"] <= 30 for e in phase_lengths)
    assert after and all("snapshot" not in e["start"] for e in after)
    assert any(e["length"] > 30 for e in after) or phase_steps == 250  # no STT after weaning
    assert env.total_steps == phase_steps + 400 and not env.in_phase
    assert [s.snapshot >= 0 for s in env.starts] == ["snapshot" in e["start"] for e in episodes] + [
        False
    ]


def test_after_the_phase_the_wrapper_is_transparent(hopper_ds):
    wrapped = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, phase_steps=0)
    plain = gym.make("Hopper-v4")
    actions = random_actions(plain, 300, seed=0)
    assert bits(wrapped.reset(seed=5)[0]) == bits(plain.reset(seed=5)[0])
    assert first_difference(rollout(wrapped, actions), rollout(plain, actions)) is None


def test_baseline_plus_stt_truncates_plain_resets(hopper_ds):
    env = SnapshotReset(gym.make("HalfCheetah-v5"), None, truncate=20, phase_steps=100, seed=0)
    episodes = run(env, 300)
    assert [e["length"] for e in episodes[:5]] == [20] * 5
    assert [e["info"]["phase_episode"]["index"] for e in episodes[:5]] == [-1] * 5
    assert all("snapshot" not in e["start"] for e in episodes)
    assert all(s.snapshot == -1 for s in env.starts)


def test_snapshot_episodes_are_reported_apart(hopper_ds):
    inner = gym.wrappers.RecordEpisodeStatistics(gym.make("Hopper-v4"))
    env = SnapshotReset(inner, hopper_ds, truncate=15, phase_steps=200, seed=0)
    episodes = run(env, 800)
    kinds = set()
    for e in episodes:
        if "snapshot" in e["start"]:
            stats = e["info"]["phase_episode"]
            assert "episode" not in e["info"] and stats["l"] == e["length"]
            assert stats["teacher_return"] == hopper_ds.return_so_far[stats["index"]]
            if "inner" in stats:  # the inner wrapper saw the end (a fall), not our truncation
                kinds.add("inner")
                assert stats["inner"]["l"] == e["length"]
                assert stats["r"] == pytest.approx(stats["inner"]["r"])  # the student's own return
        else:
            kinds.add("real")
            assert "phase_episode" not in e["info"] and e["info"]["episode"]["l"] == e["length"]
    assert kinds == {"inner", "real"}


def test_seeded_resets_are_reproducible(hopper_ds):
    def indices(seed):
        env = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=None)
        first = env.reset(seed=seed)[1]["snapshot"]["index"]
        return [first] + [env.reset()[1]["snapshot"]["index"] for _ in range(20)]

    assert indices(4) == indices(4) and indices(4) != indices(5)
    a = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=9)
    b = SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=9)
    assert [a.reset()[1]["snapshot"]["index"] for _ in range(20)] == [
        b.reset()[1]["snapshot"]["index"] for _ in range(20)
    ]


@pytest.mark.parametrize(
    "prob, at, expected",
    [(0.3, 0, 0.3), ((0.0, 1.0), 0, 0.0), ((0.0, 1.0), 250, 0.25), ((0.2, 0.6), 750, 0.5)],
)
def test_mixed_starts_are_plain_with_the_scheduled_probability(hopper_ds, prob, at, expected):
    """s3rl+mix: during the phase a reset is plain with probability p, constant or rising
    linearly over the phase; 4,000 resets at a step land within 5 binomial sds of it."""
    env = SnapshotReset(
        gym.make("Hopper-v4"), hopper_ds, plain_reset_prob=prob, phase_steps=1000, seed=3
    )
    env.total_steps = at  # resets do not step: the probability is the one at this step
    n = 4000
    plain = sum(env.reset()[1].get("snapshot") is None for _ in range(n))
    assert plain == sum(s.snapshot == -1 for s in env.starts)
    assert abs(plain - n * expected) <= 5 * np.sqrt(n * expected * (1 - expected)) + 1e-9
    assert snapshotrl.wrappers.plain_reset_probability(prob, at, 1000) == pytest.approx(expected)


def test_mixed_plain_episodes_are_real_episodes(hopper_ds):
    """A plain start in the phase is a real episode: info["episode"], the env's own time limit
    (no STT cut), not truncated where the phase ends; the snapshot ones are STT's phase
    episodes, as without mixing."""
    inner = gym.wrappers.RecordEpisodeStatistics(gym.make("Pendulum-v1"))  # 200 steps, no falls
    ds = collect("Pendulum-v1", episodes=2, every=10)
    env = SnapshotReset(inner, ds, truncate=20, phase_steps=700, plain_reset_prob=0.5, seed=1)
    episodes = run(env, 1400)
    plain = [e for e in episodes if "snapshot" not in e["start"]]
    in_phase = [e for e in episodes if "snapshot" in e["start"]]
    assert plain and in_phase
    for e in in_phase:
        assert e["length"] == 20 and "phase_episode" in e["info"] and "episode" not in e["info"]
    starts = {s.step: s for s in env.starts}
    for e in episodes:
        if "snapshot" not in e["start"]:  # plain, in the phase or after it: whole and real
            assert e["length"] == 200 and e["info"]["episode"]["l"] == 200
            assert "phase_episode" not in e["info"]
    assert any(s.snapshot == -1 and s.step < 700 for s in starts.values())  # some in the phase


@pytest.mark.parametrize("method", ["s3rl+mix", "baseline+stt"])
def test_in_phase_episode_says_which_episodes_are_reported_apart(hopper_ds, method):
    """What PPO's phase_normalisation="frozen" reads: true for the episodes that end in
    info["phase_episode"], false for real ones (plain starts in the phase, or after it)."""
    dataset, prob = (hopper_ds, 0.5) if method == "s3rl+mix" else (None, 0.0)
    env = SnapshotReset(
        gym.make("Hopper-v4"), dataset, truncate=20, phase_steps=300, plain_reset_prob=prob, seed=1
    )
    env.reset(seed=0)
    flags, reported = [], []
    for action in random_actions(env, 700, seed=0):
        flag = env.in_phase_episode
        _, _, terminated, truncated, info = env.step(action)
        assert env.in_phase_episode == flag  # it changes at resets only
        if terminated or truncated:
            flags.append(flag)
            reported.append("phase_episode" in info)
            env.reset()
    assert flags == reported
    assert True in flags and flags[-1] is False  # phase episodes, then real ones after weaning
    if method == "s3rl+mix":  # plain starts in the phase were among the real ones
        assert any(s.step < 300 and s.snapshot == -1 for s in env.starts)


def test_mixing_resumes_and_reseeds_like_the_sampler(hopper_ds):
    make = lambda seed=5: SnapshotReset(  # noqa: E731
        gym.make("Hopper-v4"), hopper_ds, plain_reset_prob=(0.2, 0.8), phase_steps=100, seed=seed
    )
    a, b = make(), make()
    for _ in range(30):
        a.reset()
    b.load_state_dict(a.state_dict())
    assert [a.reset()[1].get("snapshot") is None for _ in range(50)] == [
        b.reset()[1].get("snapshot") is None for _ in range(50)
    ]
    kinds = lambda env, seed: (
        [env.reset(seed=seed)[1].get("snapshot") is None]
        + [  # noqa: E731
            env.reset()[1].get("snapshot") is None for _ in range(40)
        ]
    )
    assert kinds(make(None), 4) == kinds(make(None), 4) != kinds(make(None), 5)
    # Without mixing nothing is drawn for it: the snapshot sampler's stream is the one it was.
    plain, mixed = (
        SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=2, **kw)
        for kw in ({}, {"plain_reset_prob": 0.0})
    )
    assert mixed._mix_rng is None
    assert [plain.reset()[1]["snapshot"]["index"] for _ in range(10)] == [
        mixed.reset()[1]["snapshot"]["index"] for _ in range(10)
    ]


@pytest.mark.parametrize("bad", [1.5, -0.1, (0.0, 2.0), (0.1, 0.2, 0.3), "half", True])
def test_mixing_refuses_what_is_not_a_probability(hopper_ds, bad):
    with pytest.raises(ValueError, match="plain_reset_prob"):
        SnapshotReset(gym.make("Hopper-v4"), hopper_ds, plain_reset_prob=bad)
    with pytest.raises(ValueError, match="dataset"):
        SnapshotReset(gym.make("Hopper-v4"), None, plain_reset_prob=0.5)


def test_vector_envs_mix_over_each_sub_envs_share(hopper_ds):
    envs = snapshotrl.make_vector_env(
        "Hopper-v4", 2, hopper_ds, phase_steps=400, truncate=10, plain_reset_prob=(0.0, 1.0), seed=0
    )
    try:
        assert envs.get_attr("plain_reset_prob") == ((0.0, 1.0), (0.0, 1.0))
        envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(300):
            envs.step(envs.action_space.sample())
        for starts in vector_starts(envs):
            early = [s for s in starts if s.step < 50]
            late = [s for s in starts if 150 <= s.step < 200]
            assert sum(s.snapshot >= 0 for s in early) > sum(s.snapshot >= 0 for s in late)
    finally:
        envs.close()


class ScriptedReturns(gym.Wrapper):
    """Inside SnapshotReset: rewards that make the k-th plain episode of Pendulum (200 steps)
    return ``returns[k]``, and 0 in snapshot episodes. Which kind of episode runs is only known
    outside, so the test's loop sets ``plain`` and counts ``plain_episodes``. Its counters are
    the test's bookkeeping, not env state a snapshot must restore."""

    def __init__(self, env, returns):
        super().__init__(env)
        self.returns, self.plain_episodes, self.plain = list(returns), 0, True

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        k = min(self.plain_episodes, len(self.returns) - 1)
        reward = self.returns[k] / 200 if self.plain else 0.0
        return obs, reward, terminated, truncated, info


snapshotrl.register_stateless_wrapper(ScriptedReturns)


def stall_run(returns, window=3, steps=6000, phase_steps=5000, state_at=None, length=200):
    """Pendulum (``length`` steps an episode, never terminated), T=20, s3rl+stall; the k-th
    plain episode returns ``returns[k]``. The kinds of start in order, "p" or "s", and the
    wrapper (or, with ``state_at``, its state after that many steps)."""
    ds = collect("Pendulum-v1", episodes=2, every=10, max_episode_steps=length)
    scripted = ScriptedReturns(gym.make("Pendulum-v1", max_episode_steps=length), returns)
    env = SnapshotReset(
        scripted, ds, truncate=20, phase_steps=phase_steps, stall_window=window, seed=1
    )
    kinds, (_, info), new_episode = [], env.reset(seed=0), True
    for t, action in enumerate(random_actions(env, steps, seed=0)):
        if new_episode:
            scripted.plain = "snapshot" not in info
            kinds.append("p" if scripted.plain else "s")
        if t == state_at:
            return env.state_dict()
        _, _, terminated, truncated, _ = env.step(action)
        new_episode = terminated or truncated
        if new_episode:
            scripted.plain_episodes += scripted.plain
            _, info = env.reset()
    return "".join(kinds), env


def test_stall_starts_are_plain_while_the_student_improves():
    """s3rl+stall: every start of the phase is plain while each plain episode's return is
    higher than the last (a mean of 3 always above the mean of the 3 before)."""
    kinds, env = stall_run(returns=range(100))
    assert set(kinds) == {"p"} and len(kinds) == 30
    assert all(s.snapshot == -1 for s in env.starts)


def test_after_a_stall_come_snapshot_starts_for_the_plain_episodes_steps():
    """Returns 0, 1, 2, 3, 4, 5, then 5 again and again: the first check (after 6 plain
    episodes) sees a mean of 4 after 1, improving; the means stop rising at the 11th plain
    episode (5 after 5: not higher). After it and after every plain episode since, 200 steps of
    snapshot starts (10 episodes of T=20), then a plain start, until the phase ends at 5,000
    steps; only plain starts after it."""
    kinds, env = stall_run(returns=[0, 1, 2, 3, 4, 5] + [5] * 100)
    in_phase = "".join(k for k, s in zip(kinds, env.starts) if s.step < 5000)
    assert in_phase == "p" * 11 + ("s" * 10 + "p") * ((5000 - 11 * 200) // 400)
    after = [k for k, s in zip(kinds, env.starts) if s.step >= 5000]
    assert after and set(after) == {"p"}


def test_the_snapshot_episode_that_spends_a_stalls_steps_goes_on_to_its_end():
    """Flat returns, 150-step plain episodes, T=20: the first check (after 6) is a stall, and
    every plain episode is followed by 8 snapshot episodes (160 steps: the 8th starts with 10
    of the 150 left and runs its 20), until the phase ends in the middle of a stall."""
    kinds, env = stall_run(returns=[5.0] * 100, length=150)
    in_phase = "".join(k for k, s in zip(kinds, env.starts) if s.step < 5000)
    cycles = (5000 - 6 * 150) // (160 + 150)
    assert in_phase == "p" * 6 + ("s" * 8 + "p") * cycles + "s" * 4  # 4930 + 4 x 20 > 5000
    assert env.phase_split() == {
        "snapshot_starts": 8 * cycles + 4,
        "plain_starts": 6 + cycles,
        "snapshot_steps": 160 * cycles + 70,  # the last one cut at 5,000 by the phase's end
        "plain_steps": 150 * (6 + cycles),
    }


def test_a_stall_after_a_short_plain_episode_gives_at_least_one_snapshot_episode():
    """The stall's steps are spent by snapshot steps; the snapshot episode running when they
    are spent goes on to its end (T=20), so a 3-step budget still gives one whole episode."""
    gate = snapshotrl.wrappers.StallGate(window=1)
    gate.plain_episode_ended(5.0, length=3)
    gate.plain_episode_ended(4.0, length=3)
    assert gate.snapshot_next() and gate.budget == 3
    for _ in range(3):
        gate.snapshot_step()
    assert not gate.snapshot_next()
    gate.snapshot_step()  # more snapshot steps than the budget: it stays at 0
    assert gate.budget == 0


def test_stall_starts_resume_where_they_stopped():
    """A wrapper loaded with the state of one stopped mid-stall (100 steps into the 200 of the
    first stall) goes on with snapshot starts, where a fresh one would start plain."""
    returns = [0, 1, 2, 3, 4, 5] + [5] * 100
    state = stall_run(returns, state_at=2300)
    assert state["stall"]["budget"] == 100
    assert state["stall"]["returns"] == pytest.approx([5.0] * 6)  # the 6th to the 11th
    ds = collect("Pendulum-v1", episodes=2, every=10)

    def make():
        return SnapshotReset(
            gym.make("Pendulum-v1"), ds, truncate=20, phase_steps=5000, stall_window=3, seed=1
        )

    fresh, loaded = make(), make()
    loaded.load_state_dict(state)
    assert loaded.state_dict()["stall"] == state["stall"]
    assert "snapshot" in loaded.reset()[1] and "snapshot" not in fresh.reset()[1]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"stall_window": 0}, "stall_window"),
        ({"stall_window": 2.5}, "stall_window"),
        ({"stall_window": 3, "plain_reset_prob": 0.5}, "plain_reset_prob"),
        ({"stall_window": 3, "dataset": None}, "dataset"),
    ],
)
def test_stall_starts_refuse_bad_settings(hopper_ds, kwargs, match):
    kwargs = {"dataset": hopper_ds, **kwargs}
    with pytest.raises(ValueError, match=match):
        SnapshotReset(gym.make("Hopper-v4"), kwargs.pop("dataset"), **kwargs)


def test_vector_envs_watch_their_own_plain_episodes_for_stalls(hopper_ds):
    envs = snapshotrl.make_vector_env(
        "Hopper-v4", 2, hopper_ds, phase_steps=4000, truncate=10, stall_window=2, seed=0
    )
    try:
        assert envs.get_attr("stall_window") == (2, 2)
        envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(1500):
            envs.step(envs.action_space.sample())
        for starts, gate in zip(vector_starts(envs), envs.get_attr("_gate")):
            assert all(s.snapshot == -1 for s in starts[:4])  # until 4 plain episodes ended
            plain = [s for s in starts if s.snapshot == -1]
            assert len(plain) >= 4 and len(plain) < len(starts)  # random play stalls
            assert gate.returns and len(gate.returns) <= 4
    finally:
        envs.close()


def vector_starts(envs) -> list[list]:
    return list(envs.get_attr("starts"))


@pytest.mark.parametrize("vectorization", ["sync", "async"])
@pytest.mark.parametrize(
    "mode", [gym.vector.AutoresetMode.NEXT_STEP, gym.vector.AutoresetMode.SAME_STEP]
)
def test_vector_envs_split_the_phase_and_sample_their_own_snapshots(hopper_ds, vectorization, mode):
    envs = snapshotrl.make_vector_env(
        "Hopper-v4",
        3,
        hopper_ds,
        vectorization=vectorization,
        autoreset_mode=mode,
        phase_steps=301,
        truncate=10,
        seed=0,
    )
    try:
        envs.reset(seed=0)
        envs.action_space.seed(0)
        for _ in range(200):
            envs.step(envs.action_space.sample())
        totals = envs.get_attr("total_steps")
        shares = envs.get_attr("phase_steps")
        assert list(shares) == [101, 100, 100] and sum(shares) == 301
        for starts, total, share in zip(vector_starts(envs), totals, shares):
            in_phase = [s for s in starts if s.step < share]
            assert in_phase and all(s.snapshot >= 0 for s in in_phase)
            assert all(s.snapshot == -1 for s in starts if s.step >= share)
            assert total > share  # every sub-env went past its share...
            assert any(s.snapshot == -1 for s in starts)  # ...and was weaned
        sequences = [[s.snapshot for s in starts[:6]] for starts in vector_starts(envs)]
        assert len({tuple(seq) for seq in sequences}) == 3  # each sub-env draws its own
    finally:
        envs.close()


def test_gymnasium_env_checker(hopper_ds):
    from gymnasium.utils.env_checker import check_env

    check_env(SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=0), skip_render_check=True)


def test_stable_baselines3_env_checker(hopper_ds):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3_env_checker.check_env(SnapshotReset(gym.make("Hopper-v4"), hopper_ds, seed=0), warn=True)


# --- bad input, refused at construction ------------------------------------------------------


def test_refuses_a_dataset_from_another_env(hopper_ds):
    with pytest.raises(snapshotrl.SnapshotMismatchError, match="env id"):
        SnapshotReset(gym.make("Hopper-v5"), hopper_ds)
    with pytest.raises(snapshotrl.SnapshotMismatchError, match="terminate_when_unhealthy"):
        SnapshotReset(gym.make("Hopper-v4", terminate_when_unhealthy=False), hopper_ds)


def test_refuses_a_dataset_without_values_when_clustering():
    ds = snapshotrl.collect("Hopper-v4", lambda obs: np.zeros(3), episodes=1, every=5)
    with pytest.raises(ValueError, match="clusters needs teacher values"):
        SnapshotReset(gym.make("Hopper-v4"), ds, clusters=6)
    SnapshotReset(gym.make("Hopper-v4"), ds, clusters=None)  # uniform sampling needs none


def test_refuses_an_empty_dataset(hopper_ds):
    empty = snapshotrl.SnapshotDataset(
        hopper_ds.fingerprint,
        {k: v[:0] for k, v in hopper_ds._arrays.items()},
        hopper_ds.values[:0],
        {},
    )
    with pytest.raises(ValueError, match="empty"):
        SnapshotReset(gym.make("Hopper-v4"), empty)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"clusters": 0}, "clusters must be a positive integer"),
        ({"clusters": 2.5}, "clusters must be a positive integer"),
        ({"clusters": 0, "dataset": None}, "clusters must be a positive integer"),
        ({"truncate": 0}, "truncate must be a positive integer"),
        ({"truncate": -5}, "truncate must be a positive integer"),
        ({"phase_steps": -1}, "phase_steps must be an integer >= 0"),
        ({"seed": "zero"}, "seed must be an integer"),
    ],
)
def test_refuses_bad_settings(hopper_ds, kwargs, message):
    kwargs = {"dataset": hopper_ds, **kwargs}
    with pytest.raises(ValueError, match=message):
        SnapshotReset(gym.make("Hopper-v4"), **kwargs)


def test_refuses_a_non_dataset():
    with pytest.raises(TypeError, match="SnapshotDataset"):
        SnapshotReset(gym.make("Hopper-v4"), [1, 2, 3])
