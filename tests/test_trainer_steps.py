"""The trainer's named steps, watched from outside on tiny runs: what is stored, when targets
sync, the epsilon schedule, whose transitions a learner sees, and the per-episode metrics."""

from dataclasses import replace

import numpy as np
import pytest
import torch

import training.trainer as trainer
from agents.dqn import DQNConfig, RunReplay, StackedDQN
from agents.scripted import ScriptedTeam
from sim.batched import BatchedBoxPushing
from training.compiled_lockstep import CompiledLockstep
from training.config import TrainConfig
from training.rundir import run_dir
from training.stats import read_metrics
from training.trainer import train_grid, train_runs

# The tests that watch a step of the lockstep (`watch`, a patched method) train with loop "python":
# the compiled lockstep does the same steps in one call, and tests/test_compiled_lockstep.py shows
# it gives the Python lockstep's bits.


def watch(monkeypatch, cls, name, record):
    """Wrap cls.name so that record(self, result, *args) sees every call."""
    original = getattr(cls, name)

    def wrapped(self, *args, **kwargs):
        result = original(self, *args, **kwargs)
        record(self, result, *args, **kwargs)
        return result

    monkeypatch.setattr(cls, name, wrapped)


def test_truncated_transition_stores_the_final_observation_not_the_reset_one(tmp_path, monkeypatch):
    """Contact continues (scenario contact_continue): episodes run 500 steps; the env auto-resets;
    s' must be the pose reached."""
    steps, stored = [], []
    watch(monkeypatch, BatchedBoxPushing, "step", lambda env, out, *a: steps.append(
        (out.final_obs.copy(), out.obs.copy(), out.truncated.copy(), out.terminated.copy())))
    watch(monkeypatch, RunReplay, "add", lambda rep, _, runs, obs, act, rew, nxt, term: stored.append(
        (obs.copy(), nxt.copy(), term.copy())))
    config = TrainConfig(agents=3, episodes=2, scenario="contact_continue", dqn=DQNConfig(buffer_size=600))
    train_runs(config, [4], tmp_path, progress=False, loop="python")
    assert len(steps) == len(stored)
    truncations = 0
    for t, ((final_obs, obs, truncated, terminated), (_s, s_next, terminal)) in enumerate(zip(steps, stored)):
        np.testing.assert_array_equal(s_next[0], final_obs[0])
        assert terminal[0] == terminated[0]
        if truncated[0]:
            truncations += 1
            assert terminal[0] == 0  # a truncation bootstraps (SPEC.md)
            assert not np.array_equal(final_obs[0], obs[0])  # the reset observation is another one
        elif t + 1 < len(stored) and not terminated[0]:
            np.testing.assert_array_equal(stored[t + 1][0][0], s_next[0])  # s' is the next s
    assert truncations >= 1


def test_target_net_equals_online_net_after_every_fifth_step_and_differs_between(tmp_path, monkeypatch):
    seen = {"equal": 0, "differ": 0}

    def check(team, _):
        params, target = team.net.params, team.net.target
        for k, t in enumerate(team.t):
            rows = slice(int(team.first[k]), int(team.first[k] + team.sizes[k]))
            if t % 5 == 0:
                assert torch.equal(params[rows], target[rows]), int(t)
                seen["equal"] += 1
            elif t > team.cfg.learning_starts:  # learning has moved the online net since the copy
                assert not torch.equal(params[rows], target[rows]), int(t)
                seen["differ"] += 1

    watch(monkeypatch, trainer._Lockstep, "sync", check)
    config = TrainConfig(agents=3, episodes=4, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0, 1], tmp_path, progress=False, loop="python")
    assert seen["equal"] > 5 and seen["differ"] > 20


def test_epsilon_anneals_at_the_papers_rate_inside_the_trainer(tmp_path, monkeypatch):
    """epsilon(k) = 1 - (1 - 0.005) k / 100,000 at a run's k-th step [paper, Table 1]."""
    seen = []

    def check(team, plan):
        np.testing.assert_allclose(plan.eps, 1.0 - 0.995 * team.t / 100_000, rtol=0, atol=1e-12)
        seen.append(int(team.t.max()))

    watch(monkeypatch, trainer._Lockstep, "plan", check)
    config = TrainConfig(agents=3, episodes=6, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [2], tmp_path, progress=False, loop="python")
    metrics = read_metrics(run_dir(tmp_path, 3, 2) / "metrics.csv")
    last_step = np.cumsum(metrics["steps"]) - 1  # the step at which each episode ended
    np.testing.assert_allclose(metrics["epsilon"], 1.0 - 0.995 * last_step / 100_000, rtol=0, atol=1e-12)
    assert seen == list(range(len(seen))) and len(seen) == metrics["steps"].sum()


