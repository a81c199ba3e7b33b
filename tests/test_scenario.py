"""Scenarios (sim.scenario): the paper's numbers, overlays, and errors that name the field."""

import math

import pytest

from render.recording import scenario_from_layout
from sim.batched import BatchedBoxPushing
from sim.kernel import World
from sim.scenario import SCENARIO_DIR, Obstacle, Scenario, load_scenario, scenario_json

PAPER = load_scenario("paper")


def test_defaults_are_the_spec_scene():
    s = PAPER
    assert (s.arena.width, s.arena.height) == (600, 480)
    # Top, bottom and left edges; the right side is open [assumed].
    assert s.arena.walls == ((0, 480, 600, 480), (0, 0, 600, 0), (0, 0, 0, 480))
    assert (s.box.width, s.box.length, s.box.half_width, s.box.half_length) == (60, 150, 30, 75)
    assert s.obstacles == (Obstacle(300, 240, 15),)
    assert (s.goal.x, s.goal.y, s.goal.success_x) == (500, 240, 500)
    assert s.start_pose == (120, 240, 0)
    assert (s.pushes.distance, s.pushes.rotation) == (5, 10)
    assert (s.sensor.range, s.sensor.walls_sensed, s.sensor.angle_encoding, s.sensor.observe_velocity) == (
        150, True, "paper", False)
    assert (s.contact.model, s.contact.on_contact) == ("swept", "terminate")
    r = s.reward
    assert (r.distance_coef, r.rotation_offset, r.collision, r.goal) == (2.5, 0.98, -900, 900)
    assert (r.weight_distance, r.weight_rotation, r.weight_collision, r.weight_goal) == (0.6, 0.1, 0.1, 0.2)
    assert s.episode.max_steps == 500
    assert s.momentum.model == "none" and s.agents.size == 0
    assert s.pymunk.dt == pytest.approx(1 / 60) and s.pymunk.substeps == 60


def test_the_file_is_the_dataclass_defaults():
    assert scenario_json(PAPER) == scenario_json(Scenario(description=PAPER.description))
    assert load_scenario(None) == PAPER and load_scenario(PAPER) is PAPER


