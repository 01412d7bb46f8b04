"""Tests of :mod:`envs.render`: rgb_array pictures, the render-mode check and the trajectory figure."""

from __future__ import annotations

import numpy as np
import pytest

from envs import uav_confrontation_v0
from envs.render import Renderer, cone_mesh, trajectory_figure


def _random_steps(env, n_steps: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(n_steps):
        if not env.agents:
            break
        actions = rng.uniform(-1.0, 1.0, (len(env.agents), 3))
        env.step(dict(zip(env.agents, actions)))


def test_rgb_array_after_reset_and_steps():
    env = uav_confrontation_v0.parallel_env(render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    assert isinstance(first, np.ndarray)
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    assert first.shape[0] > 100 and first.shape[1] > 100
    assert len(np.unique(first.reshape(-1, 3), axis=0)) > 10  # not one colour
    _random_steps(env, 20)
    later = env.render()
    assert later.shape == first.shape and later.dtype == np.uint8
    assert np.any(later != first)
    again = env.render()  # the figure is reused; the same state gives the same picture
    assert np.array_equal(again, later)
    env.close()


def test_render_without_mode_raises():
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.render()


def test_trajectory_figure_saves_png(tmp_path):
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=3)
    _random_steps(env, 5000, seed=3)  # a full episode: some reach, some are destroyed
    world = env.unwrapped.world
    fig = trajectory_figure(world, env.trails, title="trajectories")
    path = tmp_path / "trajectories.png"
    fig.savefig(path)
    assert path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_renderer_direct_and_cone_geometry():
    env = uav_confrontation_v0.parallel_env()
    env.reset(seed=0)
    renderer = Renderer(env.config, human=False)
    image = renderer.draw(env.unwrapped.world, env.trails)
    assert image.dtype == np.uint8 and image.shape[2] == 3
    renderer.close()
    # cone rim points lie at the detection radius, at the half-angle from the axis
    apex, axis = np.array([1.0, 2.0, 0.5]), np.array([0.0, 1.0, 0.0])
    x, y, z = cone_mesh(apex, axis, 0.4, np.deg2rad(30.0))
    rim = np.stack((x[-1], y[-1], z[-1]), axis=-1) - apex
    assert np.allclose(np.linalg.norm(rim, axis=-1), 0.4)
    assert np.allclose(rim @ axis / 0.4, np.cos(np.deg2rad(30.0)))
    assert np.allclose(np.stack((x[0], y[0], z[0]), axis=-1), apex)
