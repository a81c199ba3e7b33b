# SuperSuit's vector path into SB3: every agent is one SB3 env, all agents share one policy.
import supersuit as ss
import torch
from stable_baselines3 import PPO

import sim

torch.set_num_threads(1)  # a small MLP: more threads only contend for the cores
vec_env = ss.pettingzoo_env_to_vec_env_v1(sim.parallel_env(n_agents=4))
vec_env = ss.concat_vec_envs_v1(vec_env, 2, num_cpus=1, base_class="stable_baselines3")  # 2 copies x 4
model = PPO("MlpPolicy", vec_env, n_steps=128, verbose=0)  # no seed=: SuperSuit's vec env has no seed()
model.learn(total_timesteps=2048)
actions, _ = model.predict(vec_env.reset(), deterministic=True)  # (8,): copy 0's agents, then copy 1's
print("regions:", actions.reshape(2, 4).tolist())  # one greedy action per copy: all agents see one state