@pytest.mark.parametrize("name", sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")))
def test_every_shipped_scenario_loads_and_builds_a_world(name):
    scenario = load_scenario(name)
    assert scenario.name == name
    World(scenario)  # the start pose is clear and short of the goal line
    assert load_scenario(scenario.to_dict()) == scenario  # what config.json records


@pytest.mark.parametrize(("name", "changed"), [
    ("momentum_viscous", lambda s: s.momentum.model == "viscous"),
    ("momentum_coulomb", lambda s: s.momentum.model == "coulomb"),
    ("agent_bodies", lambda s: s.agents.size == 10.0),
    ("contact_continue", lambda s: s.contact.on_contact == "continue"),
    ("obstacle_off_40", lambda s: s.obstacles == (Obstacle(300, 280, 15),)),
    ("obstacle_off_60", lambda s: s.obstacles == (Obstacle(300, 300, 15),)),
    ("obstacle_off_80", lambda s: s.obstacles == (Obstacle(300, 320, 15),)),
    ("angle_sincos", lambda s: s.sensor.angle_encoding == "sincos"),
    ("walls_not_sensed", lambda s: not s.sensor.walls_sensed),
    ("observe_velocity", lambda s: s.sensor.observe_velocity and s.momentum.model == "viscous"),
])
def test_an_overlay_changes_only_its_fields(name, changed):
    overlay = load_scenario(name)
    assert changed(overlay) and not changed(PAPER)
    # Everything else is the paper's.
    back = overlay.to_dict()
    for section in ("arena", "box", "goal", "start", "pushes", "reward", "episode", "pymunk"):
        assert back[section] == PAPER.to_dict()[section], section


def test_overlay_merges_tables_and_replaces_lists():
    s = PAPER.overlay({"box": {"width": 50.0}, "obstacle": [{"x": 1.0, "y": 2.0, "radius": 3.0},
                                                            {"x": 400.0, "y": 100.0, "radius": 5.0}]},
                      name="two")
    assert (s.box.width, s.box.length) == (50.0, 150.0)  # the table merged: length kept
    assert s.obstacles == (Obstacle(1, 2, 3), Obstacle(400, 100, 5))  # the list replaced
    assert s.name == "two" and PAPER.box.width == 60.0  # a changed copy
    walls = PAPER.overlay({"arena": {"walls": [[0, 0, 0, 480]]}}).arena.walls
    assert walls == ((0.0, 0.0, 0.0, 480.0),)


def test_a_file_overlay_and_its_chain(tmp_path):
    (tmp_path / "a.toml").write_text('based_on = "momentum_viscous"\n[box]\nwidth = 40.0\n')
    s = load_scenario(str(tmp_path / "a.toml"))
    assert s.name == "a" and s.box.width == 40.0 and s.momentum.model == "viscous"
    (tmp_path / "bad.toml").write_text("[box\nwidth = 1")
    with pytest.raises(ValueError, match="cannot be parsed"):
        load_scenario(str(tmp_path / "bad.toml"))


def test_a_based_on_cycle_of_names_is_refused(tmp_path, monkeypatch):
    import sim.scenario

    monkeypatch.setattr(sim.scenario, "SCENARIO_DIR", tmp_path)
    (tmp_path / "a.toml").write_text('based_on = "b"\n')
    (tmp_path / "b.toml").write_text('based_on = "a"\n')
    (tmp_path / "c.toml").write_text('based_on = "c"\n')
    with pytest.raises(ValueError, match="forms a cycle"):
        load_scenario("a")
    with pytest.raises(ValueError, match="forms a cycle"):
        load_scenario("c")


# The cycle check compares the files' resolved paths, so a file based on its own path is a cycle
# (it once compared names only, and recursed until RecursionError).
def test_a_based_on_cycle_through_paths_is_refused(tmp_path):
    (tmp_path / "loop.toml").write_text(f'based_on = "{tmp_path / "loop.toml"}"\n')
    with pytest.raises(ValueError, match="forms a cycle"):
        load_scenario(str(tmp_path / "loop.toml"))


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"box": {"width": 0}}, "box.width"),
        ({"box": {"length": -5}}, "box.length"),
        ({"arena": {"width": 0}}, "arena.width"),
        ({"arena": {"height": float("inf")}}, "arena.height"),
        ({"obstacle": [{"x": 300.0, "y": 240.0, "radius": -1}]}, "obstacle.radius"),
        ({"obstacle": [{"x": "300", "y": 240.0, "radius": 15.0}]}, "obstacle.x"),
        ({"sensor": {"range": 0}}, "sensor.range"),
        ({"sensor": {"walls_sensed": 1}}, "sensor.walls_sensed"),
        ({"sensor": {"angle_encoding": "deg"}}, "sensor.angle_encoding"),
        ({"sensor": {"observe_velocity": "yes"}}, "sensor.observe_velocity"),
        ({"episode": {"max_steps": 0}}, "episode.max_steps"),
        ({"episode": {"max_steps": 2.5}}, "episode.max_steps"),
        ({"goal": {"x": 1e6}}, "goal.x"),
        ({"goal": {"y": float("nan")}}, "goal.y"),
        ({"goal": {"success_x": None}}, "goal.success_x"),
        ({"start": {"theta": 400.0}}, "start.theta"),
        ({"arena": {"walls": [[0, 480, 600, 480], "roof"]}}, r"arena.walls\[1\]"),
        ({"arena": {"walls": ["top"]}}, r"arena.walls\[0\]"),
        ({"arena": {"walls": [[0, 0, 0]]}}, r"arena.walls\[0\]"),
        ({"arena": {"walls": [[5, 5, 5, 5]]}}, r"arena.walls\[0\].*no length"),
        ({"arena": {"walls": "top"}}, "arena.walls"),
        ({"pushes": {"distance": float("nan")}}, "pushes.distance"),
        ({"pushes": {"distance": 1e308}}, "pushes.distance"),
        ({"pushes": {"rotation": -1.0}}, "pushes.rotation"),
        ({"contact": {"resolution": 0}}, "contact.resolution"),
        ({"contact": {"on_contact": "bounce"}}, "contact.on_contact"),
        ({"contact": {"model": "static"}}, "contact.model"),
        ({"reward": {"distance_coef": 0.0}}, "reward.distance_coef"),
        ({"reward": {"weight_goal": float("nan")}}, "reward.weight_goal"),
        ({"momentum": {"model": "sticky"}}, "momentum.model"),
        ({"momentum": {"viscous_speed_left": 0.0}}, "momentum.viscous_speed_left"),
        ({"momentum": {"coulomb_speed_left": 1.0}}, "momentum.coulomb_speed_left"),
        ({"agents": {"size": 500.0}}, "agents.size"),
        ({"agents": {"size": 10.0}, "momentum": {"model": "coulomb"}}, "agents.size"),
        ({"pymunk": {"substeps": 0}}, "pymunk.substeps"),
        ({"pymunk": {"substeps": 2.5}}, "pymunk.substeps"),
        ({"pymunk": {"dt": 0.0}}, "pymunk.dt"),
        ({"pymunk": {"dt": 1.0, "substeps": 1000}}, "pymunk.dt"),  # a step of 1000 s
        ({"pymunk": {"rest_fraction": 1.0}}, "pymunk.rest_fraction"),
        ({"pymunk": {"friction": -0.1}}, "pymunk.friction"),
        ({"pymunk": {"max_move": 0.0}}, "pymunk.max_move"),
        # Bounded work per step: 100 px pushes sampled every 0.01 px.
        ({"pushes": {"distance": 100.0}, "contact": {"resolution": 0.01}}, "contact.resolution"),
    ],
)
def test_bad_scenario_names_the_field(changes, field):
    with pytest.raises(ValueError, match=f"scenario {field}"):
        PAPER.overlay(changes)


