"""`influence_scope`: ISA's step 1 (Algorithm 1, lines 2-15) on recorded interaction."""

import numpy as np

from ._isa import MAX_CONTEXTS, IsaError, score_agents


def _dense(labels, what):
    """Dense indices 0..k-1 of the rows of `labels` (1-D or 2-D), in order of sort."""
    labels = np.asarray(labels)
    if labels.ndim == 1:
        labels = labels[:, None]
    if labels.shape[1] == 0:
        return np.zeros(labels.shape[0], dtype=np.int64)
    _, inverse = np.unique(labels, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1).astype(np.int64)
    k = int(inverse.max()) + 1 if inverse.size else 0
    if k > MAX_CONTEXTS:
        raise IsaError(
            f"{what}: {k} distinct contexts, at most {MAX_CONTEXTS} per agent; pass coarser "
            "contexts= (e.g. zeros to pool them) or fix the other agents' actions per episode"
        )
    return inverse


def _f32(x, what):
    a = np.ascontiguousarray(x, dtype=np.float32)
    if a.ndim != 2:
        raise IsaError(f"{what} must be 2-D (transitions, state dims), got shape {a.shape}")
    return a


def _ints(x, what):
    a = np.asarray(x)
    if not np.issubdtype(a.dtype, np.integer):
        raise TypeError(f"{what} must hold integers, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=np.int64)


def _agent_data(i, states, next_states, actions, contexts, dones):
    """Agent i's (states, next_states, own actions, dense contexts, dones)."""
    s = _f32(states, f"agent {i}'s states")
    s_next = _f32(next_states, f"agent {i}'s next_states")
    a = _ints(actions, f"agent {i}'s actions")
    if a.ndim == 2:
        if not 0 <= i < a.shape[1]:
            raise IsaError(f"actions has {a.shape[1]} columns, no column for agent {i}")
        own = a[:, i]
        others = np.delete(a, i, axis=1)
    elif a.ndim == 1:
        own, others = a, None
    else:
        raise IsaError(f"agent {i}'s actions must be 1-D or 2-D, got shape {a.shape}")
    if contexts is None:
        if others is None:
            raise IsaError(
                f"agent {i}: with one action per row, pass contexts= (the other agents' "
                "fixed actions in force, one label per row)"
            )
        ctx = others
    else:
        ctx = _ints(contexts, f"agent {i}'s contexts")
        if ctx.ndim == 2:
            if not 0 <= i < ctx.shape[1]:
                raise IsaError(f"contexts has {ctx.shape[1]} columns, no column for agent {i}")
            ctx = ctx[:, i]
    if len(ctx) != len(own):
        raise IsaError(f"agent {i}: {len(ctx)} contexts for {len(own)} transitions")
    d = None
    if dones is not None:
        d = np.ascontiguousarray(dones, dtype=bool).reshape(-1)
    return (s, s_next, np.ascontiguousarray(own), _dense(ctx, f"agent {i}"), d)


def influence_scope(
    states,
    next_states,
    actions,
    delta=None,
    w_bin=0.05,
    window=1,
    scoring="conditioned",
    *,
    contexts=None,
    dones=None,
    n_actions=None,
):
    """Each agent's influence scope from recorded transitions `(s, a, s')`.

    Two layouts of the data:

    - one recording of the whole team: `states` and `next_states` `(T, K)` (the global state
      before and after each step), `actions` `(T, N)` integers (every agent's action). Agent
      i's score conditions on the other agents' actions at the same step (its context);
      `contexts` `(T,)` or `(T, N)` integer labels replace that (zeros pool all contexts);
    - one recording per agent, as `isa scope` collects it (agent i acting at random, the
      others holding fixed actions): lists of N arrays, `states[i]` and `next_states[i]`
      `(T_i, K)`, `actions[i]` `(T_i,)` agent i's own action, and `contexts[i]` `(T_i,)` the
      label of the fixed actions in force (or `actions[i]` `(T_i, N)` and no contexts).

    Consecutive transitions where `next_states[t]` equals `states[t + 1]` are one episode
    (`dones` `(T,)`, or a list of them, ends episodes explicitly); changes over `window`
    steps never cross an episode end. A negative action is a step without a choice (a dead
    unit's forced no-op): stepped, but in no score.

    The score of action a and dimension k is isa-core's: the state change over w = 1..window
    steps, binned with width `w_bin`, against the indicator 1[a_i = a], given the context;
    `scoring` is `"conditioned"` (ISA's normalised conditional MI, Equation 1), `"pooled"`
    (NMI over all contexts) or `"mi"` (conditional MI in nats), maximised over the windows.
    D(a) holds the k whose score is above `delta` (default 0.3; 0.25 for `"mi"`).

    Returns a dict: `scores` `(N, A, K)` of the chosen kind, `scores_conditioned`,
    `scores_pooled`, `scores_mi` (the same numbers as `isa scope --json` on the same data),
    `d_action[i][a]`, `d_i[i]`, `d_c`, `d_special[i]` (D^(i-c)) as sorted lists of
    dimensions, `dummy_agents` (empty D_i), `transitions` per agent, `delta` and `scoring`.
    """
    # Lists of 2-D arrays are per-agent recordings; a list of state vectors is one recording.
    per_agent = (
        isinstance(states, (list, tuple)) and len(states) > 0 and np.ndim(states[0]) == 2
    )
    if per_agent:
        n = len(states)
        for what, v in (("next_states", next_states), ("actions", actions)):
            if not isinstance(v, (list, tuple)) or len(v) != n:
                raise IsaError(f"states is a list of {n} agents' data; so must {what} be")
        for what, v in (("contexts", contexts), ("dones", dones)):
            if v is not None and (not isinstance(v, (list, tuple)) or len(v) != n):
                raise IsaError(f"states is a list of {n} agents' data; so must {what} be")
        agents = [
            _agent_data(
                i,
                states[i],
                next_states[i],
                actions[i],
                None if contexts is None else contexts[i],
                None if dones is None else dones[i],
            )
            for i in range(n)
        ]
    else:
        a = _ints(actions, "actions")
        if a.ndim != 2:
            raise IsaError(
                f"actions must be (transitions, agents), got shape {a.shape}; "
                "pass lists for one recording per agent"
            )
        s = _f32(states, "states")
        s_next = _f32(next_states, "next_states")
        agents = [
            _agent_data(i, s, s_next, a, contexts, dones) for i in range(a.shape[1])
        ]
    if n_actions is None:
        n_actions = max(int(d[2].max(initial=-1)) for d in agents) + 1
    return score_agents(
        agents, int(n_actions), float(w_bin), int(window), delta, str(scoring)
    )
