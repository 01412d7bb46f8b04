"""Does training make a team stronger than the flow field? A learning curve against the ``idle`` team.

Usage::

    python benchmarks/bench_learning.py [--algo maddpg] [--steps 50000] [--eval-every 10000]
        [--eval-episodes 100] [--seed 0] [--team red] [--preset key=value ...] [--env key=value ...] [--out DIR]
        [--action-prior intercept]

Trains the red team (``--team blue``: the blue one) of :class:`selfplay.teamview.team_env.TeamEnv` against the
zero-action team ``idle`` (the pure flow field) for ``--steps`` env steps with a preset of :mod:`policies.presets`, the training env shaped as
the preset says (``--train-opponent-noise S``: idle plays with Gaussian action noise of std S in training, as
the evaluation's idle does; default 0, the pure flow field). Before training (step 0) and every ``--eval-every`` steps it plays ``--eval-episodes``
evaluation episodes against ``idle`` on fixed seeds (10_000 + k, the same at every point and for every run),
both teams with evaluation noise ``--eval-noise`` (σ 0.1, as the league evaluates), and prints:

* the margin over idle: the mean own − enemy team cumulative reward (docs/environment.md#rewards, unshaped; red − blue for red)
  with a 95 % Student-t interval;
* the win rate against idle with a 95 % Wilson interval (idle against idle, on the same seeds, is printed
  first: a coin flip up to the noise);
* kills per episode with a 95 % t interval, and the trained team's kills minus idle's paired by evaluation seed
  (``vs idle``, with its 95 % t interval; each point's ``episode_kills`` are stored), and losses per episode;
* the share of saturated action entries (``|a| > 0.95``, deterministic actions).

With ``--also-target`` every point also evaluates the target actor (the Polyak average, τ, of the actor that
the critic's targets use) on the same seeds, printed as ``target`` and stored as ``target_curve``.

With ``--select-episodes M`` (checkpoint selection, off by default) every ``--select-every`` env steps (default:
every point) the run plays the online and the target actor for ``M`` validation episodes against idle on
other seeds (20_000 + k, never the evaluation seeds), keeps the best actor seen so far (highest validation
win rate, then margin), and evaluates the kept actor on the evaluation seeds: printed as ``selected`` and stored as ``selected_curve`` (each point names the
step and actor it keeps, and its validation figures). The validation episodes are env steps that train
nothing; the run prints how many.

With ``--gate-every N --gate-episodes G`` (a gate, off by default; the league's ``--gate-episodes G
--gate-opponent idle`` in small) every N env steps the online actor plays G validation episodes against idle
(validation seeds, fresh at every gate: 20_000 + g G + k at gate g) and so does the actor kept at the last
gate (step 0: the flow field), on the same seeds; a lower mean margin (``--gate-criterion wins``: fewer episodes
won, or as many with a lower margin; ``confident``: a paired per-episode margin gain not positive at one-sided
95 %; ``fights``: what ``wins`` reverts, or fewer kills per episode than the kept actor or than the flow field,
idle flying the trained team's seat, on the same seeds; ``confident_fights``: what ``confident`` reverts, or fewer
kills per episode than the kept actor on the same seeds) loads the kept weights back into the actor and its target
actor in place, and training goes on from them
(critic, replay buffer and optimizers keep what they learned). The run prints how many gates reverted and their validation env steps.

The preset is the league's: the named preset under the scenario's training defaults
(:data:`selfplay.scenarios.uav.UAV_PRESET_DEFAULTS`), then ``--preset``. So by default the actor learns a residual
over the scripted ``intercept`` team (:mod:`selfplay.teamview.action_prior`) at a quarter of the authority, on the
zero-sum training reward: the training env flies ``clip(prior + 0.25 action, -1, 1)``, and every evaluation,
selection and gate flies the actor the same way (:class:`~selfplay.teamview.opponents.FrozenPolicy` adds the
prior the policy records). Step 0 (action 0) is then the intercept team itself. ``--preset action_prior_scale=S``
gives the residual less (S < 1) or more authority; ``--preset action_prior=null --preset zero_sum=false`` trains
the bare actor over the flow field (the default before the training defaults, and every run in
``results/learning/`` whose ``curve.json`` preset has no prior). ``--action-prior NAME`` is ``--preset
action_prior=NAME``.

It writes ``curve.csv``, ``curve.json`` (with the run's arguments and preset) and ``curve.png`` into
``--out`` (default ``runs/bench_learning/<algo>_seed<seed>``). Nothing is asserted: the figures are measured.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import platform
import sys
import time
from pathlib import Path

import torch

from envs.config import UAVConfig, parse_env_overrides
from policies.presets import AlgoPreset, make_model
from selfplay.analysis.evaluation import (ActionRecorder, episode_kills, episode_margins, evaluate_matchup,
                                         paired_interval, summarize_matches)
from selfplay.league import LeagueConfig, LeagueError
from selfplay.league.controller import (GATE_CRITERIA, MIN_GATE_EPISODES, GatePlay, _parse_overrides, machine_facts,
                                       gate_decision)
from selfplay.teamview.opponents import (FrozenPolicy, IdleTeam, NoisyTeam, copy_actor_weights,
                                         restore_actor_weights)
from selfplay.teamview.action_prior import ACTION_PRIORS, PriorActionEnv
from selfplay.teamview.team_env import TeamEnv, team_layout

EVAL_SEED_BASE = 10_000
VALIDATION_SEED_BASE = 20_000
FIELDS = ("steps", "seconds", "margin", "margin_low", "margin_high", "win_rate", "win_rate_low", "win_rate_high",
          "ties", "kills", "losses", "red_reward", "saturated_share")


def build_preset(algo: str, pairs: list[str]) -> AlgoPreset:
    """The named preset with ``key=value`` overrides, validated as the league validates ``--preset``."""
    try:
        return LeagueConfig(algo=algo, preset_overrides=_parse_overrides(pairs, "--preset")).preset()
    except LeagueError as exc:
        raise ValueError(str(exc)) from exc


def evaluate(player, config: UAVConfig, episodes: int, noise: float, steps: int, seconds: float,
             team: str = "red", seed_base: int = EVAL_SEED_BASE, margins: bool = False) -> dict:
    """``player`` flies ``team`` against idle on the fixed seeds ``seed_base + k``; the figures from ``team``'s
    side (``env_steps``: the episodes' length summed; ``margins``: also ``episode_margins``, each episode's own −
    enemy team reward, in seed order)."""
    recorder = ActionRecorder(player)
    idle = IdleTeam(3 * config.n_per_team)
    pair = (recorder, idle) if team == "red" else (idle, recorder)
    rows = evaluate_matchup(*pair, config, [seed_base + k for k in range(episodes)], noise)
    point = {"steps": steps, "seconds": seconds, **summarize_matches(rows, recorder, team=team),
             "env_steps": int(sum(row["steps"] for row in rows)), "episode_kills": tuple(episode_kills(rows, team))}
    if margins:
        point["episode_margins"] = tuple(episode_margins(rows, team))
    return point


class CheckpointSelection:
    """Keeps the best actor seen so far by its validation figures (win rate, then margin) against idle."""

    def __init__(self, config: UAVConfig, episodes: int, noise: float, team: str) -> None:
        self.config, self.episodes, self.noise, self.team = config, episodes, noise, team
        self.best: FrozenPolicy | None = None
        self.best_key: tuple[float, float] | None = None
        self.best_from: dict = {}
        self.validation_env_steps = 0
        self.offers = 0
        self.changed = False

    def offer(self, model, steps: int, seconds: float) -> None:
        """Validate the model's online and target actors; keep either if it beats the kept one."""
        self.changed = False
        self.offers += 1
        for actor in ("online", "target"):
            player = FrozenPolicy.from_model(model, actor=actor)
            point = evaluate(player, self.config, self.episodes, self.noise, steps, seconds, self.team,
                             seed_base=VALIDATION_SEED_BASE)
            self.validation_env_steps += point["env_steps"]
            key = (point["win_rate"], point["margin"])
            if self.best_key is None or key > self.best_key:
                self.best, self.best_key, self.changed = player, key, True
                self.best_from = {"kept_step": steps, "kept_actor": actor, "validation_win_rate": point["win_rate"],
                                  "validation_margin": point["margin"]}


