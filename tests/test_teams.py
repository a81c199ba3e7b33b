import numpy as np
import pytest

from agents.teams import assign_networks


def test_scaling_down_picks_distinct_networks():
    rng = np.random.default_rng(0)
    teams = assign_networks(5, 3, 2000, rng)
    assert teams.shape == (2000, 3)
    assert all(len(set(row)) == 3 for row in teams.tolist())
    # Every network gets picked, about equally often (3/5 of episodes each).
    share = np.bincount(teams.ravel(), minlength=5) / 2000
    np.testing.assert_allclose(share, 0.6, atol=0.05)


def test_scaling_up_keeps_every_network_and_copies_random_ones():
    rng = np.random.default_rng(1)
    teams = assign_networks(3, 5, 3000, rng)
    assert all(set(row[:3]) == {0, 1, 2} for row in teams.tolist())
    copies = np.bincount(teams[:, 3:].ravel(), minlength=3) / teams[:, 3:].size
    np.testing.assert_allclose(copies, 1 / 3, atol=0.03)


def test_same_size_runs_each_network_once():
    teams = assign_networks(4, 4, 50, np.random.default_rng(2))
    assert (np.sort(teams, axis=1) == np.arange(4)).all()


def test_assignment_is_seeded():
    a = assign_networks(6, 4, 10, np.random.default_rng(3))
    b = assign_networks(6, 4, 10, np.random.default_rng(3))
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(("args", "field"), [((0, 3, 1), "n_trained"), ((3, 0, 1), "n_run"),
                                             ((3, 3, 0), "n_episodes"), ((3.0, 3, 1), "n_trained")])
def test_bad_sizes(args, field):
    with pytest.raises(ValueError, match=rf"^{field}: expected an integer >= 1, got"):
        assign_networks(*args, rng=np.random.default_rng(0))
