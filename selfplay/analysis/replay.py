"""Replays: play one match between any two policy snapshots (or scripted teams) and write it as an animated GIF
or MP4; for a scenario other than the UAVs also as a PNG, and always with its trajectory (``.npz``).

Usage::

    python -m selfplay.analysis.replay RED_SNAPSHOT BLUE_SNAPSHOT --out match.gif [--run-dir DIR] [--scenario NAME]
                              [--env key=value] [--trajectory match.npz] [--seed N] [--noise SIGMA] [--fps F]
                              [--every N]

``RED_SNAPSHOT`` / ``BLUE_SNAPSHOT`` are ``.safetensors`` policy snapshots (a league run's
``snapshots/<team>/round_XXX.safetensors``, :mod:`selfplay.teamview.snapshots`) or scripted team names
(:func:`selfplay.teamview.opponents.scripted_names`); the first plays the scenario's first team (red for the
UAVs), the second its second team (blue). Loading them reads no pickle; an older ``.zip`` snapshot is refused
with a pointer to ``python -m selfplay.teamview.snapshots export ... --trust``. The scenario and its env config
come from ``--run-dir``'s ``config.json`` (``scenario``, ``env_resolved``); without ``--run-dir``, from the run
directory the first snapshot (else the second) lies in (``RUN/snapshots/<team>/round_XXX.safetensors``) if it
has a ``config.json``, else ``--scenario`` (default ``uav_confrontation_v0``) with its default env config.
``--scenario`` must agree with the run's. ``--env key=value`` overrides apply on top (a field of
:class:`envs.config.UAVConfig` for the UAVs; another scenario's env keyword, the value read as JSON). The
default ``--seed`` is :func:`episode_seed` of the run's seed (0 without a run), so a replay of a UAV run's
last-round snapshots shows the very episode of the report's Figure 3.

The episode is played as the league evaluates (:func:`selfplay.teamview.match.play_episode`): the first team's
team view with the second's frozen policy inside, both acting with Gaussian noise of std ``--noise`` (default 0 =
deterministic); the env (the UAVs' hits too) draws from its generator seeded by ``--seed``, and every other
stream derives from it (the noise, ``derive_seed(seed, 0)`` / ``(seed, 1)``; a scripted random team,
``(seed, 2)`` / ``(seed, 3)``, reseeded by the team view at reset where it is not under noise), so one seed
gives one episode.

The UAV confrontation: frames are drawn with :class:`envs.render.Renderer` (``rgb_array``) after the reset,
every ``--every`` steps and at the last step (default ``--every``: one frame per step up to 300 steps of
``max_steps``, fewer beyond); ``--out`` is a ``.gif`` or ``.mp4``.

Any other registered scenario (:mod:`selfplay.scenarios`; it needs a ``positions(env)`` hook, which the mpe2
scenarios have): a snapshot plays only the team it was trained as (teams may differ in size), the scripted
teams are ``idle`` and ``random`` (``pursuit`` / ``evade`` fly drones). The episode is recorded (every agent's
and landmark's position after the reset and after every step, both teams' per-step rewards and actions, the
scenario's facts: :func:`save_trajectory` lists the arrays) and written to ``--trajectory`` (default:
``--out`` with the suffix ``.npz``); :class:`TrajectoryRenderer` draws it with matplotlib (agents with their
trails in their team's colour, landmarks grey) as a ``.gif``, an ``.mp4`` or, for ``.png``, the last frame
alone (default ``--every``: one frame per step up to 300 steps).

Both animation formats are written with imageio: GIF through its Pillow plugin, MP4 (H.264) through its FFMPEG
plugin, which runs the ffmpeg binary of the ``imageio-ffmpeg`` package. Every file is written to a temporary
name and renamed, so a failed replay leaves nothing behind.

Bad input (a missing, truncated, changed or ``.zip`` snapshot, an unknown extension, an unknown scenario, one
without a ``positions`` hook, a scripted team or snapshot that does not fit the scenario or its side, a
``--scenario`` other than the run's, MP4 without ffmpeg) is a one-line error with exit status 2.

:func:`record_match` plays and records one match (:mod:`selfplay.analysis.figures` uses it for Figure 3);
:func:`write_replay` writes the files, :func:`load_trajectory` reads a trajectory back.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from envs.config import UAVConfig, parse_env_overrides
from selfplay.scenarios import DEFAULT_SCENARIO, Scenario

__all__ = ["ReplayError", "record_match", "episode_seed", "load_run_env", "find_ffmpeg", "write_replay",
           "TrajectoryRenderer", "save_trajectory", "load_trajectory", "main"]

FORMATS = (".gif", ".mp4")
SCENARIO_FORMATS = (".gif", ".mp4", ".png")
"""What the replay of a scenario other than the UAVs writes: an animation, or the last frame as a picture."""
REPLAY_PURPOSE = 100
"""Purpose index of :func:`selfplay.league.derive_seed` for replay / Figure 3 episodes (the league's own
streams use 0-3)."""
MAX_AUTO_FRAMES = 300


class ReplayError(ValueError):
    """A bad replay request (exit status 2)."""


def episode_seed(run_seed: int) -> int:
    """The episode seed of a run's Figure 3 replay (and the replay CLI's default with a run)."""
    from selfplay.league import derive_seed

    return derive_seed(int(run_seed), REPLAY_PURPOSE)


# ---------------------------------------------------------------------------------------------- inputs
def _as_config(env_config: UAVConfig | Mapping[str, Any] | None) -> UAVConfig:
    if env_config is None:
        return UAVConfig()
    if isinstance(env_config, UAVConfig):
        return env_config
    try:
        return UAVConfig.from_dict(dict(env_config))
    except (TypeError, ValueError) as exc:
        raise ReplayError(f"bad env config: {exc}") from exc


def _player(spec: Any, team: str, scenario: Scenario, action_dim: int, config: Any = None,
            seed: int | None = None, layout: Any = None):
    """A player for ``team`` from a spec (:func:`selfplay.teamview.match.resolve_player`); bad input is a
    :class:`ReplayError` naming the team."""
    from selfplay.teamview.match import load_player, resolve_player

    from selfplay.teamview.opponents import is_scripted_name

    scripted = is_scripted_name(spec)
    try:
        return resolve_player(spec if scripted else load_player(spec), action_dim, scenario=scenario, config=config,
                              seed=seed, team=team, layout=layout)
    except (ValueError, OSError) as exc:
        raise ReplayError(f"{team} team {spec!r}: {exc}" if scripted else f"{team} snapshot: {exc}") from exc


def _check_fits(player: Any, team: str, side: Any) -> None:
    from selfplay.teamview.match import check_fits

    try:
        check_fits(player, team, side)
    except ValueError as exc:
        raise ReplayError(f"{exc}: take the env config from the snapshot's run (--run-dir) or fix --env") from exc


def load_run_env(run_dir: str | os.PathLike[str]) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(env_resolved, config)`` of a league run directory's ``config.json``.

    :raises ReplayError: if the folder holds no readable ``config.json`` with ``env_resolved``.
    """
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ReplayError(f"run directory {str(run_dir)!r} has no config.json")
    try:
        config = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ReplayError(f"{str(path)!r} is unreadable: {exc}") from exc
    if not isinstance(config, dict) or not isinstance(config.get("env_resolved"), dict):
        raise ReplayError(f"{str(path)!r} has no env_resolved (not a league run?)")
    return dict(config["env_resolved"]), config


