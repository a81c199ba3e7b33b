# TorchRL: PettingZoo's wrapper over the parallel env; the 4 agents form one group "agent".
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import check_env_specs

import sim

env = PettingZooWrapper(env=sim.parallel_env(n_agents=4), use_mask=False)
check_env_specs(env)
rollout = env.rollout(100, break_when_any_done=False)  # random actions, reset after each episode
print(rollout["next", "agent", "reward"].shape, rollout["next", "agent", "info", "reward_dis"].shape)