class ActorGate:
    """Reverts the model's actors to the weights kept at the last gate when the trained actor plays idle worse.

    As the league's gate, both actors play the same fresh validation seeds at every gate (gate g: seeds
    ``20_000 + g * episodes + k``), so the kept actor's figure is measured anew, never the best of many draws.
    """

    ACTORS = ("actor", "actor_target")

    def __init__(self, config: UAVConfig, episodes: int, noise: float, team: str, model,
                 criterion: str = "margin") -> None:
        self.config, self.episodes, self.noise, self.team = config, episodes, noise, team
        self.criterion = criterion
        self.validation_env_steps = 0
        self.gates = self.reverted = 0
        self.kept = copy_actor_weights(model.policy, self.ACTORS)

    def _play(self, player: FrozenPolicy, seed_base: int) -> GatePlay:
        point = evaluate(player, self.config, self.episodes, self.noise, 0, 0.0, self.team, seed_base=seed_base,
                         margins=True)
        self.validation_env_steps += point["env_steps"]
        return GatePlay(point["margin"], round(point["win_rate"] * self.episodes), point["episode_margins"],
                        point["kills"])

    def check(self, model) -> bool:
        """Validate the trained and the kept actor; keep the trained one (True) or load the kept weights back."""
        seed_base = VALIDATION_SEED_BASE + self.gates * self.episodes
        self.gates += 1
        kept = FrozenPolicy.from_model(model)
        kept.actor.load_state_dict(self.kept["actor"])
        # fights: the floor is the flow field's kills (the idle team in the trained team's seat) on the same seeds
        flow = self._play(IdleTeam(3 * self.config.n_per_team), seed_base) if self.criterion == "fights" else None
        keep, _ = gate_decision(self.criterion, self._play(FrozenPolicy.from_model(model), seed_base),
                                self._play(kept, seed_base), flow)
        if keep:
            self.kept = copy_actor_weights(model.policy, self.ACTORS)
            return True
        self.reverted += 1
        restore_actor_weights(model.policy, self.kept)
        return False


