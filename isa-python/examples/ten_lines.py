import isa

env = isa.parallel_env("navigation", n_agents=3)  # a PettingZoo ParallelEnv
states, next_states, actions = [], [], []
for episode in range(20):
    obs, infos = env.reset(seed=episode)
    while env.agents:
        joint = {a: env.action_space(a).sample(mask=infos[a]["action_mask"]) for a in env.agents}
        states.append(env.state())
        obs, rewards, terminations, truncations, infos = env.step(joint)
        next_states.append(env.state()), actions.append(list(joint.values()))
print(isa.influence_scope(states, next_states, actions, w_bin=0.05)["d_i"])  # each agent's D_i