def test_each_run_learns_only_from_its_own_transitions(tmp_path, monkeypatch):
    stored = {0: set(), 1: set()}
    sampled = []

    def key(obs, nxt, rew):
        return (tuple(np.round(obs, 6)), tuple(np.round(nxt, 6)), round(float(rew), 4))

    def on_add(rep, _, runs, obs, act, rew, nxt, term):
        if len(runs) == 2:  # while both runs live, replay row k is run k
            for k in runs:
                stored[int(k)].add(key(obs[k], nxt[k], np.float32(rew[k])))

    def on_update(net, _, obs, actions, rewards, next_obs, terminal, rows=None):
        sampled.append((obs.numpy().copy(), next_obs.numpy().copy(), rewards.numpy().copy(), rows))

    watch(monkeypatch, RunReplay, "add", on_add)
    watch(monkeypatch, StackedDQN, "update", on_update)
    # The torch update (the reference) is the one this watches; tests/test_numba_learner.py checks
    # that the fused kernel draws each agent's own minibatch numbers from its run's generator.
    config = TrainConfig(agents=2, episodes=3, dqn=DQNConfig(buffer_size=300, update_kernel="torch"))
    train_runs(config, [0, 1], tmp_path, progress=False)
    only_own = 0
    for obs, nxt, rew, rows in sampled:
        if rows is not None or obs.shape[0] != 4:
            continue  # one run has finished: the stacks were cut
        for learner in range(4):
            run, other = learner // 2, 1 - learner // 2
            for b in range(obs.shape[1]):
                row = key(obs[learner, b], nxt[learner, b], rew[learner, b])
                assert row in stored[run]
                only_own += row not in stored[other]
    assert only_own > 1000  # the runs' memories differ, so the check discriminates


def test_metrics_rows_of_a_team_that_succeeds(tmp_path, monkeypatch):
    """The scripted team acts in place of the learners: every episode succeeds, and its row says so."""
    rewards, ended = [], []

    def scripted_act(team, plan):
        return ScriptedTeam(team.env.scenario, team.n_max).act(team.obs, team.env.poses[team.env_rows])

    monkeypatch.setattr(trainer._Lockstep, "act", scripted_act)
    watch(monkeypatch, BatchedBoxPushing, "step", lambda env, out, *a: (
        rewards.append(float(out.reward[0])), ended.append(bool(out.terminated[0] | out.truncated[0]))))
    config = TrainConfig(agents=4, episodes=3, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False, loop="python")
    m = read_metrics(run_dir(tmp_path, 4, 0) / "metrics.csv")
    assert m["success"].tolist() == [1, 1, 1] and m["contact"].tolist() == [0, 0, 0]
    ends = np.flatnonzero(ended) + 1
    assert m["steps"].tolist() == np.diff(np.concatenate([[0], ends])).tolist()
    returns = [sum(rewards[a:b]) for a, b in zip(np.concatenate([[0], ends[:-1]]), ends)]
    np.testing.assert_allclose(m["return"], returns, rtol=1e-12)
    # The scripted team collects about 700 [SPEC.md: 686-708]: the goal reward and ~350 px of progress.
    assert (m["return"] > 650).all() and (m["return"] < 720).all()
    # Updates start once a run has taken learning_starts (32) steps: earlier episodes have no loss.
    learned = ends > config.dqn.learning_starts
    assert np.isnan(m["loss"][~learned]).all() and (m["loss"][learned] > 0).all() and learned.sum() >= 2


@pytest.mark.parametrize("every", [1, 3])
def test_targets_sync_at_the_configured_interval(tmp_path, monkeypatch, every):
    syncs = []
    watch(monkeypatch, StackedDQN, "sync_target", lambda net, _, rows=None: syncs.append(rows))
    steps = []
    watch(monkeypatch, trainer._Lockstep, "sync", lambda team, _: steps.append(int(team.t[0])))
    config = TrainConfig(agents=2, episodes=2, dqn=DQNConfig(buffer_size=300, target_update_every=every))
    train_runs(config, [0], tmp_path, progress=False, loop="python")
    assert len(syncs) == sum(1 for t in steps if t % every == 0) and len(syncs) > 0


