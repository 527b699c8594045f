"""The built-in tasks as PettingZoo `ParallelEnv`s."""

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

from ._isa import Env, IsaError

_SEED_BOUND = 2**63


class IsaParallelEnv(ParallelEnv):
    """One built-in task (`isa.TASKS`) as a PettingZoo `ParallelEnv`.

    Agents are `"agent_0"`, ... `"agent_{N-1}"`; every agent acts at every step until the
    episode ends, when all of them are terminated (success or defeat) or truncated (the step
    limit) at once and `agents` becomes empty. Each agent's observation is a float32 `Box`,
    its action a `Discrete(n_actions)`; the team reward is every agent's reward. Each
    `infos[agent]["action_mask"]` is an int8 array, 1 for an available action (what
    `action_space(agent).sample(mask=...)` takes, as PettingZoo documents); an unavailable
    action is replaced by the task's rule (usually "stay"). `state()` is the global state in
    `state_space`, for centralised critics; `infos[agent]["success"]` says whether the
    episode ended in success.

    `reset(seed=s)` starts the core's episode with seed `s` (grid tasks are deterministic and
    ignore it); `reset()` without a seed draws the next episode's seed from the generator
    that the last seed (or the constructor's `seed`) started. `render_mode="ansi"` makes
    `render()` return the step, the state and the masks as text.
    """

    metadata = {"name": "isa_v0", "render_modes": ["ansi"], "is_parallelizable": True}

    def __init__(self, task, n_agents=None, seed=None, render_mode=None):
        if render_mode not in (None, "ansi"):
            raise IsaError(f"render_mode={render_mode!r}; the modes are None and 'ansi'")
        self._env = Env(task, n_agents)
        self.task = self._env.task
        self.render_mode = render_mode
        n = self._env.n_agents
        self.possible_agents = [f"agent_{i}" for i in range(n)]
        self.agents = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        obs_space = spaces.Box(-np.inf, np.inf, (self._env.obs_dim,), np.float32)
        self.observation_spaces = {a: obs_space for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Discrete(self._env.n_actions) for a in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, (self._env.state_dim,), np.float32)
        self.max_cycles = self._env.episode_limit
        self._seeds = np.random.default_rng(seed)
        self._last_reward = 0.0

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return self.observation_spaces[agent]

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self.action_spaces[agent]

    def _infos(self, masks, success=False):
        return {
            a: {"action_mask": masks[i], "success": success}
            for i, a in enumerate(self.possible_agents)
        }

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._seeds = np.random.default_rng(seed)
            core_seed = int(seed)
        else:
            core_seed = int(self._seeds.integers(_SEED_BOUND))
        if core_seed < 0:
            raise IsaError(f"seed={seed}: the seed must be >= 0")
        self._env.reset(core_seed)
        self.agents = list(self.possible_agents)
        self._last_reward = 0.0
        obs = self._env.obs()
        observations = {a: obs[i] for i, a in enumerate(self.agents)}
        return observations, self._infos(self._env.action_masks())

    def step(self, actions):
        if not self.agents:
            raise IsaError("the episode has ended; reset the environment first")
        try:
            joint = [actions[a] for a in self.agents]
        except KeyError as e:
            raise IsaError(f"no action for {e.args[0]}: every agent acts at every step") from None
        obs, masks, reward, terminated, truncated, success = self._env.step(joint)
        self._last_reward = reward
        agents = self.agents
        observations = {a: obs[i] for i, a in enumerate(agents)}
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        infos = self._infos(masks, success)
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self):
        return self._env.state()

    def action_masks(self):
        """Every agent's action mask, `(n_agents, n_actions)` int8."""
        return self._env.action_masks()

    def render(self):
        if self.render_mode is None:
            return None
        state = np.array2string(self._env.state(), precision=3, max_line_width=100)
        masks = self._env.action_masks()
        lines = [
            f"{self.task} step {self._env.steps}/{self._env.episode_limit} "
            f"reward {self._last_reward:g}",
            f"state {state}",
        ]
        for i, a in enumerate(self.possible_agents):
            lines.append(f"{a} available {np.flatnonzero(masks[i]).tolist()}")
        return "\n".join(lines)

    def close(self):
        pass
