# The task from Python: the PettingZoo env, its AEC form and the batched env.
import numpy as np

import sim

env = sim.parallel_env(n_agents=4, max_cycles=500)  # = sim.BoxPushingEnv(n_agents=4), PettingZoo's way
# another world: sim.BoxPushingEnv(n_agents=4, scenario="momentum_viscous") or a .toml path
obs, infos = env.reset(options={"box_pose": (120, 240, 0)})
obs, rewards, terms, truncs, infos = env.step({agent: 1 for agent in env.agents})  # everyone a2
print(infos["agent_0"]["box_pose"], infos["agent_0"]["reward_dis"], env.state())
aec_env = sim.env(n_agents=4)  # agents choose in turn; the box moves once all have chosen

batch = sim.BatchedBoxPushing(n_envs=1000, n_agents=4)  # arrays in, arrays out, auto-reset
batch.reset()
out = batch.step(np.random.default_rng(0).integers(0, 6, size=(1000, 4)))  # (1000 envs, 4 agents)
print(out.obs.shape, out.reward.shape, out.success.mean())