# ---------------------------------------------------------------------------------------------- scenarios
def _as_scenario(scenario: str | Scenario) -> Scenario:
    from selfplay import scenarios

    try:
        return scenarios.get(scenario)
    except ValueError as exc:
        raise ReplayError(str(exc)) from None


class _ActionRecorder:
    """Passes an opponent's actions through unchanged and keeps the last one (for the trajectory)."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.last: np.ndarray | None = None

    def seed(self, seed: int | None) -> None:
        if hasattr(self.inner, "seed"):  # the team view reseeds a random or noisy opponent at reset
            self.inner.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = self.inner.predict(observation, state, episode_start, deterministic=deterministic)
        self.last = np.array(action, dtype=np.float32)
        return action, state


def _positions(scenario: Scenario, env, entities: list[str] | None) -> tuple[list[str], np.ndarray]:
    """(entity names, ``(E, D)`` positions) from the scenario's ``positions`` hook; an entity missing later
    is NaN."""
    try:
        raw = scenario.positions(env)
        found = {str(k): np.asarray(v, dtype=np.float64).reshape(-1) for k, v in dict(raw).items()}
    except (TypeError, ValueError) as exc:
        raise ReplayError(f"scenario {scenario.name!r}: positions(env) must return {{name: coordinates}}: "
                          f"{exc}") from exc
    dims = {v.size for v in found.values()}
    if not found or len(dims) != 1 or min(dims) < 2:
        raise ReplayError(f"scenario {scenario.name!r}: positions(env) must give every entity the same number "
                          f"(2 or more) of coordinates, got {sorted(dims)}")
    names = list(found) if entities is None else entities
    dim = dims.pop()
    return names, np.array([found.get(name, np.full(dim, np.nan)) for name in names])


def _play_recorded(first_spec: Any, second_spec: Any, scenario: Scenario, env_config: Any, seed: int, noise: float,
                   record: bool, positions: bool, on_step: Callable | None = None) -> tuple[Any, dict[str, Any]]:
    """One episode through the team view's loop (:func:`selfplay.teamview.match.play_episode`), recorded:
    (the :class:`~selfplay.teamview.match.MatchResult`, the trajectory parts and the env at the end)."""
    from selfplay.league import derive_seed
    from selfplay.teamview.match import play_episode, team_env
    from selfplay.teamview.opponents import NoisyTeam

    first_team, second_team = scenario.teams
    try:
        env = team_env(first_team, scenario, env_config)
    except (TypeError, ValueError) as exc:
        raise ReplayError(f"scenario {scenario.name!r}: bad env config {env_config!r}: {exc}") from exc
    first = _player(first_spec, first_team, scenario, int(env.action_space.shape[0]), env.config,
                    seed=derive_seed(seed, 2), layout=env.game.layouts[first_team])
    # a random second team is reseeded by TeamEnv.reset, but not through the noise wrapper: seed it here too
    second = _player(second_spec, second_team, scenario, int(env.enemy_action_dim), env.config,
                     seed=derive_seed(seed, 3), layout=env.game.layouts[second_team])
    _check_fits(first, first_team, env)
    _check_fits(second, second_team, env.enemy_view())
    if noise > 0:
        first = NoisyTeam(first, float(noise), seed=derive_seed(seed, 0))
        second = NoisyTeam(second, float(noise), seed=derive_seed(seed, 1))  # TeamEnv.reset reseeds it
    recorder = _ActionRecorder(second)
    parts: dict[str, Any] = {"entities": [], "trail": [], "rewards": [],
                             "actions": {first_team: [], second_team: []}}
    keep = record or positions

    def step(env, action, done) -> None:
        if action is None:  # after the reset
            if positions:
                parts["entities"], where = _positions(scenario, env.parallel_env, None)
                parts["trail"].append(where)
        elif keep:
            parts["rewards"].append((float(env.last_team_rewards[first_team]),
                                     float(env.last_team_rewards[second_team])))
            parts["actions"][first_team].append(np.array(action, dtype=np.float32))
            parts["actions"][second_team].append(recorder.last)
            if positions:
                parts["trail"].append(_positions(scenario, env.parallel_env, parts["entities"])[1])
        if on_step is not None:
            on_step(env, action, done)

    try:
        result = play_episode(env, first, recorder, int(seed), noise=noise, on_step=step)
    except BaseException:
        env.close()
        raise
    return result, {**parts, "env": env}


def _play_scenario(first_spec: Any, second_spec: Any, scenario: Scenario, env_config: Mapping[str, Any] | None,
                   seed: int, noise: float, record: bool, positions: bool) -> dict[str, Any]:
    """One recorded episode of a scenario other than the UAVs (:func:`record_match`)."""
    result, parts = _play_recorded(first_spec, second_spec, scenario, dict(env_config or {}), seed, noise, record,
                                   positions)
    env = parts.pop("env")
    first_team, second_team = scenario.teams
    trajectory = None
    if record or positions:
        agents = set(env.parallel_env.possible_agents)
        entities = parts["entities"]
        trajectory = {
            "scenario": scenario.name, "teams": scenario.teams, "entities": entities,
            "entity_team": [scenario.team_of(e) if e in agents else "" for e in entities],
            "positions": np.stack(parts["trail"]) if positions else None,
            "rewards": np.array(parts["rewards"], dtype=np.float64).reshape(result.steps, 2),
            "actions": {team: np.stack(a).astype(np.float32) for team, a in parts["actions"].items()},
            "facts": dict(result.facts), "winner": result.winner, "seed": int(seed), "noise": float(noise),
            "steps": result.steps}
    env.close()
    return {"scenario": scenario.name, "teams": scenario.teams, "rewards": dict(result.rewards),
            "winner": result.winner, "steps": result.steps, **result.facts, "facts": dict(result.facts),
            "seed": int(seed), "noise": float(noise), "trajectory": trajectory}


class TrajectoryRenderer:
    """Draws a recorded trajectory (:func:`record_match`'s ``result["trajectory"]`` of a scenario with a
    ``positions`` hook) with matplotlib: the first two coordinates of every entity, each agent with its trail
    so far in its team's colour (first team red, second blue), other entities as grey squares, the step and
    both teams' rewards so far in the title. Every frame has the same size and the same axes (the whole
    episode's extent), so frames make an animation.

    :raises ReplayError: for a trajectory without positions.
    """

    TEAM_COLOURS = ("tab:red", "tab:blue")

    def __init__(self, trajectory: Mapping[str, Any], size_inches: float = 5.0, dpi: int = 96):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        positions = trajectory.get("positions")
        if positions is None:
            raise ReplayError(f"the trajectory of scenario {trajectory.get('scenario')!r} has no positions (its "
                              "scenario has no positions hook)")
        self.trajectory = trajectory
        self.xy = np.asarray(positions, dtype=np.float64)[..., :2]
        finite = self.xy[np.isfinite(self.xy).all(axis=-1)]
        low, high = finite.min(axis=0), finite.max(axis=0)
        centre, half = (low + high) / 2.0, max(float((high - low).max()) / 2.0, 1e-3) * 1.12
        self.limits = (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)
        self.figure = Figure(figsize=(size_inches, size_inches), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.figure)
        self.axes = self.figure.add_subplot(1, 1, 1)
        self.cumulative = np.vstack((np.zeros((1, 2)), np.cumsum(np.asarray(trajectory["rewards"]), axis=0)))

    @property
    def steps(self) -> int:
        return int(self.xy.shape[0] - 1)

    def draw(self, step: int) -> np.ndarray:
        """The ``(H, W, 3)`` uint8 picture after ``step`` steps (0 = the reset)."""
        teams = tuple(self.trajectory["teams"])
        ax = self.axes
        ax.clear()
        ax.set_xlim(*self.limits[0])
        ax.set_ylim(*self.limits[1])
        ax.set_aspect("equal")
        labelled = set()
        for k, (name, team) in enumerate(zip(self.trajectory["entities"], self.trajectory["entity_team"])):
            here = self.xy[step, k]
            if team in teams:
                colour = self.TEAM_COLOURS[teams.index(team)]
                path = self.xy[: step + 1, k]
                ax.plot(path[:, 0], path[:, 1], color=colour, lw=1.0, alpha=0.6)
                label = None if team in labelled else team
                labelled.add(team)
                ax.plot(*here, "o", color=colour, ms=8, label=label)
            else:
                label = None if "" in labelled else "other"
                labelled.add("")
                ax.plot(*here, "s", color="0.55", ms=11, label=label)
        score = "   ".join(f"{team} {self.cumulative[step, i]:+.1f}" for i, team in enumerate(teams))
        ax.set_title(f"{self.trajectory['scenario']}: step {step}/{self.steps}\n{score}", fontsize=9)
        ax.legend(fontsize=7, loc="upper right", framealpha=0.6)
        self.canvas.draw()
        return np.array(self.canvas.buffer_rgba())[..., :3]

    def frame_steps(self, every: int) -> list[int]:
        """The steps drawn with a frame every ``every`` steps: 0, every, 2 every, ..., and the last."""
        steps = list(range(0, self.steps + 1, every))
        return steps if steps[-1] == self.steps else steps + [self.steps]


def save_trajectory(path: str | os.PathLike[str], trajectory: Mapping[str, Any]) -> None:
    """Write a recorded trajectory as an ``.npz`` (no pickled objects; :func:`load_trajectory` reads it back).

    Arrays: ``scenario``, ``teams`` (2), ``entities`` (E), ``entity_team`` (E; "" for a non-agent),
    ``positions`` (T + 1, E, D: after the reset and after every step), ``rewards`` (T, 2: both teams'
    rewards of every step, in ``teams`` order), ``actions_<team>`` (T, the team's action length: the
    actions in [-1, 1] as the policies gave them, noise included), ``fact_names`` / ``fact_values`` (the
    scenario's facts of the episode), ``winner``, ``seed``, ``noise``, ``steps``.
    """
    if trajectory.get("positions") is None:
        raise ReplayError(f"the trajectory of scenario {trajectory.get('scenario')!r} has no positions")
    teams = tuple(trajectory["teams"])
    arrays = {
        "scenario": np.array(trajectory["scenario"]), "teams": np.array(teams),
        "entities": np.array(list(trajectory["entities"]), dtype=str),
        "entity_team": np.array(list(trajectory["entity_team"]), dtype=str),
        "positions": np.asarray(trajectory["positions"], dtype=np.float64),
        "rewards": np.asarray(trajectory["rewards"], dtype=np.float64),
        **{f"actions_{team}": np.asarray(trajectory["actions"][team], dtype=np.float32) for team in teams},
        "fact_names": np.array(list(trajectory["facts"]), dtype=str),
        "fact_values": np.array([float(v) for v in trajectory["facts"].values()], dtype=np.float64),
        "winner": np.array(trajectory["winner"]), "seed": np.array(int(trajectory["seed"])),
        "noise": np.array(float(trajectory["noise"])), "steps": np.array(int(trajectory["steps"]))}
    with open(path, "wb") as handle:
        np.savez(handle, **arrays)


def load_trajectory(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A trajectory written by :func:`save_trajectory`, in the form :func:`record_match` records it.

    :raises ReplayError: for a file that is not such a trajectory.
    """
    try:
        with np.load(path, allow_pickle=False) as data:
            teams = tuple(str(t) for t in data["teams"])
            return {
                "scenario": str(data["scenario"]), "teams": teams,
                "entities": [str(e) for e in data["entities"]],
                "entity_team": [str(t) for t in data["entity_team"]],
                "positions": data["positions"], "rewards": data["rewards"],
                "actions": {team: data[f"actions_{team}"] for team in teams},
                "facts": {str(k): float(v) for k, v in zip(data["fact_names"], data["fact_values"])},
                "winner": str(data["winner"]), "seed": int(data["seed"]), "noise": float(data["noise"]),
                "steps": int(data["steps"])}
    except (OSError, ValueError, KeyError) as exc:
        raise ReplayError(f"{str(path)!r} is not a replay trajectory: {exc}") from exc


# ---------------------------------------------------------------------------------------------- match
def _require_positions(scenario: Scenario) -> None:
    if scenario.positions is None:
        raise ReplayError(f"scenario {scenario.name!r} has no positions hook, so it cannot be replayed: register it "
                          "with Scenario(..., positions=...) (selfplay.scenarios.registry)")


def record_match(red_snapshot: Any, blue_snapshot: Any, env_config: UAVConfig | Mapping[str, Any] | None = None,
                 seed: int = 0, noise: float = 0.0, record: bool = True, *, render_every: int | None = None,
               on_frame: Callable[[np.ndarray], Any] | None = None,
               scenario: str | Scenario = DEFAULT_SCENARIO) -> dict[str, Any]:
    """Play one episode and record it: red's snapshot acts in :class:`~selfplay.teamview.team_env.TeamEnv` ("red"),
    blue's is the frozen opponent inside it, through the team view's episode loop
    (:func:`selfplay.teamview.match.play_episode`, the loop of the league's evaluation). For the plain result of a
    match, :func:`selfplay.teamview.match.play_match` is the entry point; this one adds the trails, frames and
    trajectories a replay draws.

    For another ``scenario`` (a registered name or :class:`~selfplay.scenarios.Scenario`), ``red_snapshot``
    plays its first team and ``blue_snapshot`` its second (``idle`` and ``random`` are the scripted teams that
    fit it), ``env_config`` is its env config (a mapping, a run's ``config["env_resolved"]``), and the
    result holds ``scenario``, ``teams``, ``rewards`` ``{team: reward}``, ``winner`` (a team or ``tie``),
    ``steps``, the scenario's facts (each by its column name, and all in ``facts``), ``seed``, ``noise``,
    ``trajectory`` (with ``record``: per-step positions from the scenario's ``positions`` hook, rewards and
    actions; see :func:`save_trajectory`; ``positions`` is ``None`` for a scenario without the hook),
    ``n_frames`` and (with ``render_every`` and no ``on_frame``) ``frames``, drawn by
    :class:`TrajectoryRenderer` after the episode (rendering needs the hook).

    :param red_snapshot, blue_snapshot: ``.safetensors`` snapshot paths, scripted team names (``"idle"``,
        ``"pursuit"``, ...), or policies with ``predict`` (e.g. :class:`~selfplay.teamview.opponents.FrozenPolicy`,
        :func:`selfplay.teamview.opponents.load_snapshot`).
    :param env_config: a :class:`~envs.config.UAVConfig`, a mapping of its fields (a run's
        ``config["env_resolved"]``), or ``None`` for the defaults.
    :param seed: the episode seed (initial state and hits; the noise streams derive from it).
    :param noise: std of the Gaussian action noise of both teams (0 = deterministic).
    :param record: keep the trails (one ``(N, 3)`` position array per step, the reset included).
    :param render_every: draw a frame (``(H, W, 3)`` uint8, :class:`envs.render.Renderer`) after the reset,
        every ``render_every`` steps and at the last step; ``None`` = no frames.
    :param on_frame: called with each frame instead of collecting them in ``result["frames"]``.
    :returns: ``rewards`` ``{"red", "blue"}`` (team cumulative rewards), ``winner`` (``red`` / ``blue`` /
        ``tie``), ``steps``, ``red_kills`` (blue drones destroyed), ``blue_kills``, ``red_arrivals``,
        ``blue_arrivals``, ``seed``, ``noise``, ``world`` (the :class:`envs.world.World` at the end),
        ``trails`` (``None`` unless ``record``), ``frames`` (a list, only with ``render_every`` and no
        ``on_frame``) and ``n_frames``.
    :raises ReplayError: for a missing snapshot or one that does not fit the scenario.
    """
    if not (isinstance(noise, (int, float)) and math.isfinite(noise) and noise >= 0):
        raise ReplayError(f"noise must be a finite number >= 0, got {noise!r}")
    if render_every is not None and (not isinstance(render_every, int) or render_every < 1):
        raise ReplayError(f"render_every must be an integer >= 1, got {render_every!r}")
    scenario = _as_scenario(scenario)
    if scenario.name != DEFAULT_SCENARIO:
        if render_every is not None:
            _require_positions(scenario)
        if isinstance(env_config, UAVConfig):
            raise ReplayError(f"scenario {scenario.name!r} takes its own env config, not a UAVConfig")
        drawn = render_every is not None or record
        result = _play_scenario(red_snapshot, blue_snapshot, scenario, env_config, int(seed), float(noise),
                                record=record, positions=drawn and scenario.positions is not None)
        frames_out: list[np.ndarray] = []
        if render_every is not None:
            renderer = TrajectoryRenderer(result["trajectory"])
            for step in renderer.frame_steps(render_every):
                frame = renderer.draw(step)
                if on_frame is not None:
                    on_frame(frame)
                else:
                    frames_out.append(frame)
            result["n_frames"] = len(renderer.frame_steps(render_every))
            if on_frame is None:
                result["frames"] = frames_out
        else:
            result["n_frames"] = 0
        if not record:
            result["trajectory"] = None
        return result
    config = _as_config(env_config)
    renderer = None
    if render_every is not None:
        from envs.render import Renderer

        renderer = Renderer(config)
    frames: list[np.ndarray] = []
    n_frames = steps = 0

    def draw(env, action, done) -> None:  # after the reset, every render_every steps and at the last step
        nonlocal n_frames, steps
        steps += action is not None
        if renderer is None or (action is not None and not (done or steps % render_every == 0)):
            return
        frame = renderer.draw(env.parallel_env.world, env.parallel_env.trails)
        n_frames += 1
        if on_frame is not None:
            on_frame(frame)
        else:
            frames.append(frame)

    scenario = _as_scenario(DEFAULT_SCENARIO)
    try:
        result, parts = _play_recorded(red_snapshot, blue_snapshot, scenario, config, int(seed), float(noise),
                                       record=False, positions=False, on_step=draw)
    finally:
        if renderer is not None:
            renderer.close()
    env = parts["env"]
    out: dict[str, Any] = {
        "rewards": dict(result.rewards), "winner": result.winner, "steps": result.steps,
        **{k: int(v) for k, v in result.facts.items()},
        "seed": int(seed), "noise": float(noise), "world": env.parallel_env.world,
        "trails": [p.copy() for p in env.parallel_env.trails] if record else None, "n_frames": n_frames,
    }
    env.close()
    if renderer is not None and on_frame is None:
        out["frames"] = frames
    return out


# ---------------------------------------------------------------------------------------------- writers
def find_ffmpeg() -> str | None:
    """The ffmpeg executable imageio writes MP4 with (``imageio-ffmpeg``'s own binary, or the one it finds on
    ``PATH`` or in ``IMAGEIO_FFMPEG_EXE``); ``None`` if there is none."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        return None


GIF_FINAL_HOLD_MS = 1500
"""How long a GIF shows its final picture."""
GIF_MIN_FRAME_MS = 20
"""The shortest frame delay browsers honour (GIF delays are whole 10 ms steps)."""


class _GifWriter:
    """Writes an endlessly looping GIF with imageio's Pillow plugin.

    imageio quantizes each frame to a 256-colour palette as it arrives (``bits=8``), so the frames wait for
    the file's single write in a third of RGB's memory. The final frame is held back by one ``add`` so that
    ``close`` can give it a longer delay.
    """

    def __init__(self, path: str, fps: float):
        import imageio.v3 as iio

        self.frame_ms = max(GIF_MIN_FRAME_MS, int(round(1000.0 / fps)))
        self.file = iio.imopen(path, "w", plugin="pillow", extension=".gif")  # the temporary name ends in .tmp
        self.pending: np.ndarray | None = None
        self.count = 0

    def add(self, frame: np.ndarray) -> None:
        if self.pending is not None:
            self._write(self.pending, self.frame_ms)
        self.pending = frame

    def _write(self, frame: np.ndarray, duration) -> None:
        self.file.write(frame, duration=duration, loop=0, disposal=1, optimize=False, bits=8)
        self.count += 1

    def close(self) -> None:
        if self.pending is None:
            self.file.close()
            raise ReplayError("no frames to write")
        # Pillow takes the delays of every frame from the last write's options
        self._write(self.pending, [self.frame_ms] * self.count + [max(self.frame_ms, GIF_FINAL_HOLD_MS)])
        self.file.close()

    def abort(self) -> None:
        self.file.close()


class _Mp4Writer:
    """Streams frames into ffmpeg through imageio's FFMPEG plugin (H.264, yuv420p, even frame size)."""

    def __init__(self, path: str, fps: float):
        import imageio.v3 as iio

        self.fps = fps
        self.last: np.ndarray | None = None
        # imageio.v2.get_writer with the extension named (the temporary name ends in .tmp); odd sizes are
        # padded, not scaled (macro_block_size=1 turns imageio's resizing off)
        self.writer = iio.imopen(path, "w", plugin="FFMPEG", extension=".mp4", legacy_mode=True).legacy_get_writer(
            fps=fps, codec="libx264", pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error",
            output_params=["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-f", "mp4"])

    def add(self, frame: np.ndarray) -> None:
        self.writer.append_data(np.ascontiguousarray(frame, dtype=np.uint8))
        self.last = frame

    def close(self) -> None:
        if self.last is None:
            self.writer.close()
            raise ReplayError("no frames to write")
        for _ in range(max(1, int(round(self.fps)))):  # hold the final picture about a second
            self.writer.append_data(np.ascontiguousarray(self.last, dtype=np.uint8))
        self.writer.close()

    def abort(self) -> None:
        self.writer.close()


def _check_out(out: str | os.PathLike[str], formats: tuple[str, ...] = FORMATS) -> tuple[Path, str]:
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in formats:
        raise ReplayError(f"--out must end in {', '.join(formats[:-1])} or {formats[-1]}, got {str(path)!r}")
    if path.exists() and path.is_dir():
        raise ReplayError(f"--out {str(path)!r} is a directory")
    if suffix == ".mp4" and find_ffmpeg() is None:
        raise ReplayError("writing .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg) or an ffmpeg it finds; "
                          "write a .gif instead")
    return path, suffix


def _write_frames(path: Path, suffix: str, fps: float, add_frames: Callable[[Callable[[np.ndarray], Any]], Any]
                  ) -> None:
    """Write the frames ``add_frames(on_frame)`` produces to ``path`` atomically (GIF, MP4 or, for
    ``.png``, the last frame)."""
    from selfplay.teamview.snapshots import atomic_write

    def write(tmp: str) -> None:
        if suffix == ".png":
            import imageio.v3 as iio

            last: list[np.ndarray] = []

            def keep(frame: np.ndarray) -> None:
                last[:] = [frame]

            add_frames(keep)
            if not last:
                raise ReplayError("no frames to write")
            iio.imwrite(tmp, last[0], extension=".png")
            return
        writer = _GifWriter(tmp, fps) if suffix == ".gif" else _Mp4Writer(tmp, fps)
        try:
            add_frames(writer.add)
        except BaseException:
            writer.abort()  # atomic_write removes the temporary file
            raise
        writer.close()

    atomic_write(path, write)


def _write_scenario_replay(first: Any, second: Any, out: str | os.PathLike[str], scenario: Scenario,
                           env_config: Mapping[str, Any] | None, seed: int, noise: float, fps: float,
                           every: int | None, trajectory: str | os.PathLike[str] | None) -> dict[str, Any]:
    from selfplay.teamview.snapshots import atomic_write

    path, suffix = _check_out(out, SCENARIO_FORMATS)
    _require_positions(scenario)
    trajectory_path = path.with_suffix(".npz") if trajectory is None else Path(trajectory)
    if trajectory_path.suffix.lower() != ".npz":
        raise ReplayError(f"--trajectory must end in .npz, got {str(trajectory_path)!r}")
    if trajectory_path.is_dir():
        raise ReplayError(f"--trajectory {str(trajectory_path)!r} is a directory")
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be a number > 0, got {fps!r}")
    if every is not None and (not isinstance(every, int) or every < 1):
        raise ReplayError(f"every must be an integer >= 1, got {every!r}")
    result = record_match(first, second, env_config, seed=seed, noise=noise, record=True, scenario=scenario)
    recorded = result["trajectory"]
    every = max(1, math.ceil(recorded["steps"] / MAX_AUTO_FRAMES)) if every is None else every
    renderer = TrajectoryRenderer(recorded)
    steps = renderer.frame_steps(every)

    def add_frames(on_frame: Callable[[np.ndarray], Any]) -> None:
        for step in (steps[-1:] if suffix == ".png" else steps):
            on_frame(renderer.draw(step))

    _write_frames(path, suffix, fps, add_frames)
    try:
        atomic_write(trajectory_path, lambda tmp: save_trajectory(tmp, recorded))
    except BaseException:
        path.unlink(missing_ok=True)  # both files or neither
        raise
    result["n_frames"] = 1 if suffix == ".png" else len(steps)
    result["out"] = str(path)
    result["trajectory_out"] = str(trajectory_path)
    return result


def write_replay(red_snapshot: Any, blue_snapshot: Any, out: str | os.PathLike[str],
                 env_config: UAVConfig | Mapping[str, Any] | None = None, seed: int = 0, noise: float = 0.0,
                 fps: float = 10.0, every: int | None = None, *, scenario: str | Scenario = DEFAULT_SCENARIO,
                 trajectory: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Play a match (:func:`record_match`) and write it to ``out`` (``.gif`` or ``.mp4``, atomically).

    For a ``scenario`` other than the UAVs (it needs a ``positions`` hook), ``out`` may also be a ``.png``
    (the last frame), and the recorded trajectory is written too, to ``trajectory`` (default: ``out`` with
    the suffix ``.npz``; :func:`save_trajectory`); the result gains ``trajectory_out``.

    :param every: a frame every ``every`` steps; ``None`` = one a step up to 300 steps of ``max_steps`` (of the
        episode's steps, for another scenario).
    :returns: :func:`record_match`'s result (without frames) plus ``out``.
    :raises ReplayError: for bad input, before anything is written.
    """
    from selfplay.teamview.snapshots import atomic_write

    scenario = _as_scenario(scenario)
    if scenario.name != DEFAULT_SCENARIO:
        return _write_scenario_replay(red_snapshot, blue_snapshot, out, scenario, env_config, seed, noise, fps,
                                      every, trajectory)
    if trajectory is not None:
        raise ReplayError(f"--trajectory: the {DEFAULT_SCENARIO} replay draws its trails into the animation and "
                          "writes no trajectory file (record_match(record=True) returns them)")
    path, suffix = _check_out(out)
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ReplayError(f"fps must be a number > 0, got {fps!r}")
    config = _as_config(env_config)
    if every is None:
        every = max(1, math.ceil(config.max_steps / MAX_AUTO_FRAMES))
    if not isinstance(every, int) or every < 1:
        raise ReplayError(f"every must be an integer >= 1, got {every!r}")
    from selfplay.teamview.match import team_env

    probe = team_env("red", scenario, config)
    _check_fits(_player(red_snapshot, "red", scenario, int(probe.action_space.shape[0]), config), "red", probe)
    _check_fits(_player(blue_snapshot, "blue", scenario, int(probe.enemy_action_dim), config), "blue",
                probe.enemy_view())
    probe.close()
    result: dict[str, Any] = {}

    def write(tmp: str) -> None:
        writer = _GifWriter(tmp, fps) if suffix == ".gif" else _Mp4Writer(tmp, fps)
        try:
            # the specs again, not the probed policies: record_match seeds a scripted random team from `seed`
            result.update(record_match(red_snapshot, blue_snapshot, config, seed=seed, noise=noise, record=False,
                                     render_every=every, on_frame=writer.add))
        except BaseException:
            writer.abort()  # atomic_write removes the temporary file
            raise
        writer.close()

    atomic_write(path, write)
    result["out"] = str(path)
    return result


# ---------------------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    from selfplay import scenarios

    parser = argparse.ArgumentParser(
        prog="python -m selfplay.analysis.replay",
        description="Play one match between two policy snapshots (or scripted teams) and write it as an animated "
                    "GIF or MP4; for a scenario other than the UAVs also a PNG and the trajectory (.npz).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("red", metavar="RED_SNAPSHOT",
                        help="policy snapshot (.safetensors) or scripted team that plays red (another scenario: its "
                             "first team)")
    parser.add_argument("blue", metavar="BLUE_SNAPSHOT",
                        help="policy snapshot (.safetensors) or scripted team that plays blue (another scenario: its "
                             "second team)")
    parser.add_argument("--out", required=True,
                        help="output file, .gif or .mp4 (MP4 needs ffmpeg); another scenario also takes .png")
    parser.add_argument("--run-dir", default=None,
                        help="league run whose config.json gives the scenario (default: the red snapshot's run, "
                             "if it lies in one; else the default scenario)")
    parser.add_argument("--scenario", default=None,
                        help=f"registered scenario ({', '.join(scenarios.names())}); default: the run's, else "
                             f"{scenarios.DEFAULT_SCENARIO}")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario override (repeatable), a field of envs.config.UAVConfig (another scenario: "
                             "its env keyword, the value read as JSON)")
    parser.add_argument("--trajectory", default=None, metavar="PATH.npz",
                        help="where the trajectory goes (scenarios other than the UAVs; default: --out with .npz)")
    parser.add_argument("--seed", type=int, default=None,
                        help="episode seed (default: the run's Figure 3 episode seed, 0 without a run)")
    parser.add_argument("--noise", type=float, default=0.0, help="std of both teams' action noise (0: deterministic)")
    parser.add_argument("--fps", type=float, default=10.0, help="frames per second of the animation")
    parser.add_argument("--every", type=int, default=None,
                        help="draw a frame every N env steps (default: 1, more for episodes over 300 steps)")
    return parser


def _run_dir_of(snapshot: Path) -> Path | None:
    """RUN for RUN/snapshots/<team>/round_XXX.safetensors, if RUN holds a config.json."""
    parts = snapshot.resolve().parents
    if len(parts) >= 3 and parts[1].name == "snapshots" and (parts[2] / "config.json").is_file():
        return parts[2]
    return None


def _json_overrides(pairs: list[str]) -> dict[str, Any]:
    """``--env key=value`` of a scenario other than the UAVs: values read as JSON, else kept as text."""
    from selfplay.league import LeagueError
    from selfplay.league.cli import parse_overrides

    try:
        return parse_overrides(pairs, "--env")
    except LeagueError as exc:
        raise ReplayError(str(exc)) from None


def main(argv: list[str] | None = None) -> int:
    from selfplay.teamview.opponents import is_scripted_name

    args = build_parser().parse_args(argv)
    try:
        files = [Path(spec) for spec in (args.red, args.blue) if not is_scripted_name(spec)]
        run_dir = Path(args.run_dir) if args.run_dir else next(
            (found for found in (_run_dir_of(f) for f in files) if found is not None), None)
        env: dict[str, Any] = {}
        run_seed = None
        run_scenario = None
        if run_dir is not None:
            env, run_config = load_run_env(run_dir)
            run_seed = run_config.get("seed")
            run_scenario = str(run_config.get("scenario", DEFAULT_SCENARIO))  # older runs are UAV runs
        if args.scenario is not None and run_scenario is not None and args.scenario != run_scenario:
            raise ReplayError(f"--scenario {args.scenario!r} differs from the run's scenario {run_scenario!r}")
        scenario = _as_scenario(args.scenario or run_scenario or DEFAULT_SCENARIO)
        uav = scenario.name == DEFAULT_SCENARIO
        _check_out(args.out, FORMATS if uav else SCENARIO_FORMATS)
        teams = ("red", "blue") if uav else scenario.teams
        for team, spec in zip(teams, (args.red, args.blue)):
            if not is_scripted_name(spec) and not Path(spec).is_file():
                raise ReplayError(f"{team} snapshot {spec!r} does not exist")
        if uav:
            try:
                env.update(parse_env_overrides(args.env))
                config: Any = UAVConfig.from_dict(env)
            except (TypeError, ValueError) as exc:
                raise ReplayError(f"--env: {exc}") from exc
        else:
            env.update(_json_overrides(args.env))
            config = env
        if args.seed is not None and args.seed < 0:
            raise ReplayError(f"--seed must be >= 0, got {args.seed}")
        seed = args.seed if args.seed is not None else (episode_seed(run_seed) if isinstance(run_seed, int) else 0)
        if not (math.isfinite(args.noise) and args.noise >= 0):
            raise ReplayError(f"--noise must be a finite number >= 0, got {args.noise}")
        if args.every is not None and args.every < 1:
            raise ReplayError(f"--every must be >= 1, got {args.every}")
        result = write_replay(args.red, args.blue, args.out, config, seed=seed, noise=args.noise, fps=args.fps,
                              every=args.every, scenario=scenario, trajectory=args.trajectory)
    except ReplayError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (OSError, RuntimeError) as exc:  # ffmpeg died, disk full, ...: nothing was left behind
        print(f"error: writing {args.out} failed: {exc}", file=sys.stderr)
        return 1
    r = result["rewards"]
    if not uav:
        first, second = scenario.teams
        facts = "".join(f"; {column} {value:g}" for column, value in result["facts"].items())
        print(f"wrote {result['out']} and {result['trajectory_out']}: {result['n_frames']} frames of "
              f"{result['steps']} steps (seed {seed}); winner {result['winner']} ({first} {r[first]:.2f}, "
              f"{second} {r[second]:.2f}{facts})")
        return 0
    print(f"wrote {result['out']}: {result['n_frames']} frames of {result['steps']} steps (seed {seed}); "
          f"winner {result['winner']} (red {r['red']:.2f}, blue {r['blue']:.2f}; "
          f"red reached {result['red_arrivals']} lost {result['blue_kills']}, "
          f"blue reached {result['blue_arrivals']} lost {result['red_kills']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
