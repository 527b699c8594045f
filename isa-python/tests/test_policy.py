"""isa.Policy: an exported policy decides in Python as firmware-sim's nodes decide (the same
greedy actions on the same observations, masks and goals), recorded by `firmware-sim trace`."""

import os
import pathlib
import struct
import subprocess

import numpy as np
import pytest

import isa
from conftest import ROOT, run


def read_trace(path):
    """`firmware-sim trace`'s records: (first, goal, obs, mask bits, action)."""
    data = pathlib.Path(path).read_bytes()
    assert data[:8] == b"ISATRACE"
    _version, agent, o, g, count = struct.unpack_from("<HHHHI", data, 8)
    at, records = 20, []
    for _ in range(count):
        first = data[at] == 1
        at += 1
        vals = np.frombuffer(data, "<f4", g + o, at)
        at += 4 * (g + o)
        avail, action = struct.unpack_from("<IB", data, at)
        at += 5
        records.append((first, vals[:g], vals[g:], avail, action))
    assert at == len(data)
    return agent, records


@pytest.fixture(scope="session")
def explore_policy(isa_bin, tmp_path_factory):
    """`ISA_POLICY` (ci.sh passes its smoke run's export), else a short run exported here."""
    if "ISA_POLICY" in os.environ:
        return pathlib.Path(os.environ["ISA_POLICY"]), os.environ.get("ISA_POLICY_TASK", "shooting")
    out = tmp_path_factory.mktemp("train")
    env = dict(os.environ, RAYON_NUM_THREADS="1")
    done = subprocess.run(
        [isa_bin, "train", "--task", "shooting", "--steps", "12000", "--out", out / "run",
         "--no-progress"], env=env, capture_output=True, text=True, cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    run([isa_bin, "export", "--run", out / "run", "--policy", "explore", "--out", out / "p.isa"])
    return out / "p.isa", "shooting"


# A goal-conditioned navigation policy committed as firmware-sim's test fixture, in f32 and
# int8 (format version 3).
FIXTURES = ROOT / "firmware-sim" / "tests" / "fixtures"
GOAL_POLICIES = {
    "goal": (FIXTURES / "navigation-goal.isa", "navigation"),
    "goal-int8": (FIXTURES / "navigation-goal-int8.isa", "navigation"),
}


@pytest.fixture(params=["explore", "goal", "goal-int8"])
def policy_file(request):
    if request.param in GOAL_POLICIES:
        return GOAL_POLICIES[request.param]
    return request.getfixturevalue("explore_policy")


def test_same_decisions_as_firmware_sim(policy_file, firmware_sim_bin, tmp_path):
    path, task = policy_file
    policy = isa.Policy.load(path)
    assert policy.task == task and policy.kind in ("exploration", "goal")
    assert policy.precision == ("int8" if "int8" in path.name else "f32")
    n = policy.n_agents
    traces = []
    for i in range(n):
        out = tmp_path / f"agent{i}.trace"
        run([firmware_sim_bin, "trace", "--policy", path, "--task", task,
             "--episodes", "3", "--agent", i, "--out", out])
        agent, records = read_trace(out)
        assert agent == i
        traces.append(records)
    steps = len(traces[0])
    assert steps > 0 and all(len(t) == steps for t in traces)
    for k in range(steps):
        recs = [t[k] for t in traces]
        if recs[0][0]:
            policy.reset()
        obs = np.stack([r[2] for r in recs])
        goal = np.stack([r[1] for r in recs]) if policy.kind == "goal" else None
        mask = np.array(
            [[(r[3] >> a) & 1 for a in range(policy.n_actions)] for r in recs], np.int8
        )
        got = policy.act(obs, goal, mask)
        assert got.tolist() == [r[4] for r in recs], f"step {k}"


def test_checks_shapes_and_corruption(policy_file, tmp_path):
    path, _ = policy_file
    policy = isa.Policy.load(path)
    n, o, a = policy.n_agents, policy.obs_dim, policy.n_actions
    goal = None
    if policy.kind == "goal":
        goal = policy.individual_goals(policy.goal(0))
        assert goal.shape == (n, policy.goal_len)
        with pytest.raises(isa.IsaError, match="goal-conditioned policy needs goal"):
            policy.act(np.zeros((n, o), np.float32))
        with pytest.raises(isa.IsaError, match="goal has shape"):
            policy.act(np.zeros((n, o), np.float32), goal[:, :-1].copy())
        with pytest.raises(isa.IsaError, match="goal index has length"):
            policy.goal(policy.n_goals)
    with pytest.raises(isa.IsaError, match=rf"obs has shape \({n}, {o + 1}\), expected"):
        policy.act(np.zeros((n, o + 1), np.float32), goal)
    with pytest.raises(isa.IsaError, match="mask has shape"):
        policy.act(np.zeros((n, o), np.float32), goal, np.ones((n, a + 1), np.int8))
    with pytest.raises(isa.IsaError, match="agent 0 has no available action"):
        policy.act(np.zeros((n, o), np.float32), goal, np.zeros((n, a), np.int8))
    if policy.precision == "int8":
        with pytest.raises(isa.IsaError, match="greedily only"):
            policy.act(np.zeros((n, o), np.float32), goal, greedy=False)
    else:
        acts = policy.act(np.zeros((n, o), np.float32), goal, greedy=False)
        assert acts.shape == (n,) and ((0 <= acts) & (acts < a)).all()
    data = bytearray(path.read_bytes())
    data[40] ^= 0xFF
    bad = tmp_path / "bad.isa"
    bad.write_bytes(bytes(data))
    with pytest.raises(isa.IsaError, match="checksum"):
        isa.Policy.load(bad)
