"""Errors reach Python as exceptions with the core's message, never as a crash."""

import numpy as np
import pytest

import isa


def test_unknown_task_and_agent_counts():
    with pytest.raises(isa.IsaError, match=r'unknown task "nav"; the tasks are navigation'):
        isa.parallel_env("nav")
    with pytest.raises(isa.IsaError, match="the scenario 8m has 8 agents, not 3"):
        isa.VecEnv("8m", 2, n_agents=3)
    with pytest.raises(isa.IsaError, match="n_agents=40"):
        isa.parallel_env("shooting", n_agents=40)
    assert issubclass(isa.IsaError, ValueError)


def test_bad_steps():
    env = isa.parallel_env("navigation")
    with pytest.raises(isa.IsaError, match="reset the environment first"):
        env.step({})
    env.reset(seed=0)
    with pytest.raises(isa.IsaError, match="no action for agent_1"):
        env.step({"agent_0": 0})
    with pytest.raises(isa.IsaError, match="agent 0 got action 7, but the task has actions 0..5"):
        env.step({a: 7 for a in env.agents})
    with pytest.raises(isa.IsaError, match="render_mode='human'"):
        isa.parallel_env("navigation", render_mode="human")


def test_bad_policy_files(tmp_path):
    missing = tmp_path / "none.isa"
    with pytest.raises(isa.IsaError, match="none.isa: No such file"):
        isa.Policy.load(missing)
    junk = tmp_path / "junk.isa"
    junk.write_bytes(b"not a policy at all, just some bytes to read")
    with pytest.raises(isa.IsaError, match="not a policy file"):
        isa.Policy.load(junk)
    with pytest.raises(isa.IsaError, match="truncated|length"):
        isa.Policy.from_bytes(b"ISAPOLCY")


def test_bad_scope_input():
    s = np.zeros((10, 3), np.float32)
    with pytest.raises(isa.IsaError, match="2-D"):
        isa.influence_scope(s[0], s[0], np.zeros((10, 2), int))
    with pytest.raises(TypeError, match="integers"):
        isa.influence_scope(s, s, np.zeros((10, 2)))
    with pytest.raises(isa.IsaError, match="next_states has shape"):
        isa.influence_scope(s, s[:5], np.zeros((10, 2), int))
    with pytest.raises(isa.IsaError, match=r"actions\[3\] = 9 is out of range 0..4"):
        a = np.zeros((10, 2), int)
        a[3, 0] = 9
        isa.influence_scope(s, s, a, n_actions=4)
    with pytest.raises(isa.IsaError, match="scoring=\"nmi\""):
        isa.influence_scope(s, s, np.zeros((10, 2), int), scoring="nmi")
    with pytest.raises(isa.IsaError, match="w_bin|width"):
        isa.influence_scope(s, s + 1, np.ones((10, 2), int), w_bin=0.0)
    with pytest.raises(isa.IsaError, match="distinct contexts"):
        a = np.random.default_rng(0).integers(0, 30, (600, 4))
        isa.influence_scope(np.zeros((600, 3)), np.ones((600, 3)), a)
