"""The batched env: hand-computed SPEC cases of one step, and batch-size independence
(B envs in one batch equal B envs stepped one by one)."""

from contextlib import contextmanager

import numpy as np
import pytest

from sim import BatchedBoxPushing, BoxPushingEnv


def test_one_step_from_the_start_pose_by_hand():
    """Two agents from (120, 240, 0) [SPEC.md]: pose, eq. (6)-(10) reward and the 9 numbers, by hand.

    Goal (500, 240): D drops from 380 to 370 px for a 10 px push, R_dis = 10 * 2.5.
    R_rot = cos(alpha2 - alpha1) - 0.98. The left wall (x = 0) is 130 px away,
    inside the 150 px sensor over world angles 180 -+ acos(130/150) = 150.1..209.9 deg.
    """
    env = BatchedBoxPushing(4, 2)
    env.reset()
    out = env.step(np.array([[1, 2],    # a2 + a3: 10 px along +x, no turn
                             [0, 3],    # a1 + a4: cancel
                             [1, 1],    # a2 + a2: 10 px along +x and 20 deg clockwise
                             [4, 5]]))  # a5 + a6: 10 px along -x
    np.testing.assert_allclose(out.poses, [[130, 240, 0], [120, 240, 0], [130, 240, 340], [110, 240, 0]],
                               atol=1e-9)
    rot_turned = np.cos(np.deg2rad(20.0)) - 0.98  # alpha2 - alpha1 = 340 deg
    np.testing.assert_allclose(out.reward, [0.6 * 25 + 0.1 * 0.02, 0.1 * 0.02,
                                            0.6 * 25 + 0.1 * rot_turned, -0.6 * 25 + 0.1 * 0.02], atol=1e-9)
    # Sector k spans [45k, 45(k+1)) deg of the box frame. Unturned, the wall's
    # 150.1..209.9 deg fall in sectors 3 and 4; turned -20 deg, the box frame
    # sees them at 170.1..229.9 deg: sectors 3, 4 and 5. s9 = theta / 180 - 1.
    unturned = [0, 0, 0, 1, 1, 0, 0, 0, -1.0]
    np.testing.assert_allclose(out.obs, [unturned, unturned, [0, 0, 0, 1, 1, 1, 0, 0, 340 / 180 - 1],
                                         unturned], atol=1e-6)
    assert not out.contact.any() and not out.terminated.any() and not out.truncated.any()


def test_batched_equals_separate_envs(backend):
    """Batch-size independence: the PettingZoo env is one row of the same core, so this is no
    oracle for the physics (the SPEC cases above and tests/test_dynamics.py are)."""
    n_envs, n_agents, n_steps = 6, 4, 300
    rng = np.random.default_rng(11)
    actions = rng.integers(0, 6, size=(n_steps, n_envs, n_agents))
    batched = BatchedBoxPushing(n_envs, n_agents, physics=backend[0])
    batched_obs = [batched.reset()]
    singles = [BoxPushingEnv(n_agents=n_agents, physics=backend[0]) for _ in range(n_envs)]
    single_obs = [[env.reset()[0]["agent_0"] for env in singles]]
    ended = 0
    for t in range(n_steps):
        out = batched.step(actions[t])
        batched_obs.append(out.obs)
        row = []
        for b, env in enumerate(singles):
            obs, rew, term, trunc, info = env.step(
                {f"agent_{i}": int(actions[t, b, i]) for i in range(n_agents)})
            assert rew["agent_0"] == out.reward[b]
            assert term["agent_0"] == out.terminated[b] and trunc["agent_0"] == out.truncated[b]
            assert info["agent_0"]["contact"] == out.contact[b]
            assert info["agent_0"]["box_pose"] == tuple(out.poses[b])
            np.testing.assert_array_equal(obs["agent_0"], out.final_obs[b])
            if not env.agents:  # auto-reset, as the batched env does
                obs, _ = env.reset()
                ended += 1
            row.append(obs["agent_0"])
        single_obs.append(row)
    np.testing.assert_array_equal(np.array(batched_obs), np.array(single_obs))
    assert ended > 10  # the comparison crossed many episode ends


