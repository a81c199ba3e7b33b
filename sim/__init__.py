"""The box-pushing world: scenarios, push regions, the compiled step, the pymunk backend and envs.

PettingZoo's module convention: `sim.parallel_env(**kw)` and `sim.env(**kw)`
(AEC) make the task like `pettingzoo.butterfly.pistonball_v6` does, so
PettingZoo's own tests (`max_cycles_test(sim)`) and tools take the module.
"""

from pettingzoo import AECEnv
from pettingzoo.utils.conversions import parallel_to_aec

from sim.batched import BatchedBoxPushing, BatchStep
from sim.env import BoxPushingEnv
from sim.gym_view import ENV_ID, BoxPushTeamEnv, register_envs
from sim.scenario import Scenario, load_scenario

register_envs()


def parallel_env(max_cycles: int | None = None, **env_kwargs: object) -> BoxPushingEnv:
    """BoxPushingEnv(**env_kwargs), truncated after `max_cycles` steps as PettingZoo's envs are.

    `max_cycles` overrides the scenario's `episode.max_steps` (500 by default [paper]).
    """
    if max_cycles is not None:
        if isinstance(max_cycles, bool) or not isinstance(max_cycles, int) or max_cycles < 1:
            raise ValueError(f"max_cycles: expected an integer >= 1, got {max_cycles!r}")
        scenario = load_scenario(env_kwargs.get("scenario"))  # type: ignore[arg-type]
        env_kwargs["scenario"] = scenario.overlay({"episode": {"max_steps": max_cycles}}, name=scenario.name)
    return BoxPushingEnv(**env_kwargs)


def env(max_cycles: int | None = None, **env_kwargs: object) -> AECEnv:
    """The same task as an AEC env, by PettingZoo's own conversion (agents act in turn, the box
    moves once all have chosen)."""
    return parallel_to_aec(parallel_env(max_cycles=max_cycles, **env_kwargs))


__all__ = [
    "ENV_ID", "BatchStep", "BatchedBoxPushing", "BoxPushTeamEnv", "BoxPushingEnv", "Scenario",
    "env", "load_scenario", "parallel_env", "register_envs",
]