@pytest.mark.parametrize(("changes", "match"), [
    ({"box": {"hieght": 3}}, r"\[box\]: unknown setting\(s\) \['hieght'\]"),
    ({"boxx": {"width": 3}}, r"unknown section\(s\) \['boxx'\]"),
    ({"box": 3}, r"\[box\]: expected a table"),
    ({"obstacle": []}, r"\[\[obstacle\]\]"),
    ({"obstacle": [{"x": 1, "y": 2, "r": 3}]}, r"\[obstacle\]: unknown setting\(s\) \['r'\]"),
])
def test_unknown_or_misshapen_settings_are_named(changes, match):
    with pytest.raises(ValueError, match=match):
        PAPER.overlay(changes)


def test_an_unknown_scenario_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match=r"'paperr' is neither a file nor one of \[.*'paper'"):
        load_scenario("paperr")
    with pytest.raises(ValueError, match="expected a name"):
        load_scenario(3)


@pytest.mark.parametrize(("start", "match"), [
    ({"x": 300.0, "y": 240.0}, "scenario start: .*touches an obstacle or a wall"),  # on the obstacle
    ({"x": 260.0}, "scenario start: "),  # the front face reaches into the obstacle
    ({"y": 60.0}, "scenario start: "),  # the bottom end below the bottom wall
    ({"x": 20.0}, "scenario start: "),  # the back face through the left wall
])
def test_a_start_pose_in_contact_is_refused(start, match):
    scenario = PAPER.overlay({"start": start})  # a valid scenario file...
    with pytest.raises(ValueError, match=match):  # ...but no world can start there
        World(scenario)
    with pytest.raises(ValueError, match=match):
        BatchedBoxPushing(1, 2, scenario=scenario)


def test_a_start_past_the_success_line_is_refused():
    with pytest.raises(ValueError, match="scenario goal.success_x: .*already reaches"):
        World(PAPER.overlay({"goal": {"x": 130.0, "success_x": 130.0}}))
    # Just short of the line is fine: the front face at 150.
    World(PAPER.overlay({"goal": {"success_x": 150.0 + 1e-9}}))


def test_the_start_pose_is_where_reset_puts_the_box():
    s = PAPER.overlay({"start": {"x": 200.0, "y": 300.0, "theta": -30.0}})
    assert s.start_pose == (200.0, 300.0, -30.0)
    env = BatchedBoxPushing(1, 1, scenario=s)
    env.reset()
    assert env.poses[0].tolist() == [200.0, 300.0, 330.0]


def test_old_layout_fields_convert_to_their_sections():
    s = scenario_from_layout({"box_width": 50.0, "goal_x": 520.0, "obstacle_y": 280.0, "max_steps": 300,
                              "walls": ["top", "left"], "pymunk_substeps": 30, "agent_size": 4.0})
    assert s.box.width == 50.0 and s.episode.max_steps == 300 and s.agents.size == 4.0
    assert (s.goal.x, s.goal.success_x) == (520.0, 520.0)
    assert s.obstacles == (Obstacle(300.0, 280.0, 15.0),)
    assert s.arena.walls == ((0.0, 480.0, 600.0, 480.0), (0.0, 0.0, 0.0, 480.0))
    assert s.pymunk.substeps == 30
    assert scenario_from_layout({}) == PAPER
    with pytest.raises(ValueError, match="layout: unknown field 'box_hieght'"):
        scenario_from_layout({"box_hieght": 3})


def test_a_scenario_is_frozen_and_hashable_data():
    with pytest.raises(AttributeError):
        PAPER.box.width = 3.0  # type: ignore[misc]
    assert math.isfinite(hash(PAPER))
    assert PAPER.overlay({}) == PAPER
