import pytest

from sim.layout import Layout


def test_defaults_are_the_spec_scene():
    lay = Layout()
    assert (lay.arena_width, lay.arena_height) == (600, 480)
    assert (lay.box_width, lay.box_length) == (60, 150)
    assert (lay.obstacle_x, lay.obstacle_y, lay.obstacle_radius) == (300, 240, 15)
    assert (lay.goal_x, lay.goal_y) == (500, 240)
    assert lay.start_pose == (120, 240, 0)
    assert (lay.sensor_range, lay.max_steps) == (150, 500)
    assert (lay.weight_distance, lay.weight_rotation, lay.weight_collision, lay.weight_goal) == (
        0.6, 0.1, 0.1, 0.2)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"box_width": 0}, "box_width"),
        ({"box_length": -5}, "box_length"),
        ({"arena_width": 0}, "arena_width"),
        ({"obstacle_radius": -1}, "obstacle_radius"),
        ({"sensor_range": 0}, "sensor_range"),
        ({"max_steps": 0}, "max_steps"),
        ({"max_steps": 2.5}, "max_steps"),
        ({"goal_x": 700}, "goal_x"),
        ({"goal_y": -1}, "goal_y"),
        ({"start_x": 260}, "start_x"),  # box front face reaches into the obstacle
        ({"start_y": 60}, "start_x/start_y"),  # box bottom end below the bottom wall
        ({"start_x": 20}, "start_x/start_y"),  # box back face through the left wall
        ({"walls": ("top", "roof")}, "walls"),
        ({"walls": ["top"]}, "walls"),
        ({"push_distance": float("nan")}, "push_distance"),
        ({"contact_resolution": 0}, "contact_resolution"),
        ({"goal_x": 130}, "goal_x"),  # start pose already past the goal line
    ],
)
def test_bad_layout_names_the_field(overrides, field):
    with pytest.raises(ValueError, match=f"layout.{field}"):
        Layout().replace(**overrides)


def test_unknown_override_is_named():
    with pytest.raises(ValueError, match="box_hieght"):
        Layout().replace(box_hieght=3)


def test_start_overlapping_the_obstacle_is_refused():
    with pytest.raises(ValueError, match="overlaps the obstacle"):
        Layout(start_x=300, start_y=240)