def test_autoreset_returns_first_observation_and_counts_steps():
    env = BatchedBoxPushing(2, 4)
    env.reset(np.array([[250.0, 240.0, 0.0], [120.0, 240.0, 0.0]]))
    out = env.step(np.array([[1, 2, 1, 2], [1, 2, 1, 2]]))
    assert out.terminated.tolist() == [True, False]
    np.testing.assert_array_equal(out.obs[0], [0, 0, 0, 1, 1, 0, 0, 0, -1])  # back at the start
    assert out.steps.tolist() == [1, 1]
    np.testing.assert_array_equal(env.poses[0], [120.0, 240.0, 0.0])
    assert env.poses[1].tolist() == [140.0, 240.0, 0.0]


@pytest.mark.parametrize(
    ("actions", "match"),
    [(np.zeros((2, 3), dtype=int), r"shape \(2, 4\)"),
     (np.zeros((2, 4)), "integers"),
     (np.array([[0, 0, 0, 0], [0, 7, 0, 0]]), r"env 1, agent_1.*got 7")],
)
def test_bad_batched_actions(actions, match):
    env = BatchedBoxPushing(2, 4)
    env.reset()
    with pytest.raises(ValueError, match=match):
        env.step(actions)


def test_step_before_reset():
    with pytest.raises(RuntimeError, match="reset"):
        BatchedBoxPushing(2, 4).step(np.zeros((2, 4), dtype=int))


def test_keep_drops_envs_and_the_rest_go_on_unchanged(backend):
    actions = np.random.default_rng(3).integers(0, 6, size=(40, 4, 3))
    full = BatchedBoxPushing(4, 3, physics=backend[0])
    full.reset()
    part = BatchedBoxPushing(4, 3, physics=backend[0])
    part.reset()
    for t in range(40):
        out = full.step(actions[t])
        if t == 10:
            part.keep(np.array([3, 1]))
        kept = part.step(actions[t] if t < 10 else actions[t][[3, 1]])
        if t >= 10:
            np.testing.assert_array_equal(kept.poses, out.poses[[3, 1]])
            np.testing.assert_array_equal(kept.steps, out.steps[[3, 1]])
    with pytest.raises(ValueError, match="envs"):
        part.keep(np.array([2]))


def test_team_sizes_let_the_other_agents_sit_out():
    # Every agent on a2; env b has only its first team_sizes[b] agents: 5 px and 10 deg each.
    env = BatchedBoxPushing(3, 4, team_sizes=np.array([2, 3, 4]))
    env.reset()
    actions = np.full((3, 4), 1)
    actions[0, 2:] = 9  # a member who sits out has no action to check
    out = env.step(actions)
    np.testing.assert_allclose(out.poses, [[130, 240, 340], [135, 240, 330], [140, 240, 320]], atol=1e-9)
    env.set_active(None)  # everyone again
    with pytest.raises(ValueError, match=r"env 0, agent_2.*got 9"):
        env.step(actions)


@pytest.mark.parametrize(("mask", "match"), [
    (np.ones((2, 3), dtype=bool), r"\(2, 4\) bool"), (np.ones((2, 4), dtype=int), "bool"),
    (np.array([[True] * 4, [False] * 4]), "env 1 has no active agent")])
def test_bad_active_masks(mask, match):
    with pytest.raises(ValueError, match=match):
        BatchedBoxPushing(2, 4).set_active(mask)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"n_envs": 0}, "n_envs"), ({"n_envs": 2.0}, "n_envs"), ({"n_agents": 0}, "n_agents"),
    ({"n_agents": 65}, r"n_agents: expected an integer in 1\.\.64"), ({"physics": "box2d"}, "physics"),
    ({"team_sizes": np.array([1, 5])}, "team_sizes"), ({"scenario": "no_such_scenario"}, "no_such_scenario"),
    ({"scenario": {"box": {"width": 0.0}}}, "box.width"),
])
def test_bad_construction(kwargs, match):
    args = {"n_envs": 2, "n_agents": 4, **kwargs}
    with pytest.raises(ValueError, match=match):
        BatchedBoxPushing(**args)


