# Stable-Baselines3 PPO on the team view: one policy picks the regions of all 4 agents.
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import sim  # registers boxpush/BoxPush-v0

torch.set_num_threads(1)  # a small MLP: more threads only contend for the cores
vec_env = make_vec_env(sim.ENV_ID, n_envs=4, seed=0, env_kwargs={"n_agents": 4})
model = PPO("MlpPolicy", vec_env, n_steps=256, seed=0, verbose=0)
model.learn(total_timesteps=2048)  # bench/clients.py trains 50,000 steps
actions, _ = model.predict(vec_env.reset(), deterministic=True)  # (4 envs, 4 agents), regions 0..5
successes = model.ep_success_buffer  # SB3 fills it from info["is_success"] of each episode's last step
print("regions:", actions.tolist(), "successes:", sum(successes), "of", len(successes), "episodes")