@pytest.mark.parametrize(("part", "name", "change", "got"), [
    ("net", "params", lambda t: t[:, :-1], "(3, 278) torch.float32"),
    ("net", "adam_steps", lambda t: t.to(torch.int32), "(3,) torch.int32"),
    ("net", "target", lambda t: t.tolist(), "list"),
    ("replay", "data", lambda t: t.double(), "(300, 20) torch.float64"),
    ("replay", "actions", lambda t: t[:, :2], "(300, 2) torch.int64"),
])
def test_resume_names_the_checkpoint_and_the_tensor_of_the_wrong_shape_or_dtype(tmp_path, part, name,
                                                                                 change, got):
    config = TrainConfig(agents=3, episodes=2, checkpoint_every=1, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False)
    path = run_dir(tmp_path, 3, 0) / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    expected = state[part][name]
    state[part][name] = change(expected)
    torch.save(state, path)
    want = f"checkpoint {path}: {part}.{name} is {got}, expected {tuple(expected.shape)} {expected.dtype}"
    with pytest.raises(ValueError) as err:
        train_runs(config, [0], tmp_path, progress=False, resume=True)
    assert str(err.value) == want


class _NotACheckpoint:
    """A pickled object of a class of the test: `torch.load(weights_only=True)` refuses it."""


@pytest.mark.parametrize(("content", "message"), [
    (_NotACheckpoint(), "cannot be read (UnpicklingError: "),
    (torch.zeros(3), "not a boxpush training checkpoint"),
    ({"kind": "boxpush-networks"}, "not a boxpush training checkpoint"),
    ("drop rng", "field(s) ['rng'] missing; it is corrupt"),
])
def test_resume_refuses_what_is_not_a_whole_checkpoint(tmp_path, content, message):
    """A checkpoint is never unpickled as arbitrary objects, and every field is checked before use."""
    config = TrainConfig(agents=2, episodes=2, checkpoint_every=1, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False)
    path = run_dir(tmp_path, 2, 0) / "checkpoint.pt"
    if content == "drop rng":
        content = torch.load(path, weights_only=True)
        del content["rng"]
    torch.save(content, path)
    with pytest.raises(ValueError) as err:
        train_runs(config, [0], tmp_path, progress=False, resume=True)
    assert str(err.value).startswith(f"checkpoint {path}: ")
    assert message in str(err.value)
    if "cannot be read" in message:
        assert str(err.value).endswith("; it is corrupt or not a boxpush checkpoint")


def test_resume_after_a_kill_between_the_last_checkpoint_and_the_networks_writes_them(tmp_path):
    config = TrainConfig(agents=2, episodes=3, checkpoint_every=1, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False)
    networks = run_dir(tmp_path, 2, 0) / "networks.pt"
    expected = torch.load(networks, weights_only=True)["params"]
    networks.unlink()  # the last checkpoint is written first, then networks.pt
    train_runs(config, [0], tmp_path, progress=False, resume=True)
    assert torch.equal(torch.load(networks, weights_only=True)["params"], expected)


@pytest.mark.parametrize("form", ["text", "list"])
def test_a_checkpoints_metrics_resume_to_the_same_files(tmp_path, form):
    """The checkpoint holds metrics.csv's text (each row formatted once); a resume from it, or
    from the list of rows that checkpoints before 14 Dec 2026 hold, continues to the same bytes."""
    config = TrainConfig(agents=2, episodes=4, checkpoint_every=2, dqn=DQNConfig(buffer_size=300))
    whole = tmp_path / "whole"
    train_runs(config, [0], whole, progress=False)
    done = run_dir(whole, 2, 0)
    part = tmp_path / "part"
    train_runs(replace(config, episodes=2), [0], part, progress=False)
    path = run_dir(part, 2, 0) / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    assert state["metrics"] == (run_dir(part, 2, 0) / "metrics.csv").read_text()
    assert state["metrics"].count("\n") == 3 and "nan" in state["metrics"]  # no update in episode 0
    if form == "list":
        state["metrics"] = trainer.metrics_rows(state["metrics"], "test")
        assert isinstance(state["metrics"][0][1], float) and isinstance(state["metrics"][0][4], int)
    # The run as if its settings had said 4 episodes from the start (its config records them).
    state["config"] = torch.load(done / "checkpoint.pt", weights_only=True)["config"]
    torch.save(state, path)
    (run_dir(part, 2, 0) / "config.json").write_bytes((done / "config.json").read_bytes())
    train_runs(config, [0], part, progress=False, resume=True)
    for name in ("metrics.csv", "networks.pt"):
        assert (run_dir(part, 2, 0) / name).read_bytes() == (done / name).read_bytes(), name