@pytest.mark.parametrize("poses", [[1.0, 2.0], [[1.0, 2.0, 3.0]], [1.0, np.inf, 0.0], "start"])
def test_bad_reset_poses(poses):
    with pytest.raises(ValueError, match="box_pose"):
        BatchedBoxPushing(2, 4).reset(poses)


def test_reset_poses_and_their_angle_wrap():
    env = BatchedBoxPushing(2, 1)
    obs = env.reset(np.array([[200.0, 240.0, -90.0], [120.0, 240.0, 720.0]]))
    np.testing.assert_array_equal(env.poses, [[200.0, 240.0, 270.0], [120.0, 240.0, 0.0]])
    np.testing.assert_array_equal(obs[1], [0, 0, 0, 1, 1, 0, 0, 0, -1])
    np.testing.assert_array_equal(env.observe(), obs)
    assert env.steps.tolist() == [0, 0]


def test_without_autoreset_an_ended_env_must_be_reset():
    env = BatchedBoxPushing(2, 4, autoreset=False)
    env.reset(np.array([[250.0, 240.0, 0.0], [120.0, 240.0, 0.0]]))
    out = env.step(np.array([[1, 2, 1, 2]] * 2))
    assert out.terminated.tolist() == [True, False]
    np.testing.assert_array_equal(out.obs, out.final_obs)  # no auto-reset observation
    np.testing.assert_array_equal(env.poses[0], [270.0, 240.0, 0.0])  # it stays where it ended
    with pytest.raises(RuntimeError, match="env 0 after its episode ended"):
        env.step(np.array([[1, 2, 1, 2]] * 2))
    env.reset()
    env.step(np.array([[1, 2, 1, 2]] * 2))


def test_the_scenario_by_name_object_dict_or_file(tmp_path):
    from sim.scenario import load_scenario

    paper = load_scenario("paper")
    (tmp_path / "narrow.toml").write_text('based_on = "paper"\n[box]\nwidth = 50.0\n')
    for given, width in (("paper", 60.0), (paper, 60.0), (paper.to_dict(), 60.0),
                         (str(tmp_path / "narrow.toml"), 50.0), (None, 60.0)):
        env = BatchedBoxPushing(1, 1, scenario=given)
        assert env.scenario.box.width == width
    assert BatchedBoxPushing(1, 1, scenario=paper).scenario is paper
    # One compiled world per scenario object.
    assert BatchedBoxPushing(1, 1, scenario=paper).world is BatchedBoxPushing(2, 3, scenario=paper).world
    # The file's box is 50 px wide: a2 + a3 from x = 246 take its front face from 271 to 281,
    # short of the obstacle (285); the paper's 60 px box goes from 276 to 286, into it.
    narrow = BatchedBoxPushing(1, 2, scenario=str(tmp_path / "narrow.toml"))
    narrow.reset(np.array([246.0, 240.0, 0.0]))
    assert not narrow.step(np.array([[1, 2]])).contact[0]
    wide = BatchedBoxPushing(1, 2)
    wide.reset(np.array([246.0, 240.0, 0.0]))
    assert wide.step(np.array([[1, 2]])).contact[0]


def test_velocities_are_zero_without_momentum_and_carried_with_it():
    still = BatchedBoxPushing(1, 2)
    still.reset()
    still.step(np.array([[1, 2]]))
    np.testing.assert_array_equal(still.velocities, 0.0)
    gliding = BatchedBoxPushing(1, 2, scenario="momentum_viscous")
    gliding.reset()
    gliding.step(np.array([[1, 2]]))
    vx, vy, spin = gliding.velocities[0]
    assert vx > 0 and vy == 0.0 and spin == 0.0


