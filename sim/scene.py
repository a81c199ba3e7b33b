"""The paper's scene (Fig. 2) drawn offscreen with pygame: one pose -> one frame.

Dark background, white walls, a dotted white goal line, the goal as a white
dot with a "+", the obstacle as a red dot, the box in brown and each agent
as a green square at its push region; agents sharing a region stand side by
side, so their count shows. An optional status line sits in a strip below
the arena, so it never covers the scene.

The simulator's math frame (x right, y up [px]) becomes screen pixels in
one place, `ScreenTransform.to_screen`; everything else draws in the world
frame through it. Drawing needs no display: surfaces are offscreen, and only
`sim.window` ever initialises one. render/ draws recorded episodes with it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402 - the prompt variable must be set first

from sim.kernel import box_vertices  # noqa: E402
from sim.regions import PUSH_REGIONS, contact_points  # noqa: E402
from sim.scenario import Scenario  # noqa: E402

BACKGROUND = (24, 24, 32)
WALL = (255, 255, 255)
GOAL = (255, 255, 255)
OBSTACLE = (220, 30, 30)
BOX = (150, 95, 45)
BOX_EDGE = (95, 58, 25)
AGENT = (40, 200, 70)
STATUS_TEXT = (210, 210, 210)

WALL_WIDTH = 3  # [screen px]
AGENT_SIZE = 10.0  # [px] side of an agent square, world units
AGENT_GAP = 2.0  # [px] between agents that share a region
GOAL_DOT_RADIUS = 5.0  # [px]
GOAL_CROSS = 11.0  # [px] half length of the "+" arms
DASH = 8.0  # [px] dash and gap of the dotted goal line
STATUS_HEIGHT = 22  # [screen px] strip below the arena for the status line


@dataclass(frozen=True)
class ScreenTransform:
    """World [px, y up] -> screen [pixels, y down]: the one place the y axis flips."""

    arena_height: float
    scale: float = 1.0  # screen pixels per world px
    offset: tuple[int, int] = (0, 0)  # screen position of the arena's top-left corner

    def to_screen(self, points: np.ndarray) -> np.ndarray:
        """(..., 2) world points -> (..., 2) screen points (floats)."""
        points = np.asarray(points, dtype=np.float64)
        x = points[..., 0] * self.scale + self.offset[0]
        y = (self.arena_height - points[..., 1]) * self.scale + self.offset[1]
        return np.stack([x, y], axis=-1)

    def length(self, world: float) -> float:
        return world * self.scale


def arena_size(scenario: Scenario, scale: float = 1.0) -> tuple[int, int]:
    """(width, height) of the arena in screen pixels."""
    return round(scenario.arena.width * scale), round(scenario.arena.height * scale)


def agent_squares(scenario: Scenario, pose: np.ndarray, regions: np.ndarray) -> np.ndarray:
    """(n,) regions 1..6 -> (n, 4, 2) world corners of the agent squares.

    An agent stands just outside its contact point, behind the push. Agents
    of one region line up along the face: from the face centre outwards at
    the ends (a1, a4), from the corner towards the face centre at the corner
    regions (a2, a3, a5, a6), so each stays on the face it pushes.
    """
    regions = np.asarray(regions, dtype=np.int64)
    contacts = contact_points(scenario)
    pushes = PUSH_REGIONS[:, 2:]
    pitch = AGENT_SIZE + AGENT_GAP
    half = AGENT_SIZE / 2
    squares = np.zeros((len(regions), 4, 2))
    unit = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * half
    for region in np.unique(regions):
        members = np.flatnonzero(regions == region)
        k = region - 1
        contact, push = contacts[k], pushes[k]
        along = np.array([-push[1], push[0]])  # the face direction
        # Centre of the first square: one half-square behind the contact, against the push.
        base = contact - push * (half + AGENT_GAP / 2)
        if PUSH_REGIONS[k, 0] == 0.0:  # an end: spread about its centre
            slots = (np.arange(len(members)) - (len(members) - 1) / 2) * pitch
        else:  # a corner: line up from the corner towards the face centre
            towards_centre = -np.sign(contact @ along)
            slots = towards_centre * (half + np.arange(len(members)) * pitch)
        centres = base + slots[:, None] * along
        squares[members] = centres[:, None, :] + unit[None]
    # Box frame -> world.
    rad = np.deg2rad(pose[2])
    rot = np.array([[np.cos(rad), -np.sin(rad)], [np.sin(rad), np.cos(rad)]])
    return squares @ rot.T + pose[:2]


class SceneRenderer:
    """Draws the scene of one scenario; holds only drawing settings, never simulator state."""

    def __init__(self, scenario: Scenario, scale: float = 1.0, status: bool = True) -> None:
        self.scenario = scenario
        self.scale = scale
        self.status = status
        self.transform = ScreenTransform(scenario.arena.height, scale)
        self.size = arena_size(scenario, scale)
        self._font = None

    @property
    def frame_size(self) -> tuple[int, int]:
        """(width, height) of a frame in pixels, the status strip included."""
        width, height = self.size
        return width, height + (STATUS_HEIGHT if self.status else 0)

    def new_surface(self) -> pygame.Surface:
        surface = pygame.Surface(self.frame_size)
        surface.fill(BACKGROUND)
        return surface

    def _points(self, world: np.ndarray) -> list[tuple[float, float]]:
        return [tuple(p) for p in self.transform.to_screen(world)]

    def draw_static(self, surface: pygame.Surface) -> None:
        """Walls, goal line, goal and obstacles."""
        sc, t = self.scenario, self.transform
        w, h = sc.arena.width, sc.arena.height
        # Walls on the frame's edge are drawn half a wall width inside, so the whole line shows.
        inset = (WALL_WIDTH / 2) / self.scale
        for x0, y0, x1, y1 in sc.arena.walls:
            ends = np.clip(np.array([[x0, y0], [x1, y1]]), [inset, inset], [w - inset, h - inset])
            pygame.draw.line(surface, WALL, *self._points(ends), WALL_WIDTH)
        for dot in sc.arena.dots:
            pygame.draw.circle(surface, WALL, t.to_screen(dot), max(1.0, t.length(sc.arena.dot_radius)))
        # Dotted success line x = goal.success_x.
        y = 0.0
        while y < h:
            seg = np.array([[sc.goal.success_x, y], [sc.goal.success_x, min(y + DASH, h)]])
            pygame.draw.line(surface, GOAL, *self._points(seg), max(1, round(self.scale)))
            y += 2 * DASH
        goal = t.to_screen((sc.goal.x, sc.goal.y))
        pygame.draw.circle(surface, GOAL, goal, t.length(GOAL_DOT_RADIUS))
        arm = t.length(GOAL_CROSS)
        thick = max(1, round(2 * self.scale))
        pygame.draw.line(surface, GOAL, goal - (arm, 0), goal + (arm, 0), thick)
        pygame.draw.line(surface, GOAL, goal - (0, arm), goal + (0, arm), thick)
        for obstacle in sc.obstacles:
            pygame.draw.circle(surface, OBSTACLE, t.to_screen((obstacle.x, obstacle.y)),
                               t.length(obstacle.radius))

    def draw_box(self, surface: pygame.Surface, pose: np.ndarray,
                 color: tuple[int, ...] = BOX, edge: tuple[int, ...] | None = BOX_EDGE,
                 filled: bool = True, width: int = 2) -> None:
        corners = self._points(box_vertices(self.scenario, np.asarray(pose, dtype=np.float64)))
        if filled:
            pygame.draw.polygon(surface, color, corners)
            if edge is not None:
                pygame.draw.polygon(surface, edge, corners, 1)
        else:
            pygame.draw.polygon(surface, color, corners, width)

    def draw_agents(self, surface: pygame.Surface, pose: np.ndarray, regions: np.ndarray) -> None:
        for square in agent_squares(self.scenario, np.asarray(pose, dtype=np.float64), regions):
            pygame.draw.polygon(surface, AGENT, self._points(square))

    def draw_status(self, surface: pygame.Surface, text: str) -> None:
        if not self.status:
            return
        if self._font is None:
            pygame.font.init()
            self._font = pygame.font.Font(None, 20)
        image = self._font.render(text, True, STATUS_TEXT, BACKGROUND)
        surface.blit(image, (6, self.size[1] + (STATUS_HEIGHT - image.get_height()) // 2))

    def frame(self, pose: np.ndarray, regions: np.ndarray | None = None,
              status: str | None = None) -> np.ndarray:
        """One (H, W, 3) uint8 frame: the scene with the box at `pose` and its agents."""
        surface = self.new_surface()
        self.draw_static(surface)
        self.draw_box(surface, pose)
        if regions is not None and len(regions):
            self.draw_agents(surface, pose, regions)
        if status is not None:
            self.draw_status(surface, status)
        return surface_to_array(surface)


def status_text(step: int, n_agents: int, reward: float, extra: str = "") -> str:
    text = f"step {step}   agents {n_agents}   reward {reward:.1f}"
    return f"{text}   {extra}" if extra else text


def surface_to_array(surface: pygame.Surface) -> np.ndarray:
    """A surface as an (H, W, 3) uint8 array (pygame's own arrays are (W, H, 3))."""
    return np.ascontiguousarray(pygame.surfarray.array3d(surface).transpose(1, 0, 2), dtype=np.uint8)


def render_scene(scenario: Scenario, pose: np.ndarray, regions: np.ndarray | None = None,
                 status: str | None = None, scale: float = 1.0) -> np.ndarray:
    """One frame without keeping a renderer; the status strip only when `status` is given."""
    return SceneRenderer(scenario, scale, status=status is not None).frame(pose, regions, status)
