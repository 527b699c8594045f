"""influence_scope: on the built-in tasks, `isa scope`'s numbers from the same data; on
worked examples, the scores the definition gives."""

import json

import numpy as np
import pytest

import isa
from conftest import run


def collect_agent(env, agent, transitions, episodes_per_draw, rng):
    """`isa scope`'s data protocol (isa-algorithm.md section 1), written again here: agent
    `agent` acts uniformly at random, every other agent holds one action drawn at the first
    state of a batch of `episodes_per_draw` episodes (its first available action when that
    one is not available); a step where `agent` has a single available action is stepped
    but scores nothing (action -1). Same generator, same draws in the same order."""
    n = env.n_agents
    contexts = {}
    rows = {"s": [], "s2": [], "a": [], "c": [], "d": []}
    count = 0
    while count < transitions:
        env.reset(rng.next_u64())
        masks = env.action_masks()
        fixed = [0 if j == agent else rng.sample(masks[j]) for j in range(n)]
        context = contexts.setdefault(tuple(fixed), len(contexts))
        for e in range(episodes_per_draw):
            if e > 0:
                env.reset(rng.next_u64())
            while not env.is_done():
                state, masks = env.state(), env.action_masks()
                joint = []
                for j in range(n):
                    if j == agent:
                        joint.append(rng.sample(masks[j]))
                    elif masks[j][fixed[j]]:
                        joint.append(fixed[j])
                    else:
                        avail = np.flatnonzero(masks[j])
                        joint.append(int(avail[0]) if avail.size else 0)
                forced = masks[agent].sum() == 1
                env.step(joint)
                rows["s"].append(state)
                rows["s2"].append(env.state())
                rows["a"].append(-1 if forced else joint[agent])
                rows["c"].append(context)
                rows["d"].append(env.is_done())
                count += 1
    return {k: np.array(v) for k, v in rows.items()}


CASES = [
    # task, transitions, scoring
    ("navigation", None, "conditioned"),
    ("shooting", 600, "conditioned"),
    ("unlock", 600, "pooled"),
    ("3m", 600, "conditioned"),
    ("2s_vs_1sc", 400, "mi"),
    ("8m", 150, "conditioned"),
]


@pytest.mark.parametrize("task,transitions,scoring", CASES)
def test_same_numbers_as_isa_scope(task, transitions, scoring, isa_bin, tmp_path):
    out = tmp_path / "scope.json"
    args = [isa_bin, "scope", "--task", task, "--seed", "3", "--scoring", scoring,
            "--json", out]
    if transitions is not None:
        args += ["--transitions", transitions]
    run(args)
    report = json.loads(out.read_text())
    cfg = report["config"]
    env = isa.Env(task)
    data = [
        collect_agent(env, i, cfg["transitions"], cfg["episodes_per_draw"],
                      isa.Rng(cfg["seed"], i))
        for i in range(env.n_agents)
    ]
    assert [len(d["a"]) for d in data] == report["transitions"]
    got = isa.influence_scope(
        [d["s"] for d in data],
        [d["s2"] for d in data],
        [d["a"] for d in data],
        delta=cfg["delta"],
        w_bin=cfg["w_bin"],
        window=cfg["windows"],
        scoring=scoring,
        contexts=[d["c"] for d in data],
        dones=[d["d"] for d in data],
        n_actions=report["n_actions"],
    )
    for key in ("scores_conditioned", "scores_pooled", "scores_mi"):
        np.testing.assert_array_equal(got[key], np.float32(report[key]), err_msg=key)
    for key in ("d_action", "d_i", "d_c", "d_special", "dummy_agents", "transitions"):
        assert got[key] == report[key], key
    # Without explicit dones, the episodes are found from s' == next s: the same here.
    again = isa.influence_scope(
        [d["s"] for d in data], [d["s2"] for d in data], [d["a"] for d in data],
        delta=cfg["delta"], w_bin=cfg["w_bin"], window=cfg["windows"], scoring=scoring,
        contexts=[d["c"] for d in data], n_actions=report["n_actions"],
    )
    if task in ("shooting", "unlock", "navigation"):
        # Grid episodes start where no episode ends (agents at their starts): identical.
        np.testing.assert_array_equal(again["scores"], got["scores"])


