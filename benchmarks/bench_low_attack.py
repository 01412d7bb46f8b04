"""Can a team beat the flow field within the action's authority? A scripted low-altitude attacker against idle.

Usage::

    python benchmarks/bench_low_attack.py [--episodes 40] [--noise 0.1] [--cruise-z 0.25] [--face-radius 0.45]

The action only offsets the flow field (docs/environment.md#action-and-constraints: yaw by at most ±15°, pitch by ±30°), so a drone can never
turn to chase. This scripted red team tests whether an asymmetric engagement exists anyway: each drone
dives to ``--cruise-z`` (below the enemies' flight height, so a level enemy's cone, 30° around its velocity,
misses it) until it is within 1 m of its target, and turns its yaw and pitch offsets toward the nearest
live enemy within ``--face-radius``, which then sits inside its own cone. It plays ``--episodes`` episodes
against ``idle`` on the seeds of ``bench_learning.py`` (10,000 + k), both teams with noise ``--noise``;
idle and ``facing only`` (the same turn toward the enemy, no dive) on the same seeds beside it. It prints
the margin over idle (95 % t), the win rate (95 % Wilson), kills and losses. Nothing is asserted.

Its rule reads the ``extended`` local observation (``envs/observations.py``): own velocity (9-11) for the
heading and pitch, since the flow field's own direction is not observed, the vector to the target (0-2)
for the height (the targets fly at ``start_z``), the nearest live enemy (12-14) and the alive / done flags.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from envs.config import UAVConfig
from envs.observations import obs_dim
from selfplay.analysis.evaluation import evaluate_matchup, summarize_matches
from selfplay.teamview.opponents import IdleTeam

EVAL_SEED_BASE = 10_000


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2 * np.pi) - np.pi


class LowAttackTeam:
    """The scripted attacker of the module docstring (``cruise_z=None``: no dive, facing only)."""

    def __init__(self, config: UAVConfig, cruise_z: float | None, face_radius: float, climb_gain: float = 5.0):
        if config.obs_mode != "extended":
            raise ValueError(f"the low attack reads the 'extended' observation, not {config.obs_mode!r}")
        self.config, self.cruise_z, self.face_radius, self.climb_gain = config, cruise_z, face_radius, climb_gain
        self.local = obs_dim(config.obs_mode)
        self.max_yaw = np.deg2rad(config.max_yaw_step_deg)
        self.max_pitch = np.deg2rad(config.max_pitch_deg)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        n = self.config.n_per_team
        drones = np.asarray(observation, dtype=np.float64)[: n * self.local].reshape(n, self.local)
        actions = np.zeros((n, 3))
        for k, o in enumerate(drones):
            if o[29] < 0.5 or o[30] > 0.5:  # destroyed or done
                continue
            velocity, enemy = o[9:12], o[12:15]
            distance = np.linalg.norm(enemy)
            if 0.0 < distance < self.face_radius:
                heading = np.arctan2(velocity[1], velocity[0])
                pitch = np.arctan2(velocity[2], np.hypot(velocity[0], velocity[1]))
                actions[k, 1] = _wrap(np.arctan2(enemy[1], enemy[0]) - heading) / self.max_yaw
                actions[k, 2] = (np.arctan2(enemy[2], np.hypot(enemy[0], enemy[1])) - pitch) / self.max_pitch
            elif self.cruise_z is not None and np.linalg.norm(o[0:2]) > 1.0:
                height = self.config.start_z - o[2]  # the target flies at start_z
                actions[k, 2] = self.climb_gain * (self.cruise_z - height)
        return np.clip(actions, -1.0, 1.0).reshape(-1).astype(np.float32), state


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_low_attack.py", description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=40, help="evaluation episodes per team")
    parser.add_argument("--noise", type=float, default=0.1, help="evaluation action noise of both teams")
    parser.add_argument("--cruise-z", type=float, default=0.25, help="height of the dive, m")
    parser.add_argument("--face-radius", type=float, default=0.45, help="turn toward enemies nearer than this, m")
    parser.add_argument("--max-steps", type=int, default=None, help="episode cap (default: the scenario's)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if not args.noise >= 0:
        parser.error(f"--noise must be >= 0, got {args.noise}")
    config = UAVConfig() if args.max_steps is None else UAVConfig(max_steps=args.max_steps)
    if not (config.z_min <= args.cruise_z <= config.z_max):
        parser.error(f"--cruise-z must lie in [{config.z_min}, {config.z_max}], got {args.cruise_z}")
    if not args.face_radius > 0:
        parser.error(f"--face-radius must be > 0, got {args.face_radius}")
    seeds = [EVAL_SEED_BASE + k for k in range(args.episodes)]
    idle = IdleTeam(3 * config.n_per_team)
    teams = {"idle": idle, "facing only": LowAttackTeam(config, None, args.face_radius),
             f"low attack (z {args.cruise_z})": LowAttackTeam(config, args.cruise_z, args.face_radius)}
    print(f"{args.episodes} episodes as red against idle, noise {args.noise}")
    for name, team in teams.items():
        s = summarize_matches(evaluate_matchup(team, idle, config, seeds, args.noise))
        print(f"{name:>22}  margin {s['margin']:+7.1f} [{s['margin_low']:+7.1f}, {s['margin_high']:+7.1f}]  win "
              f"{100 * s['win_rate']:5.1f} % [{100 * s['win_rate_low']:4.1f}, {100 * s['win_rate_high']:4.1f}]  "
              f"kills {s['kills']:.2f}  losses {s['losses']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