def test_a_checkpoint_with_garbled_metrics_is_refused_by_name(tmp_path):
    config = TrainConfig(agents=2, episodes=2, checkpoint_every=1, dqn=DQNConfig(buffer_size=300))
    train_runs(config, [0], tmp_path, progress=False)
    path = run_dir(tmp_path, 2, 0) / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    state["metrics"] = state["metrics"].replace(",", ";")
    torch.save(state, path)
    with pytest.raises(ValueError, match=r"checkpoint .*: its metrics are not a metrics.csv text"):
        train_runs(config, [0], tmp_path, progress=False, resume=True)


def test_each_agent_samples_its_own_numbers_and_the_loss_column_is_their_mean(tmp_path, monkeypatch):
    """Per lockstep a run draws 2N exploration numbers, then B minibatch numbers per agent, agent
    after agent: learner i's indices are draws[2N + iB : 2N + (i + 1)B] x the memory's size. A
    metrics row's loss is the mean over the episode's updates of the mean over agents."""
    calls = []
    watch(monkeypatch, StackedDQN, "update_from_replay", lambda net, loss, replay, runs, agents, indices,
          rows=None, agent_index=None: calls.append((indices.copy(), loss.clone())))
    n, b, cap = 3, 32, 300
    config = TrainConfig(agents=n, episodes=3, dqn=DQNConfig(buffer_size=cap, learning_starts=1))
    metrics = train_runs(config, [7], tmp_path, progress=False, loop="python")[0].metrics
    rng = np.random.default_rng(7)  # the run's generator, replayed
    assert len(calls) == int(metrics["steps"].sum())
    for t, (indices, _) in enumerate(calls):
        draws = rng.random(2 * n + n * b)
        expected = (draws[2 * n:].reshape(n, b) * min(t + 1, cap)).astype(np.int64)
        assert np.array_equal(indices, expected), t
    first = 0
    for episode, steps in enumerate(metrics["steps"].astype(int)):
        per_step = [float(loss.mean()) for _, loss in calls[first:first + steps]]
        assert metrics["loss"][episode] == pytest.approx(sum(per_step) / steps, rel=1e-6)
        first += steps


@pytest.mark.parametrize("loop", ["python", "compiled"])
def test_a_resumed_run_learning_beside_fresh_ones_keeps_every_runs_bits(tmp_path, loop):
    """A resumed run is ahead of fresh ones, so for a while only some runs of the stack learn
    (learning_starts): every run still ends as it does alone (alone: the Python lockstep)."""
    config = TrainConfig(episodes=2, checkpoint_every=1, dqn=DQNConfig(buffer_size=300, learning_starts=40))
    alone = {(n, seed): tmp_path / f"alone_{n}" for n, seed in ((2, 0), (3, 1))}
    for (n, seed), out in alone.items():
        train_grid(config, [(n, seed)], out, progress=False, loop="python")
    mixed = tmp_path / "mixed"
    train_grid(replace(config, episodes=1), [(2, 0)], mixed, progress=False, loop=loop)  # its first episode
    done, part = run_dir(alone[(2, 0)], 2, 0), run_dir(mixed, 2, 0)
    state = torch.load(part / "checkpoint.pt", weights_only=True)
    assert int(state["steps"]) >= 1
    state["config"] = torch.load(done / "checkpoint.pt", weights_only=True)["config"]  # episodes 2
    torch.save(state, part / "checkpoint.pt")
    (part / "config.json").write_bytes((done / "config.json").read_bytes())
    learned = []  # each lockstep's runs that learned
    with pytest.MonkeyPatch.context() as patch:
        if loop == "python":
            original = trainer._Lockstep.learn
            patch.setattr(trainer._Lockstep, "learn",
                          lambda team, plan: learned.append(plan.learn.tolist()) or original(team, plan))
        else:
            steps = CompiledLockstep.steps
            patch.setattr(CompiledLockstep, "steps", lambda self: (
                (result := steps(self)), learned.extend(result[1].tolist()))[0])
        train_grid(config, [(2, 0), (3, 1)], mixed, progress=False, resume=True, loop=loop)
    assert [True, False] in learned  # the resumed run learned while the fresh one did not yet
    for (n, seed), out in alone.items():
        for name in ("metrics.csv", "networks.pt"):
            together, by_itself = run_dir(mixed, n, seed) / name, run_dir(out, n, seed) / name
            assert together.read_bytes() == by_itself.read_bytes(), (n, name)
