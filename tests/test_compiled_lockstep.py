"""The compiled lockstep (training.compiled_lockstep) trains to the Python lockstep's bits.

The Python lockstep is the reference whose steps tests/test_trainer_steps.py watches one by one
(s', epsilon, targets, minibatch numbers, the loss column); here every file a run writes
(metrics.csv, networks.pt and checkpoint.pt, which holds the replay, the Adam state and the
generator) must be byte for byte the same when the compiled lockstep trains it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agents.dqn import DQNConfig
from sim.scenario import load_scenario, with_changes
from tests.resume import train_killed_then_resumed
from training.compiled_lockstep import draws_needed, put_after_draws
from training.config import TrainConfig
from training.rundir import run_dir
from training.trainer import train_grid

FILES = ("metrics.csv", "networks.pt", "checkpoint.pt")


def assert_same_runs(config: TrainConfig, runs: list[tuple[int, int]], tmp_path) -> None:
    for loop in ("python", "compiled"):
        train_grid(config, runs, tmp_path / loop, progress=False, loop=loop)
    for n, seed in runs:
        for name in FILES:
            python, compiled = (run_dir(tmp_path / loop, n, seed) / name for loop in ("python", "compiled"))
            assert compiled.read_bytes() == python.read_bytes(), (n, seed, name)


def test_the_default_run_is_the_same_run(tmp_path):
    config = TrainConfig(agents=4, episodes=12, checkpoint_every=5, dqn=DQNConfig(buffer_size=400))
    assert_same_runs(config, [(4, 3)], tmp_path)


def test_a_grid_of_team_sizes_is_the_same_grid(tmp_path):
    """Runs of 2 and 5 agents in one stack: the smaller team's padded columns sit out."""
    config = TrainConfig(episodes=6, checkpoint_every=2, dqn=DQNConfig(buffer_size=300))
    assert_same_runs(config, [(2, 0), (5, 1), (2, 2)], tmp_path)


def test_the_authors_schedule_and_arena_are_the_same_runs(tmp_path):
    """A warm-up, epsilon held until it ends, an update every 3 steps and the target copied every
    4 learning calls, in the authors' funnel with contact at the end pose."""
    dqn = DQNConfig(buffer_size=200, learning_starts=40, train_every=3, target_update_every=4,
                    target_update_unit="updates", eps_decay_starts=30, eps_decay_steps=500, init="authors")
    config = TrainConfig(agents=3, episodes=20, scenario="authors_2019", checkpoint_every=7, dqn=dqn)
    assert_same_runs(config, [(3, 0), (4, 1)], tmp_path)


def test_layouts_drawn_per_episode_are_the_same_runs(tmp_path):
    """Each episode's start and obstacle drawn (scenario variation): the env puts them in place
    after the compiled call, as its own step does."""
    config = TrainConfig(agents=3, episodes=10, scenario="paper_varied", checkpoint_every=4,
                         dqn=DQNConfig(buffer_size=300))
    assert_same_runs(config, [(3, 0), (4, 1)], tmp_path)


def test_a_team_pool_is_the_same_run(tmp_path):
    """A pool of 5 networks, a team of 2..5 of them drawn per episode: only the members who play
    store, in their own memories, and learn; the team is drawn at each episode end."""
    config = TrainConfig(agents=5, episodes=12, team_pool_min=2, checkpoint_every=5,
                         dqn=DQNConfig(buffer_size=300))
    assert_same_runs(config, [(5, 0), (4, 1)], tmp_path)


def test_truncations_stored_as_terminal_are_the_same_runs(tmp_path):
    """Contact continues, so episodes run to the 500-step cap; truncation_terminal stores it as terminal."""
    config = TrainConfig(agents=3, episodes=2, scenario="contact_continue", truncation_terminal=True,
                         dqn=DQNConfig(buffer_size=600))
    assert_same_runs(config, [(3, 4)], tmp_path)


def test_a_killed_compiled_run_resumes_to_the_python_runs_bits(tmp_path):
    config = TrainConfig(agents=3, episodes=9, checkpoint_every=4, dqn=DQNConfig(buffer_size=300))
    resumed = train_killed_then_resumed(config, 5, tmp_path / "killed", kill_after=6)  # the default loop
    train_grid(config, [(3, 5)], tmp_path / "python", progress=False, loop="python")
    for name in FILES:
        assert (resumed / name).read_bytes() == (run_dir(tmp_path / "python", 3, 5) / name).read_bytes(), name


