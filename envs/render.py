"""Matplotlib 3D pictures of the arena: the env's ``render()`` and the paper's trajectory figure.

:func:`trajectory_figure` draws one scene (cylinders, drones, targets, trails, detection cones) into a
new :class:`matplotlib.figure.Figure` on the Agg canvas, without pyplot, so it works headless and leaks
no figure; ``fig.savefig(path)`` writes it (the paper's Figure 3: who reached the target is marked with a
star at the target, who was destroyed with an ``x``). :class:`Renderer` keeps one figure across calls
and redraws the same scene into it: ``rgb_array`` returns an ``(H, W, 3)`` uint8 picture, ``human``
shows a pyplot window.

Marker legend: coloured dot = live drone (red / blue team), ``x`` = destroyed, star at the target =
reached it, square = stopped at L_max, small hollow circle = a drone's target, line = flown trail,
translucent cone = detection cone (radius ``detect_radius``, half-angle ``detect_angle_deg / 2``) of a
live, active drone.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

TEAM_COLOURS = ("tab:red", "tab:blue")
OBSTACLE_COLOUR = "0.55"
FIGSIZE = (6.4, 4.8)
DPI = 100
_CYLINDER_MESH = (24, 2)  # (around, along z)
_CONE_MESH = (16, 3)  # (around, apex -> rim)
_MAX_TRAIL_POINTS = 600  # longer trails are subsampled for drawing (end points kept)


# ---------------------------------------------------------------------------------------------- geometry
def _cylinder_mesh(centre: np.ndarray, radius: float, height: float, n_around: int = _CYLINDER_MESH[0]):
    """Side surface of a vertical cylinder standing on z = 0 (``centre`` is its middle, z0 = H/2)."""
    phi = np.linspace(0.0, 2.0 * np.pi, n_around + 1)
    z = np.array([0.0, height])
    phi_grid, z_grid = np.meshgrid(phi, z)
    x = centre[0] + radius * np.cos(phi_grid)
    y = centre[1] + radius * np.sin(phi_grid)
    return x, y, z_grid


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit vector ``axis`` and to each other."""
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    return u, v


def cone_mesh(apex: np.ndarray, axis: np.ndarray, radius: float, half_angle_rad: float,
              n_around: int = _CONE_MESH[0], n_radial: int = _CONE_MESH[1]):
    """Surface of the detection cone: slant length ``radius``, half-angle ``half_angle_rad`` about ``axis``.

    Returns ``(x, y, z)`` grids of shape ``(n_radial + 1, n_around + 1)`` from the apex to the rim.
    """
    axis = np.asarray(axis, dtype=float)
    norm = np.linalg.norm(axis)
    axis = axis / norm if norm > 0 else np.array([1.0, 0.0, 0.0])
    u, v = _orthonormal_basis(axis)
    phi = np.linspace(0.0, 2.0 * np.pi, n_around + 1)
    s = np.linspace(0.0, radius, n_radial + 1)
    rim = (np.cos(half_angle_rad) * axis[None, :]
           + np.sin(half_angle_rad) * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v))  # (A, 3)
    points = apex[None, None, :] + s[:, None, None] * rim[None, :, :]  # (R, A, 3)
    return points[..., 0], points[..., 1], points[..., 2]


# ---------------------------------------------------------------------------------------------- drawing
def _stack_trails(trails: Sequence[np.ndarray], n: int) -> np.ndarray:
    if len(trails) == 0:
        return np.zeros((0, n, 3))
    path = np.asarray(trails, dtype=float).reshape(len(trails), n, 3)
    if len(path) > _MAX_TRAIL_POINTS:
        keep = np.unique(np.linspace(0, len(path) - 1, _MAX_TRAIL_POINTS).round().astype(int))
        path = path[keep]
    return path


