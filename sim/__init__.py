"""The box-pushing world: layout, push regions, dynamics, sensors, rewards and envs."""

from sim.batched import BatchedBoxPushing, BatchStep
from sim.dynamics import DynamicsStep, KinematicDynamics, make_dynamics
from sim.env import BoxPushingEnv
from sim.gym_view import ENV_ID, BoxPushTeamEnv, register_envs
from sim.layout import Layout

register_envs()

__all__ = [
    "ENV_ID", "BatchStep", "BatchedBoxPushing", "BoxPushTeamEnv", "BoxPushingEnv",
    "DynamicsStep", "KinematicDynamics", "Layout", "make_dynamics", "register_envs",
]
