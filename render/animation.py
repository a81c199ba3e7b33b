"""A recording as frames, and frames as a GIF (or an MP4 where imageio-ffmpeg is installed)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from render.recording import Recording
from sim.atomic import atomic_path
from sim.scene import SceneRenderer, status_text

DEFAULT_FPS = 20.0  # frames per second of a written animation: 20 steps a second


def recording_frames(recording: Recording, scale: float = 1.0) -> list[np.ndarray]:
    """T + 1 frames (H, W, 3) uint8: the start pose, then the pose after each step.

    Frame t > 0 shows the agents where they pushed from in step t; frame 0
    shows them where they push first. The status line (step, team size,
    reward so far, and the outcome on the last frame) is always on: its
    step counter keeps consecutive frames distinct, which a GIF needs.
    """
    renderer = SceneRenderer(recording.scenario, scale, status=True)
    so_far = np.concatenate([[0.0], np.cumsum(recording.rewards)])
    frames = []
    for t in range(recording.steps + 1):
        regions = recording.regions[max(t - 1, 0)] if recording.steps else None
        extra = recording.outcome if t == recording.steps else ""
        status = status_text(t, recording.n_agents, so_far[t], extra)
        frames.append(renderer.frame(recording.poses[t], regions, status))
    return frames


def check_animation_path(path: str | os.PathLike) -> Path:
    """`path` if an animation can be written there: .gif, or .mp4 with imageio-ffmpeg installed."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ValueError(f"{path}: writing MP4 needs imageio-ffmpeg "
                         "(pip install imageio-ffmpeg); write a .gif instead")
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"{path}: expected a .gif or .mp4 file name, got {suffix or 'no suffix'!r}")
    return path


def write_animation(path: str | os.PathLike, frames: list[np.ndarray], fps: float = DEFAULT_FPS) -> Path:
    """Write frames to `path`: `.gif` (looping forever) or `.mp4` (needs imageio-ffmpeg).

    The file appears atomically (sim.atomic). A GIF holds every
    frame only if no two consecutive frames are identical, since Pillow's
    encoder merges those; this raises rather than write fewer frames.
    """
    path = check_animation_path(path)
    suffix = path.suffix.lower()
    if not fps > 0:
        raise ValueError(f"fps: expected > 0, got {fps!r}")
    if not frames:
        raise ValueError("frames: expected at least one frame, got none")
    if suffix == ".gif":
        for i in range(1, len(frames)):
            if np.array_equal(frames[i - 1], frames[i]):
                raise ValueError(f"frames {i - 1} and {i} are identical; a GIF would merge them")
        # imageio's Pillow plugin takes the frame duration in milliseconds; GIF
        # stores centiseconds, so fps that do not divide 100 are rounded (30 -> 30 ms).
        options = {"duration": 1000.0 / fps, "loop": 0}
    else:
        # imageio-ffmpeg would stretch 600 px wide frames to 608 (its default macro block is 16);
        # H.264 in yuv420p needs only even sides, which the scene's frames have.
        options = {"fps": fps, "plugin": "FFMPEG", "macro_block_size": 2}
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(frames), extension=suffix, **options)
    return path


def write_image(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write one (H, W, 3) uint8 image as PNG, atomically."""
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"{path}: expected a .png file name")
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, image, extension=".png")
    return path
