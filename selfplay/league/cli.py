"""The league's command line: ``python -m selfplay.league``, also ``selfplay league`` (:mod:`selfplay.cli`)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from envs.config import parse_env_overrides
from selfplay import scenarios
from selfplay.league.checkpoint import prepare_run_dir, read_progress
from selfplay.league.config import MODES, OPPONENT_MODES, LeagueConfig, LeagueError
from selfplay.league.controller import DivergenceError, run_league
from selfplay.measure import TORCH_THREADS, pinned_threads

__all__ = ["build_parser", "config_from_args", "main"]

UAV_SCENARIO = scenarios.DEFAULT_SCENARIO


def parse_overrides(pairs: list[str], flag: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings as a dict, each value parsed as JSON where it is JSON (else kept as text).

    :raises LeagueError: for a pair without ``=``, naming the flag.
    """
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise LeagueError(f"{flag} expects key=value, got {pair!r}")
        key, raw = (s.strip() for s in pair.split("=", 1))
        try:
            value: Any = json.loads(raw)
        except ValueError:
            value = raw
        out[key] = value
    return out


def build_parser(prog: str = "python -m selfplay.league") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Semi-static (S-MADDPG) or simultaneous (MADDPG) self-play of two teams: the UAV "
                    "confrontation by default, or any registered scenario (--scenario).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--scenario", default=UAV_SCENARIO, help=f"registered scenario: {', '.join(scenarios.names())}")
    parser.add_argument("--rounds", type=int, default=100, help="rounds to run")
    parser.add_argument("--mode", default="semi-static", help=f"{' or '.join(MODES)}: only the loser trains, or both")
    parser.add_argument("--algo", default="maddpg",
                        help="algorithm preset: maddpg (DDPG-style), matd3, or mappo (centralized-value PPO: a "
                             "round is one rollout of episodes-per-round x n_steps steps per arena)")
    parser.add_argument("--seed", type=int, default=1, help="the one seed every random stream derives from")
    parser.add_argument("--obstacle-speed", type=float, default=0.05,
                        help="peak obstacle speed v_max, m/s (UAV scenario only)")
    parser.add_argument("--episodes-per-round", type=int, default=None,
                        help="training episodes per training team (default: the scenario's, else 1)")
    parser.add_argument("--n-envs", type=int, default=1,
                        help="arenas each training team collects from at once (1: the paper's protocol); a round "
                             "then trains until n-envs x episodes-per-round episodes have ended")
    parser.add_argument("--eval-episodes", type=int, default=None,
                        help="evaluation episodes per round (default: the scenario's, else 1)")
    parser.add_argument("--eval-noise", type=float, default=None,
                        help="std of the evaluation action noise (default: the training noise; 0: deterministic)")
    parser.add_argument("--out", default=None, help="run directory (default: runs/<run name>)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its last round")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="env config (repeatable): a field of envs.config.UAVConfig for the UAVs, the env's "
                             "keyword for another scenario (e.g. max_cycles=25)")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE",
                        help="algorithm preset override (repeatable): a field of policies.presets.AlgoPreset "
                             "(mappo: OnPolicyPreset), "
                             "e.g. learning_rate=3e-4 or actor_hidden=[64,64]")
    parser.add_argument("--training", action="append", default=[], metavar="KEY=VALUE",
                        help="training env setting (repeatable) over the scenario's defaults (the UAVs: "
                             "action_prior=intercept, action_prior_scale=0.25, zero_sum=true, potential_shaping=true); "
                             "action_prior=null zero_sum=false trains the paper's bare actor")
    parser.add_argument("--opponents", default="latest",
                        help=f"{' or '.join(OPPONENT_MODES)}: train against the other team as it stood at the "
                             "round's start, or let each training episode meet it with probability --latest-ratio, "
                             "else one of its last --window snapshots")
    parser.add_argument("--window", type=int, default=10, help="pool: how many of the last snapshots may be met")
    parser.add_argument("--latest-ratio", type=float, default=0.5,
                        help="pool: probability that a training episode meets the latest opponent")
    parser.add_argument("--rate-every", type=int, default=25,
                        help="rate both teams against the fixed panel of scripted anchors in round 1 and every this "
                             "many rounds (0: never); rounds.csv gains <team>_rating and <team>_rating_sigma")
    parser.add_argument("--device", default="cpu", help="torch device (cpu, cuda)")
    parser.add_argument("--threads", type=int, default=TORCH_THREADS,
                        help="torch CPU threads of this process (recorded in config.json; not part of the run "
                             "identity): the presets' small networks run fastest on one")
    return parser


def config_from_args(args: argparse.Namespace) -> LeagueConfig:
    """The :class:`LeagueConfig` a parsed command line asks for.

    :raises LeagueError: for bad values.
    """
    try:
        # the UAVs' keys are typed by UAVConfig; another scenario's values are parsed as JSON (else text)
        env = parse_env_overrides(args.env) if args.scenario == UAV_SCENARIO else parse_overrides(args.env, "--env")
    except ValueError as exc:
        raise LeagueError(f"--env: {exc}") from exc
    return LeagueConfig(mode=args.mode, algo=args.algo, seed=args.seed, obstacle_speed=args.obstacle_speed,
                        rounds=args.rounds, episodes_per_round=args.episodes_per_round, n_envs=args.n_envs,
                        eval_episodes=args.eval_episodes, eval_noise=args.eval_noise, env=env,
                        preset_overrides=parse_overrides(args.preset, "--preset"),
                        training_overrides=parse_overrides(args.training, "--training"), opponents=args.opponents,
                        window=args.window, latest_ratio=args.latest_ratio, rate_every=args.rate_every,
                        device=args.device, quiet=True, scenario=args.scenario)


class _Progress:
    """tqdm bar with round, winner, rewards, the latest ratings and ETA; silent when not a terminal."""

    def __init__(self, total: int, initial: int, enabled: bool):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="round", dynamic_ncols=True)
        self.ratings = ""

    def __call__(self, row: dict) -> None:
        if self.bar is not None:
            first, second = (k for k in row if k.endswith("_reward"))
            rated = [k for k in row if k.endswith("_rating") and row[k] != ""]
            if rated:
                self.ratings = " rating " + " ".join(f"{k[:-7]} {row[k]:.1f}" for k in rated)
            self.bar.set_postfix_str(f"round {row['round']} winner {row['winner']} "
                                     f"{first[:-7]} {row[first]:.1f} {second[:-7]} {row[second]:.1f}{self.ratings}")
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def main(argv: list[str] | None = None, prog: str = "python -m selfplay.league") -> int:
    """Run the league command line; returns the exit status (2: bad input, 1: diverged)."""
    parser = build_parser(prog)
    args = parser.parse_args(argv)
    if args.threads < 1:
        parser.error(f"--threads must be a positive int, got {args.threads}")
    with pinned_threads(args.threads):
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        config = config_from_args(args)
        out = Path(args.out) if args.out else Path("runs") / config.run_name
        prepare_run_dir(config, out, args.resume)
    except LeagueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    initial = read_progress(out) if args.resume else 0
    progress = _Progress(config.rounds, initial, enabled=sys.stderr.isatty())
    try:
        rows = run_league(config, out, resume=args.resume, progress=progress)
    except LeagueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except DivergenceError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    finally:
        progress.close()
    if rows:
        print(f"{config.run_name}: {len(rows)} rounds in {out}; last winner {rows[-1]['winner']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
