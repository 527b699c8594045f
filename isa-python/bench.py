"""Env steps per second from Python: isa's VecEnv and ParallelEnv against PettingZoo's MPE
`simple_spread_v4` (from `mpe2`) stepped the usual way, side by side in one run, and the
binding's per-call overhead.

    python bench.py [--repeats 5] [--seconds 1.0] [--num-envs 1024] [--task navigation]

Each repeat times every contender once, in turn (so a load change on a shared machine hits
them alike); the table shows each one's median over the repeats, and the ratios are of the
medians. An env step is one joint action of one environment (every agent acting once).

- MPE: `parallel_env(N=3, max_cycles=25)`, actions `action_space(a).sample()` per agent,
  reset when the episode ends.
- ParallelEnv: `isa.parallel_env(task)`, the same loop (`sample()` without the mask: an
  unavailable action is replaced by the task's rule; gymnasium's `sample(mask=...)` costs
  about 75 us per agent here, more than the whole isa step, so a masked loop measures
  gymnasium).
- VecEnv: `isa.VecEnv(task, num_envs)`, each call drawing a random action array
  (numpy) and stepping all environments (auto-reset in Rust).
- Overhead: `VecEnv("navigation", 1).step(a)` per call, minus the same step inside one call
  (`step_repeated`): what the Python call, the argument checks and the returned tuple cost
  (the same for every task; measured on the cheapest step so that its noise stays small).
"""

import argparse
import statistics
import time

import numpy as np

import isa


def timed(body, seconds):
    """Calls `body()` (which returns the env steps it took) until `seconds` pass; returns
    env steps per second."""
    steps, start = 0, time.perf_counter()
    end = start + seconds
    while True:
        steps += body()
        now = time.perf_counter()
        if now >= end:
            return steps / (now - start)


def parallel_loop(env, chunk=100):
    rng = np.random.default_rng(0)
    env.reset(seed=0)

    def body():
        for _ in range(chunk):
            if not env.agents:
                env.reset(seed=int(rng.integers(2**31)))
            env.step({a: env.action_space(a).sample() for a in env.agents})
        return chunk

    return body


def vec_loop(venv, chunk=10):
    rng = np.random.default_rng(0)
    shape, high = venv.action_shape, venv.n_actions

    def body():
        for _ in range(chunk):
            venv.step(rng.integers(0, high, shape))
        return chunk * venv.num_envs

    return body


def overhead_us(blocks=20, calls=1000):
    """The binding's cost per `VecEnv.step` call beyond the stepping: `calls` separate calls
    against one `step_repeated(actions, calls)`, in alternating blocks (so that a load change
    hits both alike), on one navigation environment (the cheapest step: the overhead does not
    depend on the task). Returns (overhead, step inside) in microseconds."""
    venv = isa.VecEnv("navigation", 1, seed=0, n_agents=3)
    actions = np.zeros(venv.action_shape, np.int64)
    separate = together = 0.0
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(calls):
            venv.step(actions)
        t1 = time.perf_counter()
        venv.step_repeated(actions, calls)
        t2 = time.perf_counter()
        separate += t1 - t0
        together += t2 - t1
    n = blocks * calls
    return (separate - together) / n * 1e6, together / n * 1e6


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--seconds", type=float, default=1.0)
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--task", default="navigation")
    p.add_argument("--n-agents", type=int, default=3, help="grid tasks only (MPE's N=3)")
    args = p.parse_args()

    from mpe2 import simple_spread_v4

    n_agents = args.n_agents if args.task in ("navigation", "unlock", "shooting") else None
    mpe = simple_spread_v4.parallel_env(N=3, max_cycles=25, continuous_actions=False)
    for k, a in enumerate(mpe.possible_agents):
        mpe.action_space(a).seed(k)
    pz = isa.parallel_env(args.task, n_agents=n_agents, seed=0)
    for k, a in enumerate(pz.possible_agents):
        pz.action_space(a).seed(k)
    venv = isa.VecEnv(args.task, args.num_envs, seed=0, n_agents=n_agents)
    contenders = {
        "mpe2 simple_spread_v4 (N=3)": parallel_loop(mpe),
        f"isa ParallelEnv {args.task}": parallel_loop(pz),
        f"isa VecEnv {args.task} x{args.num_envs}": vec_loop(venv),
    }
    rates = {name: [] for name in contenders}
    overheads, inner = [], []
    for _ in range(args.repeats):
        for name, body in contenders.items():
            rates[name].append(timed(body, args.seconds))
        o, i = overhead_us()
        overheads.append(o)
        inner.append(i)
    med = {name: statistics.median(r) for name, r in rates.items()}
    base = med["mpe2 simple_spread_v4 (N=3)"]
    print(f"{'contender':<40} {'env steps/s (median)':>22} {'min':>12} {'max':>12} {'x MPE':>9}")
    for name, r in rates.items():
        print(f"{name:<40} {med[name]:>22,.0f} {min(r):>12,.0f} {max(r):>12,.0f} "
              f"{med[name] / base:>9,.1f}")
    print(f"binding overhead per VecEnv.step call: {statistics.median(overheads):.2f} us "
          f"(median of {args.repeats}; min {min(overheads):.2f}, max {max(overheads):.2f}); "
          f"the step itself (one navigation env, 3 agents): {statistics.median(inner):.2f} us")


if __name__ == "__main__":
    main()
