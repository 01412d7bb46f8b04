"""Scripted teams of the mpe2 games, registered with their scenarios (:mod:`selfplay.scenarios.mpe`).

Each is a pure function of the team's observation (the team view's layout: ``n`` local slices of ``L`` entries,
padded, then the global state; :mod:`selfplay.scenarios.registry`), deterministic, with no generator of its own.
An agent steers by a desired direction ``d`` in the plane: its action block pushes along ``d`` scaled so that its
larger axis is 1 (mpe2's force is ``(right − left, up − down)`` times the agent's acceleration; the team view maps
``[-1, 1]`` linearly onto mpe2's ``[0, 1]``, so entries ``1..4`` are ``(−dx, dx, −dy, dy)`` and entry 0, the
no-op, stays 0). An agent that has left the episode (its slice all zeros) gets the zero action.

Predator-prey (``mpe2_simple_tag``; an adversary's slice is ``[vel, pos, obstacles, others, good agents' vel]``,
the others in mpe2's agent order, adversaries first; a good agent's is ``[vel, pos, obstacles, others]``):

``chaser``
    Each adversary heads for the nearest good agent, led by :data:`CHASER_LEAD` seconds of its velocity.
``fleer``
    Each good agent runs straight away from its nearest adversary and, within :data:`WALL_MARGIN` of the edge of
    the ±1 area where mpe2 starts to penalise it, back toward the centre.

Physical deception (``mpe2_simple_adversary``; the adversary's slice is ``[landmarks, others]``, a good agent's
``[goal, landmarks, others]``, all relative):

``splitter``
    The good agents cover the landmarks one each: every good agent computes the same assignment (the pairing of
    agents with landmarks of least total distance, from its own view of both) and heads for its landmark, so the
    adversary cannot read the goal from where they go.
``guesser``
    The adversary heads for the landmark nearest the good agents' centre.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["CHASER_LEAD", "WALL_MARGIN", "ScriptedTeam", "chaser", "fleer", "guesser", "splitter"]

CHASER_LEAD = 0.3
"""Seconds of the prey's velocity a chaser leads it by."""
WALL_MARGIN = 0.25
"""How far inside mpe2's penalty edge (``|x| = 0.9``) a fleer starts to turn back toward the centre."""
PENALTY_EDGE = 0.9
"""Where mpe2's simple_tag starts to penalise a good agent for leaving the area."""


def push(direction: np.ndarray, action_dim: int) -> np.ndarray:
    """The action block that pushes along ``direction`` (its larger axis scaled to 1; zero for zero)."""
    block = np.zeros(action_dim, dtype=np.float32)
    scale = float(np.max(np.abs(direction)))
    if scale > 0.0:
        dx, dy = direction / scale
        block[1:5] = (-dx, dx, -dy, dy)
    return block


class ScriptedTeam:
    """A team whose agents each steer by ``steer(local_slice, agent_index) -> direction``."""

    def __init__(self, layout: Any, steer: Callable[[np.ndarray, int], np.ndarray]):
        self.n_agents, self.local_dim = int(layout.n_agents), int(layout.local_obs_dim)
        self.action_dim = int(layout.agent_action_dim)
        if self.action_dim < 5:
            raise ValueError(f"an mpe2 scripted team pushes with 5 action entries an agent, got {self.action_dim}")
        self.steer = steer

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        rows = obs.reshape(-1, obs.shape[-1])
        actions = np.zeros((rows.shape[0], self.n_agents * self.action_dim), dtype=np.float32)
        for b, row in enumerate(rows):
            for i in range(self.n_agents):
                local = row[i * self.local_dim:(i + 1) * self.local_dim]
                if local.any():
                    actions[b, i * self.action_dim:(i + 1) * self.action_dim] = push(self.steer(local, i),
                                                                                     self.action_dim)
        return (actions if obs.ndim == 2 else actions[0]), state


def _pairs(flat: np.ndarray) -> np.ndarray:
    return flat.reshape(-1, 2)


def _tag_counts(layout: Any, team: str) -> tuple[int, int, int]:
    """(obstacles, adversaries, good agents) of a simple_tag team view, from its slice and state lengths."""
    n, local, state = int(layout.n_agents), int(layout.local_obs_dim), int(layout.state_dim)
    for obstacles in range(0, 16):
        for others in range(1, 32):
            n_adv, n_good = (n, others) if team == "adversary" else (others, n)
            adversary_slice = 4 + 2 * obstacles + 2 * (n_adv + n_good - 1) + 2 * n_good
            good_slice = 4 + 2 * obstacles + 2 * (n_adv + n_good - 1)
            own = adversary_slice if team == "adversary" else good_slice
            if own == local and n_adv * adversary_slice + n_good * good_slice == state:
                return obstacles, n_adv, n_good
    raise ValueError(f"the {team} team's view ({n} agents, slices of {local}, state {state}) is not simple_tag's")