def test_the_numbers_drawn_ahead_are_those_the_steps_use():
    """2N a step, N B more on a step that learns: learning_starts 3, every 2nd step from step 4."""
    dqn = DQNConfig(learning_starts=3, train_every=2)
    needed = draws_needed(dqn, np.array([0, 5]), np.array([2, 3]), 4)
    # run 0 takes steps 1-4 (learns after 4), run 1 steps 6-9 (learns after 6 and 8)
    assert needed.tolist() == [2 * 2 * 4 + 2 * 32, 2 * 3 * 4 + 2 * 3 * 32]


def test_a_generator_put_after_its_draws_is_the_one_that_drew_them():
    """Doubles drawn ahead, then given back: the same state, the kept half of a 32-bit draw too."""
    drew, ahead = np.random.default_rng(3), np.random.default_rng(3)
    drew.integers(0, 5), ahead.integers(0, 5)  # a 32-bit draw keeps the other half of its output
    saved = ahead.bit_generator.state
    drew.random(40)
    ahead.random(100)
    put_after_draws(ahead.bit_generator, saved, 40)
    assert ahead.bit_generator.state == drew.bit_generator.state
    assert ahead.integers(0, 5, 20).tolist() == drew.integers(0, 5, 20).tolist()


@pytest.mark.parametrize("change, message", [
    ({"physics": "pymunk"}, "physics 'pymunk'"),
    ({"record_every": 2}, "record_every"),
    ({"dqn": DQNConfig(update_kernel="torch")}, "update_kernel 'torch'"),
])
def test_loop_compiled_names_what_it_does_not_cover(tmp_path, change, message):
    config = replace(TrainConfig(agents=3, episodes=1), **change)
    with pytest.raises(ValueError, match=f"loop: the compiled lockstep does not cover .*{message}"):
        train_grid(config, [(3, 0)], tmp_path / "compiled", progress=False, loop="compiled")
    train_grid(config, [(3, 0)], tmp_path / "auto", progress=False)  # the default steps it in Python


def test_an_unknown_loop_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="loop: expected one of auto, compiled, python, got 'numba'"):
        train_grid(TrainConfig(episodes=1), [(3, 0)], tmp_path, progress=False, loop="numba")


@pytest.mark.parametrize(("change", "sensor"), [
    ({"parameter_sharing": True}, {}),
    ({"parameter_sharing": True, "team_pool_min": 2}, {"observe_team_size": True}),
    ({"parameter_sharing": True}, {"observe_agent_index": True}),
    ({"team_pool_min": 2}, {"observe_motion": True}),
], ids=["sharing", "sharing_pool_team_size", "agent_index", "pool_motion"])
def test_the_scaling_studys_learner_readings_are_the_same_runs(tmp_path, change, sensor):
    """One network per team (its group's mean gradient), with a pool of 5 of whom 2..5 play and
    the team size as an input, with the agent's index as an input, and the box's motion as
    inputs of a pool's members (studies/scaling.toml's recipes)."""
    scenario = with_changes(load_scenario("paper_varied"), sensor=sensor)
    config = replace(TrainConfig(agents=5, episodes=10, checkpoint_every=4, scenario=scenario,
                                 dqn=DQNConfig(buffer_size=300)), **change)
    assert config.resolved_dqn().update_kernel == "numba"
    assert_same_runs(config, [(5, 0), (5, 1)], tmp_path)


def test_a_fixed_start_seen_with_the_team_size_is_the_same_run(tmp_path):
    """sensor.observe_team_size at the fixed start: an episode the call begins is observed as
    its team sees it (the state's team column), as the env's own reset does; runs of 3 and 5."""
    scenario = with_changes(load_scenario("paper"), sensor={"observe_team_size": True})
    config = TrainConfig(episodes=8, checkpoint_every=5, scenario=scenario, dqn=DQNConfig(buffer_size=300))
    assert_same_runs(config, [(3, 0), (5, 1)], tmp_path)


def test_calls_of_a_single_step_train_the_same_runs(tmp_path, monkeypatch):
    """A call's length (its chunk, capped by MAX_RUN_STEPS over the live runs) changes no bit:
    with the cap at 3 run-steps, two runs step one lockstep a call."""
    from training import compiled_lockstep

    monkeypatch.setattr(compiled_lockstep, "MAX_RUN_STEPS", 3)
    config = TrainConfig(agents=3, episodes=6, checkpoint_every=4, dqn=DQNConfig(buffer_size=300))
    assert_same_runs(config, [(3, 0), (3, 1)], tmp_path)
