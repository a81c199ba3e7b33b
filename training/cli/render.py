"""`boxpush render`: roll out a team (trained or scripted), then write a GIF, a trace still, a gallery.

Rendering only reads recordings: the rollout runs first (training.studies.recordings,
or recordings are loaded from files), then render/ draws the pictures from
what was recorded. The command lives in training/, above render/ and agents/,
so render/ imports nothing but sim.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from render.animation import check_animation_path, recording_frames, write_animation, write_image
from render.failures import classify_all
from render.gallery import gallery_image
from render.recording import Recording
from render.trace import trace_image
from sim.atomic import check_writable_dir
from sim.batched import MAX_TEAM_SIZE
from training.config import MAX_SEED
from training.studies.recordings import (
    DEFAULT_AGENTS,
    load_recordings,
    rollout_world,
    rollouts,
    team_policy,
)

# Screen pixels per world px [assumed]: an animation holds every frame in memory, about
# 0.9 MB per frame at scale 1 (a 500-step episode: 0.45 GB), so at most 2.
SCALE_RANGE = (0.1, 2.0)
MAX_EPISODES = 100_000  # rollouts classified for --failures at once, in one batched env


def add_render_parser(commands: argparse._SubParsersAction) -> None:
    """Register `render` on the `boxpush` subcommands."""
    p = commands.add_parser(
        "render", help="render a rollout as a GIF, a motion-trace still and a failure gallery",
        description=__doc__)
    p.add_argument("run_dir", nargs="?", default=None,
                   help="a training run whose final networks act (greedy unless --noise)")
    p.add_argument("--policy", choices=["scripted", "search"], default=None,
                   help="render a planner's team instead of a run: scripted (the field team) or "
                        "search (agents.planners)")
    p.add_argument("--out", default=None, help="animation file, .gif (or .mp4 with imageio-ffmpeg)")
    p.add_argument("--trace", default=None, help="motion-trace still (Fig. 9), .png")
    p.add_argument("--failures", default=None,
                   help="failure gallery (Fig. 8), .png: one trace per failure class")
    p.add_argument("--agents", type=int, default=None,
                   help=f"team size (default: the run's, or {DEFAULT_AGENTS} for --policy scripted)")
    p.add_argument("--noise", type=float, default=0.0,
                   help="probability that an agent acts at random (default 0: greedy)")
    p.add_argument("--seed", type=int, default=0, help="seed of the action noise (default 0)")
    p.add_argument("--physics", default=None, choices=["kinematic", "pymunk"],
                   help="dynamics (default: the run's, from its config.json; kinematic for scripted)")
    p.add_argument("--scenario", default=None, metavar="NAME|PATH",
                   help="the world (default: the run's, from its config.json; paper for scripted)")
    p.add_argument("--episodes", type=int, default=200,
                   help="rollouts classified for --failures (default 200)")
    p.add_argument("--recordings", default=None,
                   help="classify the .npz recordings in this folder for --failures instead of rolling out")
    p.add_argument("--recording", default=None,
                   help="draw --out/--trace from this saved recording (.npz) instead of a rollout")
    p.add_argument("--save-recording", default=None,
                   help="also save the rendered episode as a recording (.npz)")
    p.add_argument("--every", type=int, default=5, help="trace: a box outline every N steps (default 5)")
    p.add_argument("--fps", type=float, default=20.0, help="animation frames per second (default 20)")
    p.add_argument("--scale", type=float, default=1.0, help="screen pixels per world px (default 1)")
    p.set_defaults(run=render_main)


def check_render_args(args: argparse.Namespace) -> None:
    """Every flag and path of `render`, before any rollout; a ValueError naming the flag."""
    if not (args.out or args.trace or args.failures):
        raise ValueError("nothing to write: give --out, --trace and/or --failures")
    for name, lo, hi in (("episodes", 1, MAX_EPISODES), ("every", 1, 10**6), ("seed", 0, MAX_SEED)):
        if not lo <= getattr(args, name) <= hi:
            raise ValueError(f"--{name}: expected an integer in {lo}..{hi}, got {getattr(args, name)}")
    if args.agents is not None and not 1 <= args.agents <= MAX_TEAM_SIZE:
        raise ValueError(f"--agents: expected a team size in 1..{MAX_TEAM_SIZE}, got {args.agents}")
    lo, hi = SCALE_RANGE
    if not lo <= args.scale <= hi:  # also refuses NaN
        raise ValueError(f"--scale: expected screen pixels per world px in [{lo:g}, {hi:g}], "
                         f"got {args.scale:g}")
    if not 0.0 <= args.noise <= 1.0:
        raise ValueError(f"--noise: expected a probability in [0, 1], got {args.noise:g}")
    if not 0.1 <= args.fps <= 100.0:
        raise ValueError(f"--fps: expected frames per second in [0.1, 100], got {args.fps:g}")
    if args.out:
        check_animation_path(args.out)
    for flag in ("out", "trace", "failures", "save_recording"):
        path = getattr(args, flag)
        if path is not None:
            name = "--" + flag.replace("_", "-")
            if Path(path).is_dir():
                raise ValueError(f"{name}: {path} is a directory, expected a file name")
            check_writable_dir(Path(path).parent, name)
    for flag, want_dir in (("recording", False), ("recordings", True)):
        path = getattr(args, flag)
        if path is not None and not (Path(path).is_dir() if want_dir else Path(path).is_file()):
            raise ValueError(f"--{flag}: {path} is not {'a directory' if want_dir else 'a file'}")


def render_main(args: argparse.Namespace) -> int:
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    check_render_args(args)
    physics, scenario = rollout_world(args.run_dir, args.policy, args.physics, args.scenario)
    meta = {"policy": args.policy or str(args.run_dir), "noise": args.noise, "seed": args.seed,
            "physics": physics, "scenario": scenario.name}
    needs_rollout = (args.out or args.trace) and not args.recording
    if needs_rollout or (args.failures and not args.recordings):
        policy, n_agents = team_policy(args.policy, args.run_dir, args.agents, scenario)
    if args.out or args.trace:
        recording = (Recording.load(args.recording) if args.recording else
                     rollouts(policy, n_agents, 1, physics, scenario, args.noise, args.seed, meta)[0])
        print(f"episode: {recording.n_agents} agents, {recording.steps} steps, {recording.outcome}, "
              f"return {recording.episode_return:.1f}")
        if args.save_recording:
            print(f"wrote {recording.save(args.save_recording)}")
        if args.out:
            path = write_animation(args.out, recording_frames(recording, args.scale), args.fps)
            print(f"wrote {path} ({recording.steps + 1} frames at {args.fps:g} fps)")
        if args.trace:
            print(f"wrote {write_image(args.trace, trace_image(recording, args.every, args.scale))}")
    if args.failures:
        recordings = (load_recordings(args.recordings) if args.recordings else
                      rollouts(policy, n_agents, args.episodes, physics, scenario, args.noise, args.seed, meta))
        counts = ", ".join(f"{name} {len(group)}" for name, group in classify_all(recordings).items())
        print(f"failures of {len(recordings)} episodes: {counts}")
        gallery = gallery_image(recordings, scale=0.5 * args.scale, every=args.every)
        print(f"wrote {write_image(args.failures, gallery)}")
    return 0
