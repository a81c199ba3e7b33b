# Gymnasium's RecordVideo on the team view: an MP4 per episode through moviepy and imageio-ffmpeg.
import gymnasium as gym
from gymnasium.wrappers import RecordVideo

import sim

env = gym.make(sim.ENV_ID, n_agents=4, render_mode="rgb_array")
env = RecordVideo(env, video_folder="videos", episode_trigger=lambda episode: True, disable_logger=True)
obs, info = env.reset(seed=0)
env.action_space.seed(0)
for step in range(500):  # the env itself truncates at 500 steps
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    if terminated or truncated:
        print(f"episode over after {step + 1} steps, success: {info['is_success']}")
        break
env.close()  # writes videos/rl-video-episode-0.mp4, one frame per step plus the start