@pytest.mark.parametrize("scenario", ["paper", "momentum_coulomb", "agent_bodies", "authors_2019",
                                      "paper_varied"])
def test_a_step_in_shares_on_threads_is_the_one_thread_steps_bits(scenario):
    """sim.kernel.step_batch_threads (a large batch's step) against step_batch, bit for bit, over
    300 steps of 150 boxes with contacts, auto-resets, members who sit out and, in paper_varied,
    each box's own obstacles. 7 shares: uneven ones, whatever the number of threads."""
    from sim.kernel import N_OUT, step_batch, step_batch_threads

    env = BatchedBoxPushing(150, 5, scenario=scenario)
    env.reset()
    world, state, discs = env.kernel_arrays()
    arrays = {name: (state.copy(), discs.copy(), np.zeros((150, env.obs_size), np.float32),
                     np.zeros((150, N_OUT))) for name in ("one", "shares")}
    rng = np.random.default_rng(3)
    for _ in range(300):
        actions = np.where(rng.random((150, 5)) < 0.2, -1, rng.integers(0, 6, (150, 5)))
        step_batch(world, *arrays["one"][:2], actions, *arrays["one"][2:], True)
        step_batch_threads(world, *arrays["shares"][:2], actions, *arrays["shares"][2:], True, 7)
        for one, shares in zip(arrays["one"], arrays["shares"]):
            np.testing.assert_array_equal(one, shares)
    assert arrays["one"][3][:, 0].std() > 0  # the boxes went their own ways


@contextmanager
def numba_threads(n: int):
    """Numba's thread count set to n inside the block, and put back after it."""
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def test_a_large_batch_steps_on_numbas_threads_with_the_same_bits():
    """From THREADED_MIN_BOXES boxes the batched env steps on all of Numba's threads; one
    thread (a pool's worker) or many give the same steps."""
    import numba

    from sim.batched import THREADED_MIN_BOXES

    def run() -> list[np.ndarray]:
        env = BatchedBoxPushing(THREADED_MIN_BOXES, 4)
        env.reset()
        rng = np.random.default_rng(5)
        return [env.step(rng.integers(0, 6, (THREADED_MIN_BOXES, 4))).obs for _ in range(200)]

    with numba_threads(1):
        one = run()
    with numba_threads(numba.config.NUMBA_NUM_THREADS):
        many = run()
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)


def test_a_boxs_error_on_a_thread_is_raised_as_on_one_thread():
    """An exception raised on one of Numba's threads is lost: the threaded step reports that a
    share failed, wherever the box, and the env steps again on one thread from the state
    before, so it raises the box's own error and leaves the one-thread step's state."""
    import numba

    from sim import kernel
    from sim.batched import THREADED_MIN_BOXES

    n = THREADED_MIN_BOXES
    for box in (0, n // 2, n - 1):  # the first share's, the main thread's or another's, the last
        env = BatchedBoxPushing(n, 4, scenario="momentum_viscous")
        env.reset()
        world, state, discs = env.kernel_arrays()
        state[box, kernel.VX] = np.inf
        obs, out = np.zeros((n, env.obs_size), np.float32), np.zeros((n, kernel.N_OUT))
        actions = np.zeros((n, 4), dtype=np.int64)
        assert kernel.step_batch_threads(world, state.copy(), discs, actions, obs, out, True, 4)
        state[box, kernel.VX] = 0.0
        assert not kernel.step_batch_threads(world, state.copy(), discs, actions, obs, out, True, 4)

    left = []
    for n_threads in (1, numba.config.NUMBA_NUM_THREADS):
        env = BatchedBoxPushing(n, 4, scenario="momentum_viscous")
        env.reset()
        env.kernel_arrays()[1][n // 2 + 1, kernel.VX] = np.inf
        with numba_threads(n_threads), pytest.raises(FloatingPointError, match="non-finite velocity"):
            env.step(np.zeros((n, 4), dtype=np.int64))
        left.append(env.kernel_arrays()[1].copy())
    np.testing.assert_array_equal(left[0], left[1])
