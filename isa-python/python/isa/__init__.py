"""ISA (Influence Scope of Agents) from Rust: its eight tasks as PettingZoo environments and
as a batched `VecEnv`, the influence-scope estimator on any environment's data, and exported
policies.

    import isa
    env = isa.parallel_env("navigation", seed=0)        # a PettingZoo ParallelEnv
    venv = isa.VecEnv("3m", num_envs=256, seed=0)        # B environments per call, numpy
    scope = isa.influence_scope(states, next_states, actions, w_bin=0.05)
    policy = isa.Policy.load("policy.isa")

Errors of the core (unknown task, wrong shape, corrupt file, capacity) are `isa.IsaError`, a
`ValueError`, with the core's message; a wrong dtype is a `TypeError`.
"""

from ._isa import (
    MAX_BINS,
    MAX_CONTEXTS,
    Env,
    IsaError,
    Policy,
    Rng,
    VecEnv,
    task_info,
    task_names,
)
from ._scope import influence_scope

TASKS = tuple(task_names())


def parallel_env(task, n_agents=None, seed=None, render_mode=None):
    """The built-in task `task` as a PettingZoo `ParallelEnv` (see `isa.IsaParallelEnv`)."""
    from ._parallel import IsaParallelEnv

    return IsaParallelEnv(task, n_agents=n_agents, seed=seed, render_mode=render_mode)


def __getattr__(name):
    if name == "IsaParallelEnv":
        from ._parallel import IsaParallelEnv

        return IsaParallelEnv
    raise AttributeError(f"module 'isa' has no attribute {name!r}")


__all__ = [
    "TASKS",
    "MAX_BINS",
    "MAX_CONTEXTS",
    "Env",
    "IsaError",
    "IsaParallelEnv",
    "Policy",
    "Rng",
    "VecEnv",
    "influence_scope",
    "parallel_env",
    "task_info",
    "task_names",
]
