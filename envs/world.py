"""The confrontation world: state arrays and the step, composed from the pure physics modules.

VMAS-style hooks: :func:`make_world` builds the static layout from a config, :meth:`World.reset` lays the
initial state, :meth:`World.step` advances one step and returns its facts, :meth:`World.observations` and
:meth:`World.state` read the views. State lives in numpy arrays whose last axis is the drone (or
obstacle), vectors component-first (``(3, N)``, see :mod:`envs._linalg`), so a batch of arenas can later
stack them under an axis in between (``(3, B, N)``); every physics function already broadcasts over one. The
read-only properties give the usual ``(N, 3)`` layout.

Step order (docs/environment.md#step-order): actions -> flow field at the current obstacle positions -> constraints and motion
-> obstacles advance -> detection and hits -> rewards -> mission complete / length / episode end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._linalg import cnorm, components, vectors

from . import engagement, observations, rewards
from .config import UAVConfig
from .flow_field import FlowParams
from .kinematics import KinematicParams, constrained_move_cf, flight_directions_cf, stall_factor

TEAMS = ("red", "blue")
_LENGTH_EPS = 1e-9


@dataclass
class StepFacts:
    """What happened in one step, per drone (arrays of shape (N,)) unless noted. A world of B arenas
    (``World(config, n_arenas=B)``) puts the arena axis first: ``(B, N)``, ``(B, 2)``, ``(B, N, N)``, and
    ``terminated`` / ``truncated`` are ``(B,)`` bool arrays."""

    r_collision: np.ndarray
    r_detect: np.ndarray
    r_attack: np.ndarray
    r_distance: np.ndarray
    drone_reward: np.ndarray
    team_reward: np.ndarray
    """(2,) red, blue."""
    detections: np.ndarray
    """(N, N) attacker x target."""
    hits: np.ndarray
    """(N, N) attacker x target."""
    collided: np.ndarray
    boundary_hit: np.ndarray
    speed_factor: np.ndarray
    """Flow-field stall factor of each drone's step (1 = full speed C)."""
    newly_destroyed: np.ndarray
    newly_done: np.ndarray
    finished: np.ndarray
    """Destroyed or done, after this step (the drones that have left the episode)."""
    terminated: bool | np.ndarray
    truncated: bool | np.ndarray


def _read_only(array: np.ndarray) -> np.ndarray:
    """A read-only copy: writing raises, and nothing a caller does reaches the world's own arrays."""
    copy = array.copy()
    copy.flags.writeable = False
    return copy


