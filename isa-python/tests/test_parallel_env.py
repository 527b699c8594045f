"""The tasks as PettingZoo ParallelEnvs: PettingZoo's own API and seed tests, spaces, masks,
state, and the step sequence of `isa replay` for the same actions."""

import json

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import isa
from conftest import run


@pytest.mark.parametrize("task", isa.TASKS)
def test_pettingzoo_api(task):
    parallel_api_test(isa.parallel_env(task, seed=0), num_cycles=200)


@pytest.mark.parametrize("task", isa.TASKS)
def test_pettingzoo_seed(task):
    parallel_seed_test(lambda: isa.parallel_env(task), num_cycles=100)


@pytest.mark.parametrize("task", isa.TASKS)
def test_spaces_masks_and_state(task):
    info = isa.task_info(task)
    env = isa.parallel_env(task, seed=1)
    obs, infos = env.reset(seed=3)
    assert env.possible_agents == [f"agent_{i}" for i in range(info["n_agents"])]
    assert env.agents == env.possible_agents
    for agent in env.agents:
        assert env.observation_space(agent).shape == (info["obs_dim"],)
        assert env.action_space(agent).n == info["n_actions"]
        assert obs[agent].dtype == np.float32 and obs[agent] in env.observation_space(agent)
        mask = infos[agent]["action_mask"]
        assert mask.dtype == np.int8 and mask.shape == (info["n_actions"],) and mask.any()
        # Sampling with the mask only ever gives available actions.
        for _ in range(20):
            assert mask[env.action_space(agent).sample(mask=mask)] == 1
    assert env.state_space.shape == (info["state_dim"],)
    assert env.state() in env.state_space


def test_n_agents_and_render():
    env = isa.parallel_env("navigation", n_agents=4, render_mode="ansi")
    env.reset(seed=0)
    assert len(env.agents) == 4 and env.state().shape == (16,)
    text = env.render()
    assert text.startswith("navigation step 0/") and "agent_3 available" in text
    assert isa.parallel_env("navigation").render() is None


@pytest.mark.parametrize("task", isa.TASKS)
def test_steps_equal_isa_replay(task, isa_bin):
    """Random joint actions (available or not, over two episodes where the limit allows)
    through the ParallelEnv and through `isa replay`: the same states, observations,
    masks, rewards and ends, bit for bit."""
    info = isa.task_info(task)
    n, n_actions = info["n_agents"], info["n_actions"]
    steps = min(2 * info["episode_limit"] + 5, 160)
    rng = np.random.default_rng(7)
    # Mostly available actions (so skirmish units fight), some arbitrary ones.
    env = isa.parallel_env(task)
    obs, infos = env.reset(seed=0)
    lines, mine, episode = [], [], 0
    for _ in range(steps):
        if not env.agents:
            # `isa replay` resets its episode k with seed k (its default --seed 0).
            episode += 1
            obs, infos = env.reset(seed=episode)
        joint = []
        for a in env.agents:
            mask = infos[a]["action_mask"]
            if rng.random() < 0.8:
                joint.append(int(rng.choice(np.flatnonzero(mask))))
            else:
                joint.append(int(rng.integers(n_actions)))
        lines.append(json.dumps(joint))
        obs, rew, term, trunc, infos = env.step(dict(zip(env.agents, joint)))
        mine.append((obs, rew, term, trunc, infos, env.state()))
    out = run([isa_bin, "replay", "--task", task], stdin="\n".join(lines) + "\n")
    records = [json.loads(line) for line in out.splitlines()]
    assert len(records) == steps
    ends = 0
    for rec, (obs, rew, term, trunc, infos, state) in zip(records, mine):
        agents = [f"agent_{i}" for i in range(n)]
        np.testing.assert_array_equal(np.float32(rec["state"]), state)
        for i, a in enumerate(agents):
            np.testing.assert_array_equal(np.float32(rec["obs"][i]), obs[a])
            np.testing.assert_array_equal(np.int8(rec["avail"][i]), infos[a]["action_mask"])
            assert np.float32(rec["reward"]) == np.float32(rew[a])
            assert rec["done"] == (term[a] or trunc[a])
            assert rec["success"] == infos[a]["success"]
        ends += rec["done"]
    if steps > info["episode_limit"]:
        assert ends >= 1, "the sequence should cross an episode end"