def test_worked_example_one_team_recording():
    """Two agents, two dimensions: agent 0's action 1 moves dim 0 by +1, agent 1's action 1
    moves dim 1 by +1; everyone acts at random. D(0) and D(1) are the agent's own dimension
    (with two actions the indicator of 0 is the complement of 1's: the same score)."""
    rng = np.random.default_rng(0)
    t = 400
    actions = rng.integers(0, 2, (t, 2))
    states = np.zeros((t + 1, 2), np.float32)
    for k in range(t):
        states[k + 1] = states[k] + actions[k]
    got = isa.influence_scope(states[:-1], states[1:], actions, w_bin=1.0)
    # The change is a function of the own action given the other's: NMI 1.
    np.testing.assert_allclose(got["scores_conditioned"][0, 1], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(got["scores_conditioned"][1, 1], [0.0, 1.0], atol=1e-6)
    assert got["d_action"] == [[[0], [0]], [[1], [1]]]
    assert got["d_i"] == [[0], [1]] and got["d_c"] == [] and got["d_special"] == [[0], [1]]
    # MI of a fair binary indicator with a copy of itself: ln 2.
    assert abs(got["scores_mi"][0, 1, 0] - np.log(2)) < 0.01
    # An action never taken (n_actions=3): scores 0, in no scope.
    got3 = isa.influence_scope(states[:-1], states[1:], actions, w_bin=1.0, n_actions=3)
    assert got3["scores"].shape == (2, 3, 2) and not got3["scores"][:, 2].any()


def test_windows_and_episode_breaks():
    """A dimension that moves one step *after* the action: invisible at window 1, found at
    window 2; pairs never cross an episode end (dones)."""
    rng = np.random.default_rng(1)
    t = 600
    a = rng.integers(0, 2, (t, 1))
    s = np.zeros((t + 1, 1), np.float32)
    for k in range(t):
        s[k + 1, 0] = s[k, 0] + (a[k - 1, 0] if k > 0 else 0)
    ctx = np.zeros(t, np.int64)
    w1 = isa.influence_scope(s[:-1], s[1:], a, w_bin=1.0, contexts=ctx)
    w2 = isa.influence_scope(s[:-1], s[1:], a, w_bin=1.0, window=2, contexts=ctx)
    assert w1["scores"][0, 1, 0] < 0.05 and w2["scores"][0, 1, 0] > 0.3
    # Every transition its own episode: no window-2 pair exists, every score is 0.
    cut = isa.influence_scope(
        s[:-1], s[1:], a, w_bin=1.0, window=2, contexts=ctx, dones=np.ones(t, bool)
    )
    np.testing.assert_array_equal(cut["scores"], w1["scores"])


def test_mpe_example():
    """The example on mpe2's simple_spread: each agent's D_i is its own velocity."""
    import pathlib
    import sys

    sys.path.insert(0, str(pathlib.Path(__file__).parents[1] / "examples"))
    import mpe_scope

    scope, names = mpe_scope.main(steps=3000)
    for i, d_i in enumerate(scope["d_i"]):
        assert [names[k] for k in d_i] == [f"a{i}.vel_x", f"a{i}.vel_y"]
    assert scope["d_c"] == []


def test_readme_ten_lines():
    """The README's example prints each agent's own x and y as its D_i."""
    import pathlib
    import subprocess
    import sys

    path = pathlib.Path(__file__).parents[1] / "examples" / "ten_lines.py"
    out = subprocess.run([sys.executable, path], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[[0, 1], [2, 3], [4, 5]]"