class World:
    """State of one arena, or of ``n_arenas`` arenas stacked (B = ``n_arenas``): vectors ``(3, B, N)``,
    scalars ``(B, N)``, ``step_count`` a ``(B,)`` array, and :meth:`step` takes ``(B, N, 3)`` actions and one
    generator per arena. Each arena computes exactly what a world of its own would (the same operations on
    the same numbers, bit for bit; ``tests/test_vector_env.py``). Read the arrays through the read-only
    properties.

    **Copies of an arena.** :meth:`copy_arena` (``world.copy_arena(index, n_copies=B)``) gives a new World
    whose B arenas (or one arena, ``n_copies=None``) each hold an exact copy of arena ``index``'s full state
    (positions, velocities, headings, blood, alive / done / reached / collided flags, path lengths, hit counts,
    step counter, the obstacles' positions and time, and the geometry the next step reads), in arrays of its
    own: stepping the copy never changes the original, and each copy stepped with the same actions and a
    generator in the same state computes the original's next states bit for bit. A copy holds no generator:
    the hit rolls are the ``rng`` its :meth:`step` is given (a planner draws its own,
    :mod:`selfplay.teamview.search`).
    """

    def __init__(self, config: UAVConfig, n_arenas: int | None = None):
        if n_arenas is not None and (not isinstance(n_arenas, (int, np.integer)) or isinstance(n_arenas, bool)
                                     or n_arenas < 1):
            raise ValueError(f"n_arenas must be None or an integer >= 1, got {n_arenas!r}")
        self.config = config
        self.n_arenas = None if n_arenas is None else int(n_arenas)
        self.batch_shape = () if n_arenas is None else (int(n_arenas),)
        n = config.n_per_team
        self.n_agents = 2 * n
        self.agent_names = tuple(f"{team}_{k}" for team in TEAMS for k in range(n))
        self.team_index = np.repeat(np.arange(2), n)
        self.x_sign = np.where(self.team_index == 0, 1.0, -1.0)
        self.enemy_mask = self.team_index[:, None] != self.team_index[None, :]
        self.flow_params = FlowParams.from_config(config)
        self.kin_params = KinematicParams.from_config(config)
        self.cos_half_angle = float(np.cos(np.deg2rad(config.detect_angle_deg / 2.0)))
        self.sign_mask = observations.x_sign_mask(self.x_sign, config.obs_mode)
        self.state_orders = {
            "red": np.arange(self.n_agents),
            "blue": np.concatenate((np.arange(n, 2 * n), np.arange(n))),
        }
        ys = np.asarray(config.start_y)
        red = np.stack((np.full(n, config.red_start_x), ys, np.full(n, config.start_z)), axis=-1)
        blue = red.copy()
        blue[:, 0] = config.arena_x - red[:, 0]
        self.starts = np.concatenate((red, blue))
        self.targets = np.concatenate((blue, red))
        self._targets = components(self.targets).copy()
        self.start_target_distance = cnorm(self._targets - components(self.starts))
        if self.batch_shape:
            self._targets = self._targets[:, None, :]  # (3, 1, N): the same targets in every arena
            self.sign_mask = self.sign_mask[:, None, :]
        k = config.n_obstacles
        self._obstacle_base = np.stack((np.asarray(config.obstacle_x, dtype=np.float64),
                                        np.asarray(config.obstacle_y, dtype=np.float64),
                                        np.full(k, config.obstacle_height / 2.0)))  # (3, K)
        self._y_unit = np.zeros_like(self._obstacle_base)  # every cylinder moves along y
        self._y_unit[1] = 1.0
        self._obstacle_omega = config.obstacle_omega
        # entities (drones, then cylinders): what each drone searches for, and each one's contact distance
        self.search_masks = observations.search_masks(self.team_index, k)
        self.contact = observations.contact_distances(self.n_agents, k, config.drone_radius, config.obstacle_radius)
        # the outcome of a step without attacks, shared read-only
        self._no_counts = np.zeros(self.batch_shape + (self.n_agents,), dtype=np.int64)
        self._no_counts.flags.writeable = False
        self._no_drones = np.zeros(self.batch_shape + (self.n_agents,), dtype=bool)
        self._no_drones.flags.writeable = False
        if self.batch_shape:
            # every arena's obstacle offset and speed at step k, from the same Python-float arithmetic as one
            # arena's _set_obstacles (a table, extended on demand, instead of B math.sin calls a step)
            self._obstacle_table = np.zeros((2, 0))
            self._extend_obstacle_table(config.max_steps)
        self.team_one_hot = (self.team_index[:, None] == np.arange(2)[None, :]).astype(np.float64)
        self.reset()

    # ------------------------------------------------------------------ hooks
    def reset(self, arenas: np.ndarray | None = None) -> None:
        """Lay the initial state (docs/environment.md#scenario-defaults): fixed starts, headings toward the targets, full blood.

        :param arenas: with B arenas, a ``(B,)`` bool mask of the arenas to reset (None: all); the others
            keep their state. The initial state holds no randomness, so every arena starts the same.
        """
        if self.batch_shape:
            self._reset_arenas(arenas)
            return
        if arenas is not None:
            raise ValueError("arenas is only accepted by a world of several arenas (n_arenas)")
        self._lay_initial_state()

    def _lay_initial_state(self) -> None:
        cfg = self.config
        n = self.n_agents
        self.step_count = 0
        self._pos = components(self.starts).copy()
        to_target = self._targets - self._pos
        self._headings = np.arctan2(to_target[1], to_target[0])
        self._facing = np.stack((np.cos(self._headings), np.sin(self._headings), np.zeros(n)))
        self._vel = np.zeros((3, n))
        self._blood = np.full(n, cfg.blood, dtype=np.int64)
        self._alive = np.ones(n, dtype=bool)
        self._done = np.zeros(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)
        self._collided = np.zeros(n, dtype=bool)
        self._path_length = np.zeros(n)
        self._hits_dealt = np.zeros(n, dtype=np.int64)
        self._hits_taken = np.zeros(n, dtype=np.int64)
        self._set_obstacles(0.0)
        self._update_geometry()

    _ARENA_STATE = ("_pos", "_headings", "_facing", "_vel", "_blood", "_alive", "_done", "_reached", "_collided",
                    "_path_length", "_hits_dealt", "_hits_taken", "_centres", "_obstacle_vel", "_entity_delta",
                    "_entity_distance", "_target_distance")
    """Every per-arena array of the state (vectors component-first, so the arena axis is the second there)."""
    _COMPONENT_FIRST = frozenset(("_pos", "_facing", "_vel", "_centres", "_obstacle_vel", "_entity_delta"))

    def _reset_arenas(self, arenas: np.ndarray | None) -> None:
        """Copy one arena's initial state into the chosen arenas (new arrays: nothing handed out changes)."""
        if not hasattr(self, "_initial"):
            single = World(self.config)
            self._initial = {name: getattr(single, name) for name in self._ARENA_STATE}
        (b,) = self.batch_shape
        if arenas is None:
            arenas = np.ones(b, dtype=bool)
        arenas = np.asarray(arenas, dtype=bool)
        if arenas.shape != (b,):
            raise ValueError(f"arenas must be a ({b},) bool mask, got shape {arenas.shape}")
        first = not hasattr(self, "_pos")
        for name, initial in self._initial.items():
            component_first = name in self._COMPONENT_FIRST
            stacked = np.repeat(initial[:, None] if component_first else initial[None], b,
                                axis=1 if component_first else 0)
            if first:
                setattr(self, name, stacked)
                continue
            where = arenas.reshape((1, b) + (1,) * (initial.ndim - 1) if component_first
                                   else (b,) + (1,) * initial.ndim)
            setattr(self, name, np.where(where, stacked, getattr(self, name)))
        self.step_count = np.zeros(b, dtype=np.int64) if first else np.where(arenas, 0, self.step_count)
        self._pair_delta = self._entity_delta[..., :self.n_agents]
        self._pair_distance = self._entity_distance[..., :self.n_agents]

    _BATCH_LAYOUT = frozenset(("n_arenas", "batch_shape", "_targets", "sign_mask", "_no_counts", "_no_drones",
                               "_obstacle_table", "_initial", "step_count", "_pair_delta", "_pair_distance"))
    """The attributes whose shape depends on the arena count (besides :attr:`_ARENA_STATE`)."""

    def copy_arena(self, index: int = 0, n_copies: int | None = None) -> "World":
        """A new World whose arenas each hold an exact copy of arena ``index``'s state (class docstring).

        :param index: the arena to copy (0 for a world of one arena, ``n_arenas=None``).
        :param n_copies: the copy's arena count B (a world of B arenas, ``(B, N, 3)`` actions and B generators a
            step), or ``None`` for a world of one arena.
        :raises ValueError: for an index out of range or an ``n_copies`` that is neither None nor an integer >= 1.
        """
        if n_copies is not None and (not isinstance(n_copies, (int, np.integer)) or isinstance(n_copies, bool)
                                     or n_copies < 1):
            raise ValueError(f"n_copies must be None or an integer >= 1, got {n_copies!r}")
        arenas = self.n_arenas or 1
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool) or not 0 <= index < arenas:
            raise ValueError(f"index must be an arena of this world, 0 .. {arenas - 1}, got {index!r}")
        index = int(index)
        batched = self.batch_shape != ()
        new = object.__new__(type(self))
        # the static layout (read-only after construction, never mutated in place) is shared
        new.__dict__.update({k: v for k, v in self.__dict__.items()
                             if k not in self._BATCH_LAYOUT and k not in self._ARENA_STATE})
        new.n_arenas = None if n_copies is None else int(n_copies)
        new.batch_shape = () if n_copies is None else (int(n_copies),)
        new._targets = components(self.targets).copy()
        new.sign_mask = observations.x_sign_mask(self.x_sign, self.config.obs_mode)
        step = int(self.step_count[index]) if batched else int(self.step_count)
        if n_copies is not None:
            new._targets = new._targets[:, None, :]
            new.sign_mask = new.sign_mask[:, None, :]
            if batched:
                new._obstacle_table = self._obstacle_table  # a pure function of the step: replaced, never mutated
            else:
                new._obstacle_table = np.zeros((2, 0))
                new._extend_obstacle_table(max(step, 1))
        new._no_counts = np.zeros(new.batch_shape + (self.n_agents,), dtype=np.int64)
        new._no_counts.flags.writeable = False
        new._no_drones = np.zeros(new.batch_shape + (self.n_agents,), dtype=bool)
        new._no_drones.flags.writeable = False
        for name in self._ARENA_STATE:
            array = getattr(self, name)
            component_first = name in self._COMPONENT_FIRST
            if batched:
                array = array[:, index] if component_first else array[index]
            if n_copies is None:
                copied = array.copy()
            elif component_first:
                copied = np.repeat(array[:, None], n_copies, axis=1)
            else:
                copied = np.repeat(array[None], n_copies, axis=0)
            setattr(new, name, copied)
        new.step_count = step if n_copies is None else np.full(n_copies, step, dtype=np.int64)
        new._pair_delta = new._entity_delta[..., :self.n_agents]
        new._pair_distance = new._entity_distance[..., :self.n_agents]
        return new

    def _extend_obstacle_table(self, last_step: int) -> None:
        omega, amplitude, dt = self._obstacle_omega, self.config.obstacle_amplitude, self.config.dt
        start = self._obstacle_table.shape[1]
        rows = [(amplitude * math.sin(omega * (k * dt)), amplitude * omega * math.cos(omega * (k * dt)))
                if omega > 0.0 else (0.0, 0.0) for k in range(start, max(last_step, 2 * start) + 1)]
        self._obstacle_table = np.concatenate((self._obstacle_table, np.asarray(rows).reshape(-1, 2).T), axis=1)

    def _set_arena_obstacles(self) -> None:
        """Each arena's cylinders at its own step count (the batched :meth:`_set_obstacles`)."""
        if self.step_count.max() >= self._obstacle_table.shape[1]:
            self._extend_obstacle_table(int(self.step_count.max()))
        offset, speed = self._obstacle_table[:, self.step_count]
        self._centres = self._obstacle_base[:, None, :] + self._y_unit[:, None, :] * offset[:, None]
        self._obstacle_vel = self._y_unit[:, None, :] * speed[:, None]

    def _set_obstacles(self, time: float) -> None:
        omega = self._obstacle_omega
        # in phase (docs/environment.md#scenario-defaults): one offset and one velocity for every cylinder, computed on Python floats
        offset = self.config.obstacle_amplitude * math.sin(omega * time) if omega > 0.0 else 0.0
        speed = self.config.obstacle_amplitude * omega * math.cos(omega * time) if omega > 0.0 else 0.0
        self._centres = self._obstacle_base + self._y_unit * offset
        self._obstacle_vel = self._y_unit * speed

    def _update_geometry(self) -> None:
        """Pairwise drone and drone-obstacle geometry, shared by engagement, rewards and observations."""
        p = self._pos
        n = self.n_agents
        # entities: the drones, then the cylinders; a cylinder's distance is docs/environment.md#rewards's d = g + rho_o, with g
        # measured to the solid cylinder (observations.entity_geometry)
        delta, self._entity_distance = observations.entity_geometry(
            p, self._centres, self.config.obstacle_radius, self.config.obstacle_height)
        self._entity_delta = delta
        self._pair_delta = delta[..., :n]
        self._pair_distance = self._entity_distance[..., :n]
        self._target_distance = cnorm(self._targets - p)

    def step(self, actions: np.ndarray, rng: np.random.Generator | list[np.random.Generator]) -> StepFacts:
        """Advance one step. ``actions`` is ``(N, 3)`` in each drone's own (egocentric) frame, finite
        (``(B, N, 3)`` and a list of B generators, one an arena, for B arenas).

        Values outside [-1, 1] are clipped. Inactive drones' actions are ignored. A batched world steps every
        arena, finished ones included: reset those first (:meth:`reset` with a mask).
        """
        cfg = self.config
        actions = components(np.minimum(np.maximum(actions, -1.0), 1.0)).copy()
        active = self._alive & ~self._done
        # docs/environment.md#flow-field, #action-and-constraints and #scenario-defaults: flow field, action mapping, stall, then the kinematic limits
        flow_velocities = self._obstacle_vel if cfg.moving_obstacle_flow else np.zeros_like(self._obstacle_vel)
        direction, heading, _, flow_ratio = flight_directions_cf(
            self._pos, self._targets, self._headings, actions, self._centres,
            flow_velocities, self.flow_params, self.kin_params, self.x_sign, self._target_distance)
        speed_factor = stall_factor(flow_ratio, cfg.stall_ratio)
        new_positions, segment, boundary_hit = constrained_move_cf(
            self._pos, direction, self._path_length, active, self.kin_params, speed_factor)
        self._vel = (new_positions - self._pos) / cfg.dt
        self._pos = new_positions
        self._path_length = self._path_length + segment
        everyone_flies = np.count_nonzero(active) == active.size  # most steps: no mask to apply
        if everyone_flies:
            self._headings, self._facing = heading, direction
        else:
            self._headings = np.where(active, heading, self._headings)
            self._facing = np.where(active, direction, self._facing)
        self.step_count += 1
        if self.batch_shape:
            self._set_arena_obstacles()
        else:
            self._set_obstacles(self.step_count * cfg.dt)
        self._update_geometry()

        # docs/environment.md#engagement: detection cones, simultaneous attacks, blood
        detections = engagement.detection_matrix(
            self._pair_delta, self._pair_distance, self._facing, active, self.enemy_mask,
            cfg.detect_radius, self.cos_half_angle)
        # drawn every step: one stream for any play; each arena draws from its own generator
        if self.batch_shape:
            uniforms = np.empty(self.batch_shape + (self.n_agents, self.n_agents))
            for generator, arena_uniforms in zip(rng, uniforms):  # the draws of random((N, N)), in place
                generator.random(out=arena_uniforms)
        else:
            uniforms = rng.random((self.n_agents, self.n_agents))
        if np.count_nonzero(detections):
            hits = engagement.resolve_hits(detections, uniforms, cfg.p_hit)
            blood, alive, hits_taken = engagement.apply_hits(self._blood, self._alive, hits)
            hits_dealt = np.add.reduce(hits, axis=-1)
            detected = np.add.reduce(detections, axis=-1)
            newly_destroyed = self._alive & ~alive
            self._blood, self._alive = blood, alive
            self._hits_dealt = self._hits_dealt + hits_dealt
            self._hits_taken = self._hits_taken + hits_taken
        else:  # no enemy in any cone (most steps): no attack to resolve
            hits, alive = detections, self._alive
            hits_dealt = detected = self._no_counts
            newly_destroyed = self._no_drones

        # docs/environment.md#rewards: r = r_c + r_d + r_a + r_e per drone; team reward minus lambda * enemy r_a
        colliders = self.search_masks[0]
        if not everyone_flies:
            colliders = colliders & observations.live_entities(active, cfg.n_obstacles)[..., None, :]
        r_collision, collided = rewards.collision_reward(
            self._entity_distance, self.contact, colliders, active, cfg.k_collision)
        r_detect = cfg.r_detect * detected
        r_attack = cfg.r_hit * hits_dealt
        r_distance = cfg.k_distance * rewards.distance_reward(
            self._target_distance, self.start_target_distance, cfg.complete_distance)
        drone_reward = r_collision + r_detect + r_attack + r_distance
        team_reward = rewards.team_rewards(drone_reward, r_attack, self.team_one_hot, cfg.enemy_attack_weight)
        self._collided = self._collided | collided

        # docs/environment.md#scenario-defaults: mission complete, L_max, episode end
        flying = active & alive
        reached = flying & (self._target_distance < cfg.complete_distance)
        exhausted = flying & (self._path_length >= cfg.max_path_length - _LENGTH_EPS)
        self._reached = self._reached | reached
        newly_done = reached | exhausted
        self._done = self._done | newly_done
        finished = ~self._alive | self._done
        n = cfg.n_per_team
        if self.batch_shape:
            terminated = ~self._alive[:, :n].any(axis=-1) | ~self._alive[:, n:].any(axis=-1) | finished.all(axis=-1)
            truncated = ~terminated & (self.step_count >= cfg.max_steps)
        else:
            terminated = bool(not np.count_nonzero(self._alive[:n]) or not np.count_nonzero(self._alive[n:])
                              or np.count_nonzero(finished) == self.n_agents)
            truncated = bool(not terminated and self.step_count >= cfg.max_steps)
        return StepFacts(
            r_collision=r_collision, r_detect=r_detect, r_attack=r_attack, r_distance=r_distance,
            drone_reward=drone_reward, team_reward=team_reward, detections=detections, hits=hits,
            collided=collided, boundary_hit=boundary_hit, speed_factor=speed_factor, newly_destroyed=newly_destroyed,
            newly_done=newly_done, finished=finished, terminated=terminated, truncated=truncated)

    def observations(self) -> np.ndarray:
        """``(N, obs_dim)`` local observations, each in its drone's own frame (docs/environment.md#observations)."""
        cfg = self.config
        return observations.local_observations(
            positions=self._pos, velocities=self._vel, targets=self._targets,
            blood_fraction=self._blood / cfg.blood, alive=self._alive, done=self._done,
            steps_left_fraction=(1.0 - self.step_count / cfg.max_steps)[:, None] if self.batch_shape
            else 1.0 - self.step_count / cfg.max_steps,
            entity_delta=self._entity_delta, entity_distance=self._entity_distance,
            obstacle_velocities=self._obstacle_vel, search_masks=self.search_masks, contact=self.contact,
            sign_mask=self.sign_mask, obs_mode=cfg.obs_mode)

    def state(self, view: str = "red") -> np.ndarray:
        """Global state from ``view``'s side: own team first, mirrored in x for blue (docs/environment.md#observations); ``(B, S)`` for
        B arenas."""
        return self.states((view,))[0]

    def states(self, views: tuple[str, ...] = TEAMS) -> list[np.ndarray]:
        """The global state from each of ``views`` (the per-drone rows are built once for all of them)."""
        rows = observations.drone_state_features(
            self._pos, self._vel, self._blood / self.config.blood, self._alive, self._done)
        return [observations.global_state(rows, self._centres, self._obstacle_vel,
                                          self.state_orders[view], view == "blue", self.config.arena_x)
                for view in views]

    # ------------------------------------------------------------------ read-only copies
    positions = property(lambda self: _read_only(vectors(self._pos)), doc="(N, 3) drone positions, m.")
    velocities = property(lambda self: _read_only(vectors(self._vel)), doc="(N, 3) drone velocities, m/s.")
    headings = property(lambda self: _read_only(self._headings), doc="(N,) headings, rad.")
    facing = property(lambda self: _read_only(vectors(self._facing)), doc="(N, 3) unit flight directions (cone axes).")
    blood = property(lambda self: _read_only(self._blood), doc="(N,) hit points left.")
    alive = property(lambda self: _read_only(self._alive), doc="(N,) not destroyed.")
    done = property(lambda self: _read_only(self._done), doc="(N,) reached its target or L_max.")
    reached = property(lambda self: _read_only(self._reached), doc="(N,) reached its target.")
    collided = property(lambda self: _read_only(self._collided), doc="(N,) collided at least once.")
    path_length = property(lambda self: _read_only(self._path_length), doc="(N,) flown length, m.")
    hits_dealt = property(lambda self: _read_only(self._hits_dealt), doc="(N,) hits dealt so far.")
    hits_taken = property(lambda self: _read_only(self._hits_taken), doc="(N,) hits taken so far.")
    obstacle_centres = property(lambda self: _read_only(vectors(self._centres)), doc="(K, 3) cylinder centres.")
    obstacle_velocities = property(lambda self: _read_only(vectors(self._obstacle_vel)), doc="(K, 3) velocities.")
    obstacle_distance = property(lambda self: _read_only(self._entity_distance[..., self.n_agents:]),
                                 doc="(N, K) d = g + rho_o of docs/environment.md#rewards from each drone to each cylinder, g the "
                                     "distance from the drone's centre to the solid cylinder.")
    # (N, 3) views of the live arrays for the env layer (no copy; the world replaces, never mutates, them)
    _positions = property(lambda self: vectors(self._pos))
    _velocities = property(lambda self: vectors(self._vel))
    # American spelling aliases, as the issue names them
    obstacle_centers = obstacle_centres


def make_world(config: UAVConfig) -> World:
    """Build a world from a validated config (VMAS ``make_world`` hook)."""
    return World(config)
