"""Every registered agent's contract (a tiny run, restore equals uninterrupted, seed independence,
clear errors), and the value-based agents' equations against targets computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import ebo_bench  # noqa: F401  (registers the ids)
from ebo_bench import cli
from ebo_bench.agents import AGENTS, make_agent
from ebo_bench.results import ResultsStore
from envs.core import TaskVectorEnv
from envs.registry import task_path

PPO_TINY = {"num_envs": 8, "num_steps": 16, "num_minibatches": 2, "total_timesteps": 8 * 16 * 2}
VALUE_TINY = {"total_timesteps": 128, "iteration_steps": 64, "learning_starts": 16, "batch_size": 8,
              "replay_capacity": 64, "eval_episodes": 1, "hidden_size": 16, "num_envs": 2}
# Settings an agent needs beside VALUE_TINY's small replay (bdqn's refit set must fit in it).
# smc-dqn: a stage of 8 updates with 4 reweights, tempered enough that a tiny run resamples.
AGENT_TINY = {"bdqn": {"refit_size": 48, "target_period": 4, "refit_every_syncs": 2},
              "smc-dqn": {"ensemble_size": 3, "target_period": 8, "reweight_every": 2, "tempering": 1.0,
                          "mask_prob": 0.5}}


def tiny(name: str) -> dict:
    return dict(PPO_TINY) if "ppo" in name else {**VALUE_TINY, **AGENT_TINY.get(name, {})}


def env_factory(task: str = "CartPole-v1", gymnax_compat: str = "0.0.x", **params):
    return lambda n: TaskVectorEnv(task_path(task), num_envs=n, gymnax_compat=gymnax_compat, **params)


def run(agent, updates: int) -> list[dict]:
    rows = []
    for _ in range(updates):
        metrics = agent.run_iteration()
        metrics.update(agent.finish_iteration())
        rows.append(metrics)
    return rows


# ---- the contract, for every registered agent -----------------------------------------------


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_tiny_run_reports_the_paper_metric_per_seed(name):
    agent = make_agent(name, env_factory(), [0, 1], tiny(name))
    rows = run(agent, agent.num_updates)
    assert agent.num_updates == 2 and agent.update_index == 2
    for row in rows:
        assert row["paper_metric"].shape == (2,) and np.isfinite(row["paper_metric"]).all()


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_restore_continues_exactly_as_uninterrupted(name):
    straight = make_agent(name, env_factory(), [3], tiny(name))
    expected = run(straight, 2)[1]
    first = make_agent(name, env_factory(), [3], tiny(name))
    run(first, 1)
    blob = first.save()
    resumed = make_agent(name, env_factory(), [3], tiny(name))
    resumed.restore(blob)
    got = run(resumed, 1)[0]
    assert set(got) == set(expected)
    for key in expected:
        np.testing.assert_array_equal(got[key], expected[key], err_msg=key)


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_a_seed_trains_the_same_alone_or_among_others(name):
    together = run(make_agent(name, env_factory(), [0, 1], tiny(name)), 2)
    alone = run(make_agent(name, env_factory(), [1], tiny(name)), 2)
    for row_together, row_alone in zip(together, alone, strict=True):
        for key in ("paper_metric", "episodes_finished"):
            np.testing.assert_allclose(row_together[key][1], row_alone[key][0], rtol=1e-5, err_msg=key)


@pytest.mark.parametrize("name", sorted(AGENTS))
def test_an_unknown_setting_lists_the_valid_ones(name):
    with pytest.raises(ValueError, match=r"unknown .*setting.*\['no_such_setting'\].*valid .*settings are"):
        make_agent(name, env_factory(), [0], {**tiny(name), "no_such_setting": 1})


VALUE_AGENTS = ("dqn", "double-dqn", "bootdqn")


@pytest.mark.parametrize("setting, message", [
    ({"ensemble_size": 0}, "ensemble_size must be a positive integer, got 0"),
    ({"mask_prob": 0.0}, r"mask_prob must be in \(0, 1\], got 0.0"),
    ({"mask_prob": 1.5}, r"mask_prob must be in \(0, 1\], got 1.5"),
    ({"prior_scale": -1.0}, "prior_scale must be a finite number >= 0, got -1.0"),
    ({"replay_capacity": 4}, "replay_capacity=4 is smaller than batch_size=8"),
    ({"target_selection": "best"}, r"target_selection='best' is not one of \['same', 'online', 'independent'\]"),
    ({"gamma": 1.5}, r"gamma must be in \[0, 1\], got 1.5"),
    ({"learning_rate": "fast"}, "learning_rate='fast' must be a number"),
    ({"thompson": True, "ensemble_size": 1}, "thompson=True needs ensemble_size >= 2"),
])
def test_bad_value_settings_name_the_value(setting, message):
    with pytest.raises(ValueError, match=message):
        make_agent("bootdqn", env_factory(), [0], {**VALUE_TINY, **setting})


def test_cli_trains_a_value_agent_with_set_and_resume_refuses_a_finished_job(tmp_path, capsys):
    db = tmp_path / "v.db"
    args = ["train", "--algo", "bootdqn", "--env", "DeepSea-bsuite", "--gymnax", "1.0.1", "--env-set", "size=6",
            "--seeds", "2", "--total-steps", "128", "--db", str(db), "--no-progress",
            *[f"--set={k}={v}" for k, v in VALUE_TINY.items() if k != "total_timesteps"], "--set", "ensemble_size=3"]
    assert cli.main(args) == 0
    with ResultsStore(db) as store:
        job = store.jobs()[0]
        assert job["config"]["env_kwargs"]["size"] == 6 and job["config"]["agent"]["ensemble_size"] == 3
        curve = store.curve(store.run_ids(job["job_id"])[0])
        assert len(curve) == 2 and all(np.isfinite(row["paper_metric"]) for row in curve)
    bad = ["train", "--algo", "dqn", "--set", "batch_size=0", "--db", str(tmp_path / "never.db"), "--no-progress"]
    assert cli.main(bad) == 2
    assert "batch_size must be a positive integer, got 0" in capsys.readouterr().err
    assert not (tmp_path / "never.db").exists()


# ---- the value agents' own equations ------------------------------------------------------------


def loaded_agent(name: str, **settings):
    agent = make_agent(name, env_factory(), [0, 1], {**VALUE_TINY, **settings})
    run(agent, 1)  # fills the replay and trains a little, so that online and target differ
    with torch.no_grad():
        for p in agent.target.net.layers():
            p.add_(0.05 * torch.randn_like(p))
    batch = agent.replay.sample(np.random.default_rng(0).random((2, 8)), 1, agent.config.gamma, False,
                                torch.device("cpu"))
    return agent, batch


def test_dqn_target_by_hand():
    agent, batch = loaded_agent("dqn")
    with torch.no_grad():
        q_next = agent.target.net(batch["next_obs"])[:, 0]  # [S, B, A]
        want = batch["reward"] + batch["discount"] * q_next.max(-1).values
    torch.testing.assert_close(agent.td_targets(batch)[:, 0], want)


def test_double_dqn_target_by_hand():
    agent, batch = loaded_agent("double-dqn")
    with torch.no_grad():
        a_star = agent.online.net(batch["next_obs"])[:, 0].argmax(-1, keepdim=True)
        q_next = agent.target.net(batch["next_obs"])[:, 0].gather(-1, a_star)[..., 0]
        want = batch["reward"] + batch["discount"] * q_next
    torch.testing.assert_close(agent.td_targets(batch)[:, 0], want)
    plain = loaded_agent("dqn")[0]
    assert plain.config.target_selection == "same" and agent.config.target_selection == "online"


def test_bootdqn_paired_targets_with_priors_noise_and_masks_by_hand():
    agent, batch = loaded_agent("bootdqn", ensemble_size=3, prior_scale=2.0, reward_noise=0.5, mask_prob=0.5)
    assert {"mask", "noise"} <= set(batch)
    with torch.no_grad():
        q_next = agent.target.net(batch["next_obs"]) + 2.0 * agent.online.prior(batch["next_obs"])  # [S, K, B, A]
        noisy_reward = batch["reward"][:, None] + 0.5 * batch["noise"].permute(0, 2, 1)
        want = noisy_reward + batch["discount"][:, None] * q_next.max(-1).values
    y = agent.td_targets(batch)
    torch.testing.assert_close(y, want)
    # Loss: per member, the mean over the batch of m_k (Q_k(s, a) - y_k)^2, summed over members.
    loss, _ = agent.loss(batch)
    with torch.no_grad():
        q = agent.online.net(batch["obs"]) + 2.0 * agent.online.prior(batch["obs"])
        q_sa = q.gather(-1, batch["action"][:, None, :, None].expand(2, 3, 8, 1))[..., 0]
        want_loss = (batch["mask"].permute(0, 2, 1) * (q_sa - y).square()).mean(2).sum(1)
    torch.testing.assert_close(loss.detach(), want_loss)


def test_bootdqn_masks_and_noise_are_drawn_once_at_insertion():
    agent = make_agent("bootdqn", env_factory(), [0], {**VALUE_TINY, "ensemble_size": 4, "mask_prob": 0.5,
                                                        "reward_noise": 1.0})
    run(agent, 1)
    stored = {k: agent.replay.arrays[k].copy() for k in ("mask", "noise")}
    u = np.random.default_rng(1).random((1, 8))
    first = agent.replay.sample(u, 1, 0.99, False, torch.device("cpu"))
    again = agent.replay.sample(u, 1, 0.99, False, torch.device("cpu"))
    assert torch.equal(first["mask"], again["mask"]) and torch.equal(first["noise"], again["noise"])
    mask = stored["mask"][:, : agent.replay.count]
    assert set(np.unique(mask)) == {0.0, 1.0} and abs(mask.mean() - 0.5) < 0.1
    assert abs(stored["noise"][:, : agent.replay.count].std() - 1.0) < 0.15


def test_thompson_member_changes_only_when_that_envs_episode_ends():
    agent = make_agent("bootdqn", env_factory(), [0, 1], {**VALUE_TINY, "ensemble_size": 5, "num_envs": 4})
    actives, dones = [], []
    real_step, real_act = agent.env.step, agent.act

    def act(q, epsilon, draws):
        actives.append(agent.policy.active.copy())
        return real_act(q, epsilon, draws)

    def step(actions):
        out = real_step(actions)
        dones.append((out[2] | out[3]).reshape(2, 4))
        return out

    agent.act, agent.env.step = act, step
    run(agent, 2)
    changed = np.array([a != b for a, b in zip(actives[1:], actives[:-1], strict=True)])
    ended = np.array(dones[:-1])
    assert ended.any() and changed.any()
    assert not (changed & ~ended).any()  # a member changes only where that env's episode ended
    assert len({int(m) for a in actives for m in a.ravel()}) > 1


def test_greedy_evaluation_runs_whole_episodes_on_its_own_stream():
    agent = make_agent("dqn", env_factory("DeepSea-bsuite", "1.0.1", size=5), [0, 1], VALUE_TINY)
    run(agent, 1)
    returns = agent.evaluate(3, iteration=7)
    assert returns.shape == (2,)
    # DeepSea returns: +1 minus move costs at the treasure, else small negative costs only.
    assert np.all((returns > -0.011) & (returns <= 1.0))
    np.testing.assert_array_equal(agent.evaluate(3, iteration=7), returns)  # the same episodes again


def test_an_iteration_before_learning_starts_records_no_loss_and_is_not_divergence(tmp_path):
    from ebo_bench.runner import train

    settings = {**VALUE_TINY, "learning_starts": 100, "total_timesteps": 192}  # past the first 64-step iteration
    with ResultsStore(tmp_path / "db") as store:
        result = train("dqn", "CartPole-v1", [0], store, overrides=settings, progress=False)
        assert result.status == "finished"
        curve = store.curve(result.run_ids[0])
    assert curve[0]["td_loss"] is None and curve[0]["gradient_updates"] == 0
    assert curve[2]["td_loss"] is not None and curve[2]["gradient_updates"] > 0
