"""The influence scope of each agent in PettingZoo's MPE `simple_spread` (from `mpe2`),
from its random interaction: which state dimensions each agent's actions move.

    python examples/mpe_scope.py [--steps 4000] [--w-bin 0.2]

The state is `env.state()`, every agent's observation one after the other: its velocity,
its position, the landmarks relative to it, the other agents relative to it (and a silent
communication channel of zeros). With 4,000 steps and bins of 0.2 each agent's D_i is its
own velocity (conditioned scores about 0.36, every other dimension below 0.05): an action
sets the velocity at once, the position only through it, a step later and by less than a
bin; D^c is empty (no dimension every agent moves).
"""

import argparse

import numpy as np
from mpe2 import simple_spread_v4

import isa


def dim_names(n):
    names = []
    for i in range(n):
        obs = [f"a{i}.vel_x", f"a{i}.vel_y", f"a{i}.pos_x", f"a{i}.pos_y"]
        obs += [f"a{i}.L{k}_{xy}" for k in range(n) for xy in "xy"]
        others = [j for j in range(n) if j != i]
        obs += [f"a{i}.a{j}_{xy}" for j in others for xy in "xy"]
        obs += [f"a{i}.comm{k}" for k in range(2 * (n - 1))]
        names += obs
    return names


def record(steps, seed=0, n=3):
    """`steps` transitions of uniformly random joint actions: (states, next_states,
    actions, dones)."""
    env = simple_spread_v4.parallel_env(N=n, max_cycles=25, continuous_actions=False)
    rng = np.random.default_rng(seed)
    states, next_states, actions, dones = [], [], [], []
    env.reset(seed=seed)
    for k, agent in enumerate(env.possible_agents):
        # A seed of its own per agent: the same seed would give every agent the same actions.
        env.action_space(agent).seed(seed * 1000 + k)
    while len(actions) < steps:
        if not env.agents:
            env.reset(seed=int(rng.integers(2**31)))
        joint = {a: env.action_space(a).sample() for a in env.agents}
        s = env.state()
        _, _, term, trunc, _ = env.step(joint)
        states.append(s)
        next_states.append(env.state())
        actions.append([joint[a] for a in env.possible_agents])
        dones.append(any(term.values()) or any(trunc.values()))
    return np.array(states), np.array(next_states), np.array(actions), np.array(dones)


def main(steps=4000, w_bin=0.2, seed=0):
    states, next_states, actions, dones = record(steps, seed)
    scope = isa.influence_scope(
        states, next_states, actions, w_bin=w_bin, dones=dones, n_actions=5
    )
    names = dim_names(actions.shape[1])
    for i, d_i in enumerate(scope["d_i"]):
        print(f"agent {i}: D_{i} = {[names[k] for k in d_i]}")
    print(f"D^c = {[names[k] for k in scope['d_c']]}")
    return scope, names


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--w-bin", type=float, default=0.2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    main(args.steps, args.w_bin, args.seed)