def kills_against_idle(point: dict, baseline: dict) -> dict:
    """``point`` with its kills per episode minus idle's, paired by evaluation seed (the same initial state; both
    flew the same seat against idle): ``kills_gain`` and its 95 % t interval ``kills_gain_low`` / ``_high``."""
    gain, low, high = paired_interval(point["episode_kills"], baseline["episode_kills"])
    return {**point, "kills_gain": gain, "kills_gain_low": low, "kills_gain_high": high}


def print_point(point: dict, label: str) -> None:
    gain = (f" (vs idle {point['kills_gain']:+.2f} [{point['kills_gain_low']:+.2f}, {point['kills_gain_high']:+.2f}])"
            if "kills_gain" in point else "")
    print(f"{label:>12}  margin {point['margin']:+8.1f} [{point['margin_low']:+7.1f}, {point['margin_high']:+7.1f}]"
          f"  win {100 * point['win_rate']:5.1f} % [{100 * point['win_rate_low']:4.1f}, "
          f"{100 * point['win_rate_high']:4.1f}]  kills {point['kills']:.2f} [{point['kills_low']:.2f}, "
          f"{point['kills_high']:.2f}]{gain}  losses {point['losses']:.2f}"
          f"  saturated {100 * point['saturated_share']:5.1f} %", flush=True)