def chaser(team: str, layout: Any, seed: int | None = None) -> ScriptedTeam:
    """The predators' chaser (module docstring)."""
    if team != "adversary":
        raise ValueError(f"the chaser flies simple_tag's adversary team, not {team!r}")
    obstacles, n_adv, n_good = _tag_counts(layout, team)
    others_at = 4 + 2 * obstacles

    def steer(local: np.ndarray, i: int) -> np.ndarray:
        others = _pairs(local[others_at:others_at + 2 * (n_adv + n_good - 1)])
        prey = others[n_adv - 1:]  # the other adversaries come first
        velocities = _pairs(local[others_at + 2 * (n_adv + n_good - 1):])
        k = int(np.argmin(np.linalg.norm(prey, axis=1)))
        return prey[k] + CHASER_LEAD * velocities[k]

    return ScriptedTeam(layout, steer)


def fleer(team: str, layout: Any, seed: int | None = None) -> ScriptedTeam:
    """The prey's fleer (module docstring)."""
    if team != "good":
        raise ValueError(f"the fleer flies simple_tag's good team, not {team!r}")
    obstacles, n_adv, n_good = _tag_counts(layout, team)
    others_at = 4 + 2 * obstacles

    def steer(local: np.ndarray, i: int) -> np.ndarray:
        position = local[2:4]
        adversaries = _pairs(local[others_at:others_at + 2 * n_adv])
        nearest = adversaries[int(np.argmin(np.linalg.norm(adversaries, axis=1)))]
        away = -nearest / max(float(np.linalg.norm(nearest)), 1e-6)
        inward = np.where(np.abs(position) > PENALTY_EDGE - WALL_MARGIN, -np.sign(position), 0.0)
        return away + 2.0 * inward

    return ScriptedTeam(layout, steer)


def _deception_landmarks(layout: Any, team: str) -> int:
    """The landmarks of a simple_adversary team view (as many as good agents in mpe2's game)."""
    n, local = int(layout.n_agents), int(layout.local_obs_dim)
    for landmarks in range(1, 32):
        n_good = n if team == "good" else landmarks
        expected = (2 + 2 * landmarks + 2 * n_good) if team == "good" else (2 * landmarks + 2 * n_good)
        if expected == local:
            return landmarks
    raise ValueError(f"the {team} team's view ({n} agents, slices of {local}) is not simple_adversary's")


def splitter(team: str, layout: Any, seed: int | None = None) -> ScriptedTeam:
    """The good agents' splitter (module docstring)."""
    if team != "good":
        raise ValueError(f"the splitter flies simple_adversary's good team, not {team!r}")
    landmarks = _deception_landmarks(layout, team)
    n_good = int(layout.n_agents)

    def steer(local: np.ndarray, i: int) -> np.ndarray:
        marks = _pairs(local[2:2 + 2 * landmarks])
        others = _pairs(local[2 + 2 * landmarks:])  # the adversary first, then the other good agents in order
        mates = list(others[1:])
        positions = mates[:i] + [np.zeros(2)] + mates[i:]  # every good agent relative to this one, in order
        best = min(itertools.permutations(range(landmarks), n_good),
                   key=lambda pick: sum(float(np.linalg.norm(marks[m] - positions[g])) for g, m in enumerate(pick)))
        return marks[best[i]]

    return ScriptedTeam(layout, steer)


def guesser(team: str, layout: Any, seed: int | None = None) -> ScriptedTeam:
    """The adversary's guesser (module docstring)."""
    if team != "adversary":
        raise ValueError(f"the guesser flies simple_adversary's adversary team, not {team!r}")
    landmarks = _deception_landmarks(layout, team)

    def steer(local: np.ndarray, i: int) -> np.ndarray:
        marks = _pairs(local[:2 * landmarks])
        centre = _pairs(local[2 * landmarks:]).mean(axis=0)
        return marks[int(np.argmin(np.linalg.norm(marks - centre, axis=1)))]

    return ScriptedTeam(layout, steer)