def _draw_scene(ax, world, trails: Sequence[np.ndarray], title: str | None, cones: bool, legend: bool) -> None:
    """Draw one picture of ``world`` into the 3D axes ``ax`` (shared by the figure and the renderer)."""
    cfg = world.config
    positions = np.asarray(world.positions)
    facing = np.asarray(world.facing)
    alive = np.asarray(world.alive, dtype=bool)
    done = np.asarray(world.done, dtype=bool)
    reached = np.asarray(world.reached, dtype=bool)
    team = np.asarray(world.team_index)
    targets = np.asarray(world.targets)
    n = positions.shape[0]
    colours = [TEAM_COLOURS[int(t)] for t in team]

    # cylinders
    for centre in np.asarray(world.obstacle_centres):
        x, y, z = _cylinder_mesh(centre, cfg.obstacle_radius, cfg.obstacle_height)
        ax.plot_surface(x, y, z, color=OBSTACLE_COLOUR, alpha=0.45, linewidth=0, shade=True)
        ax.plot(x[1], y[1], z[1], color="0.35", linewidth=0.8)  # top rim

    # targets
    for i in range(n):
        ax.scatter(*targets[i], s=18, facecolors="none", edgecolors=colours[i], linewidths=0.8, depthshade=False)

    # trails
    path = _stack_trails(trails, n)
    if len(path) > 1:
        for i in range(n):
            ax.plot(path[:, i, 0], path[:, i, 1], path[:, i, 2], color=colours[i], linewidth=1.0, alpha=0.8)

    # drones
    active = alive & ~done
    exhausted = alive & done & ~reached
    for i in range(n):
        p = positions[i]
        if not alive[i]:
            ax.scatter(*p, marker="x", s=60, color=colours[i], linewidths=2.0, depthshade=False)
        elif reached[i]:
            ax.scatter(*targets[i], marker="*", s=140, color=colours[i], edgecolors="k", linewidths=0.5,
                       depthshade=False)
        elif exhausted[i]:
            ax.scatter(*p, marker="s", s=36, color=colours[i], edgecolors="k", linewidths=0.5, depthshade=False)
        else:
            ax.scatter(*p, marker="o", s=28, color=colours[i], edgecolors="k", linewidths=0.4, depthshade=False)

    # detection cones of live, active drones
    if cones:
        half = np.deg2rad(cfg.detect_angle_deg / 2.0)
        for i in np.flatnonzero(active):
            x, y, z = cone_mesh(positions[i], facing[i], cfg.detect_radius, half)
            ax.plot_surface(x, y, z, color=colours[i], alpha=0.18, linewidth=0, shade=False)
            ax.plot(x[-1], y[-1], z[-1], color=colours[i], linewidth=0.5, alpha=0.6)  # rim

    ax.set_xlim(0.0, cfg.arena_x)
    ax.set_ylim(0.0, cfg.arena_y)
    ax.set_zlim(0.0, cfg.z_max)
    ax.set_box_aspect((cfg.arena_x, cfg.arena_y, max(cfg.z_max, 0.25 * cfg.arena_y)), zoom=1.05)
    ax.zaxis.set_major_locator(MaxNLocator(nbins=3))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=35.0, azim=-60.0)
    if title is not None:
        ax.set_title(title)
    if legend:
        handles = [
            Line2D([], [], color=TEAM_COLOURS[0], marker="o", linestyle="-", label="red"),
            Line2D([], [], color=TEAM_COLOURS[1], marker="o", linestyle="-", label="blue"),
            Line2D([], [], color="k", marker="*", linestyle="none", markersize=9, label="reached target"),
            Line2D([], [], color="k", marker="x", linestyle="none", label="destroyed"),
            Line2D([], [], color="k", marker="o", markerfacecolor="none", linestyle="none", markersize=5,
                   label="target"),
        ]
        if exhausted.any():
            handles.append(Line2D([], [], color="k", marker="s", linestyle="none", label="stopped at L_max"))
        ax.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.7)


def _default_title(world) -> str:
    alive = np.asarray(world.alive, dtype=bool)
    team = np.asarray(world.team_index)
    counts = ", ".join(f"{name} {int(alive[team == t].sum())} alive" for t, name in enumerate(("red", "blue")))
    return f"step {world.step_count}: {counts}"


def _new_figure(figsize=FIGSIZE, dpi=DPI) -> Figure:
    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def trajectory_figure(world, trails: Sequence[np.ndarray], title: str | None = None, *,
                      cones: bool = False, legend: bool = True, figsize=FIGSIZE, dpi: int = DPI) -> Figure:
    """A headless figure of the 3D trajectories (paper's Figure 3); save it with ``fig.savefig(path)``.

    :param world: an :class:`envs.world.World` (read only).
    :param trails: one ``(N, 3)`` position array per step so far (the env's ``trails``).
    :param title: axes title; ``None`` puts the step and the drones left alive per team.
    :param cones: also draw the detection cones of live, active drones.
    """
    fig = _new_figure(figsize, dpi)
    ax = fig.add_subplot(projection="3d")
    _draw_scene(ax, world, trails, _default_title(world) if title is None else title, cones, legend)
    fig.subplots_adjust(left=0.0, right=0.93, bottom=0.02, top=0.95)
    return fig


class Renderer:
    """Draws the env: ``rgb_array`` (headless Agg figure, returns pixels) or ``human`` (pyplot window)."""

    def __init__(self, config, human: bool = False):
        self.config = config
        self.human = bool(human)
        self._fig = None
        self._ax = None

    def _ensure_figure(self) -> None:
        if self._fig is not None:
            if not self.human:
                return
            import matplotlib.pyplot as plt

            if plt.fignum_exists(self._fig.number):
                return
        if self.human:
            import matplotlib.pyplot as plt

            plt.ion()
            self._fig = plt.figure(figsize=FIGSIZE, dpi=DPI)
        else:
            self._fig = _new_figure()
        self._fig.subplots_adjust(left=0.0, right=0.93, bottom=0.02, top=0.95)
        self._ax = self._fig.add_subplot(projection="3d")

    def draw(self, world, trails: Sequence[np.ndarray]) -> np.ndarray | None:
        """Redraw the scene; ``(H, W, 3)`` uint8 in ``rgb_array`` mode, ``None`` in ``human`` mode."""
        self._ensure_figure()
        ax = self._ax
        ax.cla()
        _draw_scene(ax, world, trails, _default_title(world), cones=True, legend=True)
        if self.human:
            import matplotlib.pyplot as plt

            self._fig.canvas.draw_idle()
            plt.pause(1e-3)
            return None
        self._fig.canvas.draw()
        return np.asarray(self._fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        if self._fig is not None and self.human:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
        self._fig = None
        self._ax = None


__all__ = ["Renderer", "trajectory_figure", "cone_mesh", "TEAM_COLOURS"]