def plot(points: list[dict], baseline: dict, path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [p["steps"] for p in points]
    fig, (ax_margin, ax_win) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax_margin.fill_between(steps, [p["margin_low"] for p in points], [p["margin_high"] for p in points], alpha=0.3)
    ax_margin.plot(steps, [p["margin"] for p in points], marker="o", label="trained vs idle")
    ax_margin.axhline(baseline["margin"], color="grey", linestyle="--", label="idle vs idle")
    ax_margin.set_xlabel("env steps")
    ax_margin.set_ylabel("margin over idle (own − enemy)")
    ax_margin.legend()
    ax_win.fill_between(steps, [100 * p["win_rate_low"] for p in points], [100 * p["win_rate_high"] for p in points],
                        alpha=0.3)
    ax_win.plot(steps, [100 * p["win_rate"] for p in points], marker="o")
    ax_win.axhline(100 * baseline["win_rate"], color="grey", linestyle="--")
    ax_win.axhline(65, color="red", linestyle=":", label="65 % target")
    ax_win.set_xlabel("env steps")
    ax_win.set_ylabel("win rate against idle, %")
    ax_win.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python benchmarks/bench_learning.py", description=__doc__.split("\n")[0])
    parser.add_argument("--algo", default="maddpg", help="preset of policies.presets")
    parser.add_argument("--steps", type=int, default=50_000, help="training env steps")
    parser.add_argument("--eval-every", type=int, default=10_000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=100, help="evaluation episodes per point")
    parser.add_argument("--eval-noise", type=float, default=0.1, help="evaluation action noise of both teams")
    parser.add_argument("--seed", type=int, default=0, help="seed of the model and the training env")
    parser.add_argument("--team", default="red", help="the team that trains (red or blue); margins from its side")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE", help="preset field override")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE", help="UAVConfig override")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--out", default=None, help="output folder")
    parser.add_argument("--also-target", action="store_true",
                        help="also evaluate the target actor (the Polyak average of the actor) at every point")
    parser.add_argument("--train-opponent-noise", type=float, default=0.0,
                        help="action noise of the idle team in the training episodes (0: the pure flow field; the "
                             "evaluation's idle always plays with --eval-noise)")
    parser.add_argument("--select-episodes", type=int, default=0,
                        help="checkpoint selection: validation episodes per point (0: off)")
    parser.add_argument("--select-every", type=int, default=None,
                        help="env steps between validations of checkpoint selection (default: --eval-every; must "
                             "divide it)")
    parser.add_argument("--gate-every", type=int, default=None,
                        help="gate: env steps between validations of the trained actor (must divide --eval-every)")
    parser.add_argument("--gate-episodes", type=int, default=0,
                        help="gate: validation episodes against idle per gate (0: off)")
    parser.add_argument("--gate-criterion", default="margin", choices=GATE_CRITERIA,
                        help="gate: keep the trained actor on a margin at least the kept one's (margin), or on at least "
                             "as many validation episodes won, the margin breaking ties (wins), or on a per-episode "
                             "margin gain positive at one-sided 95 %% (confident), or on the wins rule and at least as "
                             "many kills per episode as the kept actor and the flow field on the same seeds (fights), "
                             "or on the confident test and at least the kept actor's kills (confident_fights; the "
                             "league's --gate-criterion)")
    parser.add_argument("--action-prior", default=None, choices=ACTION_PRIORS,
                        help="train and evaluate the actor as a residual over this scripted prior (the same as "
                             "--preset action_prior=NAME; default: the scenario's training defaults, intercept)")
    args = parser.parse_args(argv)
    try:
        for name in ("steps", "eval_every", "eval_episodes", "threads"):
            if getattr(args, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
        if args.team not in ("red", "blue"):
            raise ValueError(f"--team must be red or blue, got {args.team!r}")
        if not args.eval_noise >= 0:
            raise ValueError(f"--eval-noise must be >= 0, got {args.eval_noise}")
        if not args.train_opponent_noise >= 0:
            raise ValueError(f"--train-opponent-noise must be >= 0, got {args.train_opponent_noise}")
        if args.select_episodes < 0:
            raise ValueError(f"--select-episodes must be >= 0, got {args.select_episodes}")
        if args.select_every is None:
            args.select_every = args.eval_every
        if args.select_every < 1 or args.eval_every % args.select_every:
            raise ValueError(f"--select-every must be >= 1 and divide --eval-every ({args.eval_every}), "
                             f"got {args.select_every}")
        if args.gate_episodes < 0:
            raise ValueError(f"--gate-episodes must be >= 0, got {args.gate_episodes}")
        if args.gate_episodes and (args.gate_every is None or args.gate_every < 1
                                   or args.eval_every % args.gate_every):
            raise ValueError(f"--gate-episodes needs --gate-every N, N >= 1 dividing --eval-every ({args.eval_every}),"
                             f" got {args.gate_every}")
        if args.gate_criterion != "margin" and not args.gate_episodes:
            raise ValueError(f"--gate-criterion {args.gate_criterion} needs a gate: add --gate-every N --gate-episodes G")
        if 0 < args.gate_episodes < MIN_GATE_EPISODES[args.gate_criterion]:
            raise ValueError(f"--gate-criterion {args.gate_criterion} needs --gate-episodes >= "
                             f"{MIN_GATE_EPISODES[args.gate_criterion]} (a paired test), got {args.gate_episodes}")
        if args.gate_episodes and args.select_episodes:
            raise ValueError("--gate-episodes and --select-episodes are two different protocols: use one")
        prior_pairs = [] if args.action_prior is None else [f"action_prior={args.action_prior}"]
        preset = build_preset(args.algo, [*args.preset, *prior_pairs])
        config = UAVConfig.from_dict(parse_env_overrides(args.env))
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)
    out = Path(args.out) if args.out else Path("runs") / "bench_learning" / f"{args.algo}_seed{args.seed}"
    out.mkdir(parents=True, exist_ok=True)

    shaping = preset.gamma if preset.potential_shaping else None
    n, local, _ = team_layout(config)
    opponent = (NoisyTeam(IdleTeam(3 * n), args.train_opponent_noise, seed=args.seed)
                if args.train_opponent_noise > 0 else "idle")
    env = TeamEnv(args.team, opponent, config=config, shaping_gamma=shaping, zero_sum=preset.zero_sum,
                  attack_bonus=preset.attack_bonus)
    if preset.action_prior is not None:
        env = PriorActionEnv(env, preset.action_prior, config, preset.action_prior_scale)
    model = make_model(preset, env, n_agents=n, local_obs_dim=local, seed=args.seed,
                       overrides={"replay_buffer_kwargs": {"handle_timeout_termination": True}})
    print(f"preset {preset}\nenv overrides {parse_env_overrides(args.env)}; {platform.processor() or platform.machine()}, "
          f"torch threads {args.threads}", flush=True)

    baseline = evaluate(IdleTeam(3 * n), config, args.eval_episodes, args.eval_noise, 0, 0.0, args.team)
    print_point(baseline, "idle")
    points = [kills_against_idle(evaluate(FrozenPolicy.from_model(model), config, args.eval_episodes,
                                          args.eval_noise, 0, 0.0, args.team), baseline)]
    print_point(points[0], "step 0")
    trained, seconds = 0, 0.0
    extra_actors = ["target"] if args.also_target else []
    extra_points: dict[str, list[dict]] = {actor: [] for actor in extra_actors}
    selection = (CheckpointSelection(config, args.select_episodes, args.eval_noise, args.team)
                 if args.select_episodes else None)
    gate = (ActorGate(config, args.gate_episodes, args.eval_noise, args.team, model, args.gate_criterion)
            if args.gate_episodes else None)
    selected_points: list[dict] = []
    kept_changed = False  # the kept actor changed since its last evaluation
    while trained < args.steps:
        chunk = min(args.eval_every - trained % args.eval_every, args.steps - trained)
        if selection is not None:
            chunk = min(chunk, args.select_every - trained % args.select_every)
        if gate is not None:
            chunk = min(chunk, args.gate_every - trained % args.gate_every)
        start = time.perf_counter()
        model.learn(chunk, reset_num_timesteps=False, progress_bar=False)
        seconds += time.perf_counter() - start
        trained += chunk
        if selection is not None and (trained % args.select_every == 0 or trained == args.steps):
            selection.offer(model, trained, seconds)
            kept_changed = kept_changed or selection.changed
        if gate is not None and (trained % args.gate_every == 0 or trained == args.steps):
            gate.check(model)
        if trained % args.eval_every and trained != args.steps:
            continue
        points.append(kills_against_idle(evaluate(FrozenPolicy.from_model(model), config, args.eval_episodes,
                                                  args.eval_noise, trained, seconds, args.team), baseline))
        print_point(points[-1], f"step {trained}")
        for actor in extra_actors:
            extra_points[actor].append(kills_against_idle(evaluate(
                FrozenPolicy.from_model(model, actor=actor), config, args.eval_episodes, args.eval_noise, trained,
                seconds, args.team), baseline))
            print_point(extra_points[actor][-1], actor)
        if selection is not None:
            if kept_changed or not selected_points:
                point = kills_against_idle(evaluate(selection.best, config, args.eval_episodes, args.eval_noise,
                                                    trained, seconds, args.team), baseline)
            else:  # the same kept actor: the same evaluation
                point = {**selected_points[-1], "steps": trained, "seconds": seconds}
            kept_changed = False
            selected_points.append({**point, **selection.best_from})
            print_point(selected_points[-1], "selected")
            print(f"{'':>12}  kept: the {selection.best_from['kept_actor']} actor of step "
                  f"{selection.best_from['kept_step']} (validation win {100 * selection.best_key[0]:.0f} %)", flush=True)
    print(f"training: {trained} env steps in {seconds:.0f} s ({trained / seconds:.0f} steps/s)")
    if selection is not None:
        print(f"checkpoint selection: {selection.validation_env_steps} validation env steps (no training), "
              f"{args.select_episodes} episodes x 2 actors x {selection.offers} validations")
    if gate is not None:
        print(f"gate: {gate.reverted} of {gate.gates} gates reverted the actor; {gate.validation_env_steps} "
              f"validation env steps (no training), {args.gate_episodes} episodes a gate")

    with open(out / "curve.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS)
        writer.writeheader()
        for point in points:
            writer.writerow({k: point[k] for k in FIELDS})
    record = {"args": vars(args), "preset": dataclasses.asdict(preset), "machine": machine_facts(),
              "baseline": baseline, "curve": points}
    for actor in extra_actors:
        record[f"{actor}_curve"] = extra_points[actor]
    if selection is not None:
        record["selected_curve"] = selected_points
        record["validation_env_steps"] = selection.validation_env_steps
    if gate is not None:
        record["gate"] = {"gates": gate.gates, "reverted": gate.reverted,
                          "validation_env_steps": gate.validation_env_steps}
    (out / "curve.json").write_text(json.dumps(record, indent=2))
    plot(points, baseline, out / "curve.png", f"{args.algo} {' '.join(args.preset)} {' '.join(args.env)}")
    print(f"wrote {out}/curve.csv, curve.json, curve.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
