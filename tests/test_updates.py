"""The fast TD3 and SAC updates compute what CleanRL's straightforward ones compute.

The reference here is CleanRL's formulation, written out as it is there: two separate
Q-networks, two mse losses, the actor's loss backpropagated into the critic too, per-parameter
target updates, default (multi-tensor) Adam. The fast path stacks the critics, freezes their
weights in the actor's loss, fuses Adam and the target update. Same starting weights, same
batch, same random draws: after a dozen updates every parameter must agree to float rounding.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from snapshotrl.algos import sac, td3
from snapshotrl.algos.ensemble import CriticEnsemble
from snapshotrl.algos.torch_utils import adam, polyak_update

OBS, ACT, BATCH, UPDATES = 11, 3, 64, 12


def fixed_batch(seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {
        "obs": torch.randn(BATCH, OBS, generator=g),
        "actions": torch.rand(BATCH, ACT, generator=g) * 2 - 1,
        "rewards": torch.randn(BATCH, generator=g),
        "next_obs": torch.randn(BATCH, OBS, generator=g),
        "terminated": (torch.rand(BATCH, generator=g) < 0.2).float(),
    }


def assert_close(reference: dict[str, torch.Tensor], fast: dict[str, torch.Tensor]) -> None:
    assert reference.keys() == fast.keys()
    for name in reference:
        torch.testing.assert_close(fast[name], reference[name], rtol=1e-4, atol=1e-5, msg=name)


def test_the_ensemble_is_the_two_networks():
    torch.manual_seed(0)
    q1, q2 = td3.QNetwork(OBS, ACT), td3.QNetwork(OBS, ACT)
    ensemble = CriticEnsemble([q1, q2])
    batch = fixed_batch()
    q = ensemble(batch["obs"], batch["actions"])
    torch.testing.assert_close(q[0], q1(batch["obs"], batch["actions"]).view(-1))
    torch.testing.assert_close(q[1], q2(batch["obs"], batch["actions"]).view(-1))
    torch.testing.assert_close(ensemble(batch["obs"], batch["actions"], members=1)[0], q[0])
    for i, net in enumerate((q1, q2)):
        assert all(
            torch.equal(v, ensemble.member_state_dict(i)[k]) for k, v in net.state_dict().items()
        )
    # Frozen: the gradient reaches the inputs (the actor's loss needs it), not the weights.
    action = batch["actions"].clone().requires_grad_()
    ensemble(batch["obs"], action, members=1, frozen=True).sum().backward()
    assert action.grad is not None and all(p.grad is None for p in ensemble.parameters())
    with pytest.raises(RuntimeError, match="does not fit"):
        ensemble.load_member_state_dict(0, td3.QNetwork(OBS + 1, ACT).state_dict())


def test_td3_updates_match_cleanrl():
    config = td3.TD3Config()
    torch.manual_seed(1)
    low, high = -np.ones(ACT, np.float32), np.ones(ACT, np.float32)
    actor, qf1, qf2 = td3.Actor(OBS, ACT, low, high), td3.QNetwork(OBS, ACT), td3.QNetwork(OBS, ACT)
    actor_target, qf1_target, qf2_target = (
        copy.deepcopy(actor),
        copy.deepcopy(qf1),
        copy.deepcopy(qf2),
    )
    q_optimizer = torch.optim.Adam(
        list(qf1.parameters()) + list(qf2.parameters()), lr=config.learning_rate
    )
    actor_optimizer = torch.optim.Adam(list(actor.parameters()), lr=config.learning_rate)

    fast_actor, fast_actor_target = copy.deepcopy(actor), copy.deepcopy(actor)
    critics, critics_target = CriticEnsemble([qf1, qf2]), CriticEnsemble([qf1, qf2])
    fast_q_optimizer = adam(critics.parameters(), config.learning_rate)
    fast_actor_optimizer = adam(fast_actor.parameters(), config.learning_rate)

    for step in range(UPDATES):
        batch = fixed_batch(step % 3)
        torch.manual_seed(100 + step)  # CleanRL's critic update, verbatim
        with torch.no_grad():
            clipped_noise = (torch.randn_like(batch["actions"]) * config.policy_noise).clamp(
                -config.noise_clip, config.noise_clip
            ) * actor_target.action_scale
            next_actions = (actor_target(batch["next_obs"]) + clipped_noise).clamp(
                actor.action_bias - actor.action_scale, actor.action_bias + actor.action_scale
            )
            min_qf_next = torch.min(
                qf1_target(batch["next_obs"], next_actions),
                qf2_target(batch["next_obs"], next_actions),
            ).view(-1)
            next_q = batch["rewards"] + (1 - batch["terminated"]) * config.gamma * min_qf_next
        qf_loss = F.mse_loss(qf1(batch["obs"], batch["actions"]).view(-1), next_q) + F.mse_loss(
            qf2(batch["obs"], batch["actions"]).view(-1), next_q
        )
        q_optimizer.zero_grad()
        qf_loss.backward()
        q_optimizer.step()
        torch.manual_seed(100 + step)
        fast_loss = td3.update_critics(
            critics, critics_target, fast_actor_target, fast_q_optimizer, batch, config
        )
        torch.testing.assert_close(fast_loss, qf_loss.detach(), rtol=1e-4, atol=1e-5)

        if step % config.policy_frequency == 0:
            actor_loss = -qf1(batch["obs"], actor(batch["obs"])).mean()
            actor_optimizer.zero_grad()
            actor_loss.backward()
            actor_optimizer.step()
            with torch.no_grad():
                for net, target in ((actor, actor_target), (qf1, qf1_target), (qf2, qf2_target)):
                    for param, target_param in zip(net.parameters(), target.parameters()):
                        target_param.data.copy_(
                            config.tau * param.data + (1 - config.tau) * target_param.data
                        )
            td3.update_actor(fast_actor, critics, fast_actor_optimizer, batch)
            polyak_update([(fast_actor, fast_actor_target), (critics, critics_target)], config.tau)

    assert_close(actor.state_dict(), fast_actor.state_dict())
    assert_close(actor_target.state_dict(), fast_actor_target.state_dict())
    for i, (net, target) in enumerate(((qf1, qf1_target), (qf2, qf2_target))):
        assert_close(net.state_dict(), critics.member_state_dict(i))
        assert_close(target.state_dict(), critics_target.member_state_dict(i))
    assert not torch.equal(
        actor.fc1.weight, td3.Actor(OBS, ACT, low, high).fc1.weight
    )  # it did learn


def test_sac_updates_match_cleanrl():
    config = sac.SACConfig()
    torch.manual_seed(2)
    low, high = -np.ones(ACT, np.float32), np.ones(ACT, np.float32)
    actor, qf1, qf2 = (
        sac.Actor(OBS, ACT, low, high),
        sac.SoftQNetwork(OBS, ACT),
        sac.SoftQNetwork(OBS, ACT),
    )
    qf1_target, qf2_target = copy.deepcopy(qf1), copy.deepcopy(qf2)
    q_optimizer = torch.optim.Adam(list(qf1.parameters()) + list(qf2.parameters()), lr=config.q_lr)
    actor_optimizer = torch.optim.Adam(list(actor.parameters()), lr=config.policy_lr)
    target_entropy = -float(ACT)
    log_alpha = torch.zeros(1, requires_grad=True)
    a_optimizer = torch.optim.Adam([log_alpha], lr=config.q_lr)
    alpha = log_alpha.exp().item()

    fast_actor = copy.deepcopy(actor)
    critics, critics_target = CriticEnsemble([qf1, qf2]), CriticEnsemble([qf1, qf2])
    fast_q_optimizer = adam(critics.parameters(), config.q_lr)
    fast_actor_optimizer = adam(fast_actor.parameters(), config.policy_lr)
    fast_log_alpha = torch.zeros(1, requires_grad=True)
    fast_a_optimizer = torch.optim.Adam([fast_log_alpha], lr=config.q_lr)
    fast_alpha = fast_log_alpha.exp().detach()

    for step in range(UPDATES):
        batch = fixed_batch(step % 3)
        torch.manual_seed(200 + step)  # CleanRL's update, verbatim
        with torch.no_grad():
            next_actions, next_log_pi, _ = actor.get_action(batch["next_obs"])
            min_qf_next = (
                torch.min(
                    qf1_target(batch["next_obs"], next_actions),
                    qf2_target(batch["next_obs"], next_actions),
                )
                - alpha * next_log_pi
            )
            next_q = batch["rewards"] + (1 - batch["terminated"]) * config.gamma * min_qf_next.view(
                -1
            )
        qf_loss = F.mse_loss(qf1(batch["obs"], batch["actions"]).view(-1), next_q) + F.mse_loss(
            qf2(batch["obs"], batch["actions"]).view(-1), next_q
        )
        q_optimizer.zero_grad()
        qf_loss.backward()
        q_optimizer.step()
        if step % config.policy_frequency == 0:
            for _ in range(config.policy_frequency):
                pi, log_pi, _ = actor.get_action(batch["obs"])
                actor_loss = (
                    (alpha * log_pi) - torch.min(qf1(batch["obs"], pi), qf2(batch["obs"], pi))
                ).mean()
                actor_optimizer.zero_grad()
                actor_loss.backward()
                actor_optimizer.step()
                with torch.no_grad():
                    _, log_pi, _ = actor.get_action(batch["obs"])
                alpha_loss = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
                a_optimizer.zero_grad()
                alpha_loss.backward()
                a_optimizer.step()
                alpha = log_alpha.exp().item()
        with torch.no_grad():
            for net, target in ((qf1, qf1_target), (qf2, qf2_target)):
                for param, target_param in zip(net.parameters(), target.parameters()):
                    target_param.data.copy_(
                        config.tau * param.data + (1 - config.tau) * target_param.data
                    )

        torch.manual_seed(200 + step)  # the fast path, as sac.train calls it
        fast_loss = sac.update_critics(
            fast_actor, critics, critics_target, fast_q_optimizer, batch, fast_alpha, config.gamma
        )
        torch.testing.assert_close(fast_loss, qf_loss.detach(), rtol=1e-4, atol=1e-5)
        if step % config.policy_frequency == 0:
            for _ in range(config.policy_frequency):
                sac.update_actor(fast_actor, critics, fast_actor_optimizer, batch, fast_alpha)
                fast_alpha = sac.update_alpha(
                    fast_actor, fast_log_alpha, fast_a_optimizer, batch["obs"], target_entropy
                )
        polyak_update([(critics, critics_target)], config.tau)

    assert_close(actor.state_dict(), fast_actor.state_dict())
    torch.testing.assert_close(fast_log_alpha.detach(), log_alpha.detach(), rtol=1e-4, atol=1e-6)
    for i, (net, target) in enumerate(((qf1, qf1_target), (qf2, qf2_target))):
        assert_close(net.state_dict(), critics.member_state_dict(i))
        assert_close(target.state_dict(), critics_target.member_state_dict(i))


def test_numpy_actions_are_the_torch_actions_and_follow_the_weights():
    torch.manual_seed(3)
    low, high = np.array([-1.0, -2.0, 0.0], np.float32), np.array([1.0, 2.0, 1.0], np.float32)
    obs = np.random.default_rng(0).normal(size=(20, OBS))  # float64, as MuJoCo envs return them
    td3_actor, sac_actor = td3.Actor(OBS, ACT, low, high), sac.Actor(OBS, ACT, low, high)
    td3_numpy = td3_actor.numpy_forward()
    sac_deterministic, sac_sample = sac_actor.numpy_forward()
    for actor in (td3_actor, sac_actor):  # a training step and a checkpoint load, both in place
        optimizer = adam(actor.parameters(), 1e-2)
        out = actor(torch.as_tensor(obs, dtype=torch.float32))
        (out if isinstance(out, torch.Tensor) else out[0]).sum().backward()
        optimizer.step()
        fresh = type(actor)(OBS, ACT, low, high)
        actor.load_state_dict({**actor.state_dict(), "fc2.bias": fresh.fc2.bias.detach()})
    with torch.no_grad():
        x = torch.as_tensor(obs, dtype=torch.float32)
        np.testing.assert_allclose(
            np.stack([td3_numpy(o) for o in obs]), td3_actor(x).numpy(), rtol=1e-5, atol=1e-6
        )
        np.testing.assert_allclose(
            np.stack([sac_deterministic(o) for o in obs]),
            sac_actor.get_action(x)[2].numpy(),
            rtol=1e-5,
            atol=1e-6,
        )
        for o in obs[:5]:  # the same draw from torch's generator, so the same sample
            torch.manual_seed(7)
            expected = sac_actor.get_action(torch.as_tensor(o, dtype=torch.float32)[None])[0][
                0
            ].numpy()
            torch.manual_seed(7)
            np.testing.assert_allclose(sac_sample(o), expected, rtol=1e-5, atol=1e-6)
    assert td3_numpy(obs[0]).dtype == np.float32


def test_ppo_numpy_rollout_step_is_get_action_and_value():
    from snapshotrl.algos import ppo

    torch.manual_seed(4)
    for act_dim in (3, 17):  # torch draws fewer than 16 normals on another code path
        agent = ppo.Agent(OBS, act_dim)
        with torch.no_grad():
            agent.actor_logstd.fill_(-0.3)
        act, value, mean = agent.numpy_forward()
        for obs in np.random.default_rng(act_dim).normal(size=(5, OBS)).astype(np.float32):
            torch.manual_seed(9)
            with torch.no_grad():
                action, logprob, _, v = agent.get_action_and_value(torch.as_tensor(obs)[None])
            torch.manual_seed(9)
            np_action, np_logprob, np_value = act(obs)
            np.testing.assert_allclose(np_action, action[0].numpy(), rtol=1e-5, atol=1e-6)
            assert np_logprob == pytest.approx(float(logprob[0]), rel=1e-5, abs=1e-5)
            assert np_value == pytest.approx(float(v[0, 0]), rel=1e-5, abs=1e-5)
            assert value(obs) == np_value
            with torch.no_grad():
                np.testing.assert_allclose(
                    mean(obs),
                    agent.actor_mean(torch.as_tensor(obs)[None])[0].numpy(),
                    rtol=1e-5,
                    atol=1e-6,
                )


def test_ppo_advantages_match_cleanrl():
    from snapshotrl.algos import ppo

    rng = np.random.default_rng(5)
    n, gamma, lam = 50, 0.99, 0.95
    rewards, values = rng.normal(size=n).astype(np.float32), rng.normal(size=n).astype(np.float32)
    dones = (rng.random(n) < 0.1).astype(np.float32)
    next_value, next_done = 0.7, 0.0
    advantages, returns = ppo.advantages_and_returns(
        rewards, values, dones, next_value, next_done, gamma, lam
    )
    # CleanRL's loop, on torch tensors
    r, v, d = torch.from_numpy(rewards), torch.from_numpy(values), torch.from_numpy(dones)
    expected = torch.zeros(n)
    lastgaelam = 0
    for t in reversed(range(n)):
        if t == n - 1:
            nextnonterminal, nextvalues = 1.0 - next_done, torch.tensor([next_value])
        else:
            nextnonterminal, nextvalues = 1.0 - d[t + 1], v[t + 1]
        delta = r[t] + gamma * nextvalues * nextnonterminal - v[t]
        expected[t] = lastgaelam = delta + gamma * lam * nextnonterminal * lastgaelam
    np.testing.assert_allclose(advantages, expected.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(returns, (expected + v).numpy(), rtol=1e-5, atol=1e-5)


def test_ppo_update_matches_cleanrl():
    from snapshotrl.algos import ppo

    config = ppo.PPOConfig(num_steps=256, num_minibatches=4, update_epochs=3)
    torch.manual_seed(6)
    agent = ppo.Agent(OBS, ACT)
    reference = copy.deepcopy(agent)
    g = torch.Generator().manual_seed(0)
    rollout = {
        "obs": torch.randn(256, OBS, generator=g),
        "actions": torch.randn(256, ACT, generator=g),
        "logprobs": torch.randn(256, generator=g) - 3,
        "values": torch.randn(256, generator=g),
        "advantages": torch.randn(256, generator=g),
        "returns": torch.randn(256, generator=g),
    }
    stats = ppo.update(
        agent,
        adam(agent.parameters(), 3e-4, eps=1e-5),
        rollout,
        config,
        torch.Generator().manual_seed(1),
    )

    optimizer = torch.optim.Adam(
        reference.parameters(), lr=3e-4, eps=1e-5
    )  # CleanRL's loop, verbatim
    generator = torch.Generator().manual_seed(1)
    for _ in range(config.update_epochs):
        order = torch.randperm(256, generator=generator)
        for begin in range(0, 256, 64):
            mb = order[begin : begin + 64]
            _, newlogprob, entropy, newvalue = reference.get_action_and_value(
                rollout["obs"][mb], rollout["actions"][mb]
            )
            logratio = newlogprob - rollout["logprobs"][mb]
            ratio = logratio.exp()
            mb_adv = rollout["advantages"][mb]
            mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
            pg_loss = torch.max(-mb_adv * ratio, -mb_adv * torch.clamp(ratio, 0.8, 1.2)).mean()
            newvalue = newvalue.view(-1)
            v_clipped = rollout["values"][mb] + torch.clamp(
                newvalue - rollout["values"][mb], -0.2, 0.2
            )
            v_loss = (
                0.5
                * torch.max(
                    (newvalue - rollout["returns"][mb]) ** 2,
                    (v_clipped - rollout["returns"][mb]) ** 2,
                ).mean()
            )
            loss = pg_loss - 0.0 * entropy.mean() + v_loss * 0.5
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(reference.parameters(), 0.5)
            optimizer.step()
    assert_close(reference.state_dict(), agent.state_dict())
    torch.testing.assert_close(stats["value_loss"], v_loss.detach(), rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize(
    "settings",
    [
        {},  # the paper's PPO table
        {"ent_coef": 0.01, "clip_vloss": False, "norm_adv": False, "max_grad_norm": 100.0},
        {"target_kl": 0.02, "update_epochs": 4},  # stops early: the same epoch on both
    ],
)
def test_ppo_numpy_update_is_the_torch_update(settings):
    """The CPU's numpy update and the torch one: same weights, same rollouts, same minibatch
    draws; after three rollouts every parameter, Adam moment and statistic agrees."""
    from snapshotrl.algos import ppo
    from snapshotrl.algos.ppo_numpy import numpy_update

    n = 256
    config = ppo.PPOConfig(**{"num_steps": n, "num_minibatches": 4, "update_epochs": 3, **settings})
    torch.manual_seed(6)
    reference = ppo.Agent(OBS, ACT)
    fast = copy.deepcopy(reference)
    optimizers = [adam(net.parameters(), 3e-4, eps=1e-5) for net in (reference, fast)]
    g = torch.Generator().manual_seed(0)
    for rollout_index in range(3):
        rollout = {
            "obs": torch.randn(n, OBS, generator=g),
            "actions": torch.randn(n, ACT, generator=g),
            "logprobs": torch.randn(n, generator=g) - 3,
            "values": torch.randn(n, generator=g),
            "advantages": torch.randn(n, generator=g),
            "returns": torch.randn(n, generator=g),
        }
        torch_generator, numpy_generator = (
            torch.Generator().manual_seed(rollout_index) for _ in range(2)
        )
        expected = ppo.update(reference, optimizers[0], rollout, config, torch_generator)
        got = numpy_update(
            fast, optimizers[1], {k: v.numpy() for k, v in rollout.items()}, config, numpy_generator
        )
        assert got.keys() == expected.keys()
        for name, value in expected.items():
            assert got[name] == pytest.approx(float(value), rel=1e-4, abs=1e-5), name
        # both drew the same minibatches: their generators are in the same state
        assert torch.equal(torch_generator.get_state(), numpy_generator.get_state())
    assert_close(reference.state_dict(), fast.state_dict())
    states = [opt.state_dict()["state"] for opt in optimizers]
    assert states[0].keys() == states[1].keys()
    for key in states[0]:
        assert float(states[1][key]["step"]) == float(states[0][key]["step"])
        for moment in ("exp_avg", "exp_avg_sq"):
            torch.testing.assert_close(
                states[1][key][moment], states[0][key][moment], rtol=1e-4, atol=1e-7
            )
