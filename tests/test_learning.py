"""Learning really works: the paper's settings solve the task with 3 agents (slow; CI runs it once)."""

import pytest

from training.config import TrainConfig
from training.trainer import train_runs


@pytest.mark.slow
def test_three_agents_learn_to_push_the_box_past_the_obstacle(tmp_path):
    config = TrainConfig(agents=3, episodes=2500, physics="kinematic", checkpoint_every=500)
    (result,) = train_runs(config, [0], tmp_path, progress=False)
    last = result.metrics["success"][-200:]
    assert last.mean() >= 0.8, f"success over the last 200 of 2500 episodes: {last.mean():.1%}"
    # Successful episodes collect the goal reward and the progress: near the paper's ~700.
    won = result.metrics["return"][-200:][last > 0]
    assert won.mean() > 500
