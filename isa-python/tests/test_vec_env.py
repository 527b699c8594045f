"""VecEnv: B environments in one call, outputs in place, auto-reset; each environment's
trajectory is the single environment's for the same seeds and actions."""

import numpy as np
import pytest

import isa


@pytest.mark.parametrize("task", ["navigation", "shooting", "3m", "2s_vs_1sc"])
def test_matches_single_envs_with_auto_reset(task):
    b, seed = 3, 11
    venv = isa.VecEnv(task, num_envs=b, seed=seed)
    n, a_n = venv.n_agents, venv.n_actions
    assert venv.action_shape == (b, n)
    # Environment k draws its episode seeds from stream k of the core's generator.
    seeds = [isa.Rng(seed, k) for k in range(b)]
    singles = [isa.Env(task) for _ in range(b)]
    for env, s in zip(singles, seeds):
        env.reset(s.next_u64())
    obs = venv.reset()
    # reset() without a seed continues the generators: the singles follow.
    for env, s in zip(singles, seeds):
        env.reset(s.next_u64())
    obs = venv.obs
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(2 * venv.episode_limit + 3):
        for k, env in enumerate(singles):
            np.testing.assert_array_equal(obs[k], env.obs())
            np.testing.assert_array_equal(venv.state[k], env.state())
            np.testing.assert_array_equal(venv.action_masks()[k], env.action_masks() == 1)
        masks = venv.action_masks()
        actions = np.array(
            [[rng.choice(np.flatnonzero(masks[k, i])) for i in range(n)] for k in range(b)]
        )
        obs2, rewards, terminated, truncated = venv.step(actions)
        assert obs2 is obs, "the same array, written in place"
        for k, env in enumerate(singles):
            o, m, r, term, trunc, success = env.step(list(actions[k]))
            assert (rewards[k], terminated[k], truncated[k]) == (np.float32(r), term, trunc)
            assert venv.success[k] == success
            if term or trunc:
                ends += 1
                np.testing.assert_array_equal(venv.final_obs[k], env.obs())
                np.testing.assert_array_equal(venv.final_state[k], env.state())
                env.reset(seeds[k].next_u64())
    assert ends >= b
    assert a_n == isa.task_info(task)["n_actions"]


def test_dtypes_and_shapes():
    venv = isa.VecEnv("3m", 2, seed=0)
    assert venv.obs.dtype == np.float32 and venv.obs.shape == (2, 3, venv.obs_dim)
    assert venv.state.shape == (2, venv.state_dim)
    assert venv.action_masks().dtype == np.bool_
    for dtype in (np.int64, np.int32, np.uint8, np.int8):
        venv.step(np.ones((2, 3), dtype=dtype))
    with pytest.raises(TypeError, match="integers"):
        venv.step(np.ones((2, 3), dtype=np.float32))
    with pytest.raises(isa.IsaError, match=r"shape \[3, 2\], expected \[2, 3\]"):
        venv.step(np.ones((3, 2), dtype=np.int64))
    with pytest.raises(isa.IsaError, match=r"actions\[1, 2\] = 9 is out of range"):
        venv.step(np.array([[0, 0, 0], [0, 0, 9]]))
    with pytest.raises(isa.IsaError, match="num_envs=0"):
        isa.VecEnv("3m", 0)
    with pytest.raises(isa.IsaError, match=r"num_envs=1048577: a VecEnv holds 1 to 1048576"):
        isa.VecEnv("3m", 2**20 + 1)


def test_a_read_only_output_buffer_is_an_error_not_a_crash():
    venv = isa.VecEnv("navigation", 2, seed=0)
    venv.obs.base.flags.writeable = False
    with pytest.raises(isa.IsaError, match="cannot be written"):
        venv.step(np.zeros(venv.action_shape, dtype=np.int64))


def test_reset_seed_reproduces():
    a = isa.VecEnv("8m", 2, seed=5)
    b = isa.VecEnv("8m", 2, seed=99)
    b.reset(seed=5)
    acts = np.zeros(a.action_shape, dtype=np.int64) + 1
    for _ in range(30):
        a.step(acts)
        b.step(acts)
        np.testing.assert_array_equal(a.obs, b.obs)
        np.testing.assert_array_equal(a.state, b.state)
