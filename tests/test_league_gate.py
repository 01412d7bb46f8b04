"""The league's gate (``gate_episodes``): a team keeps a round's training only if its new actor plays the
opponent at least as well as its round-start actor; columns, in-place revert, determinism, bad input."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import torch as th

from selfplay.league import League, LeagueConfig, LeagueError, main, run_league
from selfplay.league.controller import ROUND_FIELDS, GatePlay, gate_decision, paired_lower_bound
from selfplay.teamview.opponents import FrozenPolicy

TINY_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}


def tiny(**kw):
    return LeagueConfig(mode=kw.pop("mode", "simultaneous"), rounds=kw.pop("rounds", 2), seed=3,
                        env={"max_steps": 40}, preset_overrides=dict(TINY_PRESET), quiet=True, **kw)


def rows_of(out: Path):
    with open(out / "rounds.csv") as handle:
        return list(csv.DictReader(handle))


def actors(league, team):
    policy = league.models[team].policy
    return {name: {k: v.clone() for k, v in getattr(policy, name).state_dict().items()}
            for name in ("actor", "actor_target")}


def same(a, b):
    return all(th.equal(a[name][k], b[name][k]) for name in a for k in a[name])


def scripted_margins(monkeypatch, new, old):
    """Make the gate see the mean margin and wins ``new`` for the freshly trained actor and ``old`` for the
    round-start one (a number: that mean margin and no win)."""
    calls = []

    def fake(self, team, player, opponent, round_index):
        calls.append(team)
        played = new if len(calls) % 2 == 1 else old  # gate() asks for the new actor first
        if not isinstance(played, tuple):
            played = (played, 0)
        return GatePlay(*played) if len(played) == 3 else GatePlay(*played, (played[0],) * 2)

    monkeypatch.setattr(League, "_gate_play", fake)
    return calls


@pytest.mark.parametrize("new, old, verdict", [(-1.0, 0.0, "reverted"), (1.0, 0.0, "kept"), (0.0, 0.0, "kept")])
def test_the_gate_reverts_a_worse_actor_in_place_and_keeps_a_better_one(tmp_path, monkeypatch, new, old, verdict):
    league = League(tiny(gate_episodes=2), tmp_path)
    league.write_round_files(league.play_round(1))
    before = {team: actors(league, team) for team in league.teams}
    optimizer_params = {team: [p for g in league.models[team].actor.optimizer.param_groups for p in g["params"]]
                        for team in league.teams}
    calls = scripted_margins(monkeypatch, new, old)
    row = league.play_round(2)
    assert calls == ["red", "red", "blue", "blue"]
    for team in league.teams:
        assert row[f"{team}_gate"] == verdict and row[f"{team}_gate_gain"] == new - old
        after = actors(league, team)
        assert same(before[team], after) == (verdict == "reverted")
        # the optimizer still holds the policy's own parameter tensors (the revert copied in place)
        assert all(a is b for a, b in zip(optimizer_params[team], league.models[team].actor.parameters()))


@pytest.mark.parametrize("new, old, verdict, gain", [
    # (mean margin, wins): more wins is kept even with a lower mean margin, fewer reverted even with a higher one
    ((-28.0 / 3, 2), (6.0, 1), "kept", 1.0),
    ((6.0, 1), (-28.0 / 3, 2), "reverted", -1.0),
    # as many wins: the margin decides
    ((-1.0, 1), (-1.0, 1), "kept", 0.0),
    ((-0.5, 1), (-1.0, 1), "kept", 0.0),
    ((-2.0, 1), (-1.0, 1), "reverted", 0.0),
])
def test_the_wins_gate_counts_the_episodes_won_and_breaks_ties_by_margin(tmp_path, monkeypatch, new, old,
                                                                         verdict, gain):
    league = League(tiny(gate_episodes=3, gate_criterion="wins"), tmp_path)
    league.write_round_files(league.play_round(1))
    before = actors(league, "red")
    scripted_margins(monkeypatch, new, old)
    row = league.play_round(2)
    assert row["red_gate"] == verdict and row["red_gate_gain"] == gain
    assert same(before, actors(league, "red")) == (verdict == "reverted")


def test_the_margin_gate_is_the_default_and_compares_mean_margins(tmp_path, monkeypatch):
    league = League(tiny(gate_episodes=3), tmp_path)
    assert league.config.gate_criterion == "margin"
    league.write_round_files(league.play_round(1))
    scripted_margins(monkeypatch, (-28.0 / 3, 2), (6.0, 1))  # more wins, a lower mean margin
    row = league.play_round(2)
    assert row["red_gate"] == "reverted" and row["red_gate_gain"] == -28.0 / 3 - 6.0


def test_gated_runs_record_the_gate_and_are_reproducible(tmp_path):
    run_league(tiny(gate_episodes=1, rounds=3, mode="semi-static"), tmp_path / "a")
    run_league(tiny(gate_episodes=1, rounds=3, mode="semi-static"), tmp_path / "b")
    first, second = rows_of(tmp_path / "a"), rows_of(tmp_path / "b")
    assert list(first[0]) == [*ROUND_FIELDS, "red_gate", "red_gate_gain", "blue_gate", "blue_gate_gain"]
    timing = ("train_seconds", "eval_seconds")
    assert [{k: v for k, v in r.items() if k not in timing} for r in first] == \
        [{k: v for k, v in r.items() if k not in timing} for r in second]
    for row in first:
        for team in ("red", "blue"):
            trained = team in row["trained"].split("+")
            assert (row[f"{team}_gate"] in ("kept", "reverted")) == trained
            assert (row[f"{team}_gate_gain"] != "") == trained
    run_league(tiny(rounds=1), tmp_path / "plain")
    assert list(rows_of(tmp_path / "plain")[0]) == list(ROUND_FIELDS)


def test_the_gate_plays_the_same_seeds_for_both_actors(tmp_path, monkeypatch):
    league = League(tiny(gate_episodes=2), tmp_path)
    seeds = []
    real_reset = league.eval_env.reset

    def spy(*args, **kwargs):
        seeds.append(kwargs.get("seed"))
        return real_reset(*args, **kwargs)

    monkeypatch.setattr(league.eval_env, "reset", spy)
    league.gate("red", 1, actors(league, "red"), FrozenPolicy.from_model(league.models["blue"]))
    assert len(seeds) == 4 and seeds[:2] == seeds[2:] and seeds[0] != seeds[1]


def test_bad_gate_values_are_refused(capsys):
    for bad in (-1, 1.5, True):
        with pytest.raises(LeagueError, match="gate-episodes"):
            tiny(gate_episodes=bad)
    assert main(["--gate-episodes", "-2", "--rounds", "1", "--quiet"]) == 2
    assert "gate-episodes" in capsys.readouterr().err


def test_the_gate_can_play_a_scripted_yardstick_instead_of_the_opponent(tmp_path, monkeypatch):
    """``gate_opponent="idle"``: both gate players meet the zero-action team, not the frozen opponent, and the
    run records the choice; the default keeps the trained-against opponent."""
    met = []
    real = League._gate_play

    def spy(self, team, player, opponent, round_index):
        met.append(opponent)
        return real(self, team, player, opponent, round_index)

    monkeypatch.setattr(League, "_gate_play", spy)
    rows = run_league(tiny(gate_episodes=1, gate_opponent="idle"), tmp_path / "idle")
    assert met and all(type(o).__name__ == "IdleTeam" for o in met), {type(o).__name__ for o in met}
    assert all(row[f"{team}_gate"] in ("kept", "reverted") for row in rows for team in ("red", "blue"))
    assert '"gate_opponent": "idle"' in (tmp_path / "idle" / "config.json").read_text()
    met.clear()
    run_league(tiny(gate_episodes=1, rounds=1), tmp_path / "latest")
    assert met and all(isinstance(o, FrozenPolicy) for o in met)


def test_bad_gate_opponents_are_refused(capsys):
    with pytest.raises(LeagueError, match="unknown gate-opponent 'nobody'"):
        tiny(gate_episodes=1, gate_opponent="nobody")
    with pytest.raises(LeagueError, match="needs gate episodes"):
        tiny(gate_opponent="idle")
    assert main(["--gate-opponent", "idle", "--rounds", "1", "--quiet"]) == 2
    assert "--gate-episodes" in capsys.readouterr().err


def test_bad_gate_criteria_are_refused(capsys):
    with pytest.raises(LeagueError, match="unknown gate-criterion 'draws'"):
        tiny(gate_episodes=1, gate_criterion="draws")
    with pytest.raises(LeagueError, match="needs gate episodes"):
        tiny(gate_criterion="wins")
    assert main(["--gate-criterion", "wins", "--rounds", "1", "--quiet"]) == 2
    assert "--gate-episodes" in capsys.readouterr().err
    assert main(["--gate-criterion", "best", "--gate-episodes", "1", "--rounds", "1", "--quiet"]) == 2
    assert "gate-criterion" in capsys.readouterr().err


def test_a_wins_gated_run_records_the_criterion_and_is_reproducible(tmp_path):
    run_league(tiny(gate_episodes=2, gate_criterion="wins", gate_opponent="idle", rounds=2), tmp_path / "a")
    run_league(tiny(gate_episodes=2, gate_criterion="wins", gate_opponent="idle", rounds=2), tmp_path / "b")
    timing = ("train_seconds", "eval_seconds")
    first, second = rows_of(tmp_path / "a"), rows_of(tmp_path / "b")
    assert [{k: v for k, v in r.items() if k not in timing} for r in first] == \
        [{k: v for k, v in r.items() if k not in timing} for r in second]
    assert all(float(row["red_gate_gain"]).is_integer() for row in first)
    assert '"gate_criterion": "wins"' in (tmp_path / "a" / "config.json").read_text()


def test_the_gate_counts_an_episode_won_when_the_team_reward_is_higher(tmp_path):
    """``_gate_play`` on real episodes: its mean margin is the mean of the episodes' own - enemy cumulative team
    rewards, and its wins the episodes where the own one is higher (replayed here with the same seeds)."""
    from selfplay.league.controller import _PURPOSE, _episode_rewards, derive_seed
    from selfplay.teamview.opponents import NoisyTeam, make_opponent

    league = League(tiny(gate_episodes=8, gate_criterion="wins", gate_opponent="idle"), tmp_path)
    player = FrozenPolicy.from_model(league.models["red"])
    idle = make_opponent("idle", league.eval_env.enemy_action_dim)
    margin, wins, episode_margins, kills = league._gate_play("red", player, idle, 4)
    sigma, cfg, margins, red_kills = league.config.resolved_eval_noise, league.config, [], []
    for episode in range(8):
        key = (4, 0, episode)
        steps = list(_episode_rewards(
            league.eval_env, "blue", NoisyTeam(player, sigma, seed=derive_seed(cfg.seed, _PURPOSE["gate"], *key, 0)),
            NoisyTeam(idle, sigma, seed=derive_seed(cfg.seed, _PURPOSE["gate"], *key, 1)),
            derive_seed(cfg.seed, _PURPOSE["gate"], *key)))
        margins.append((sum(r for r, _ in steps), sum(o for _, o in steps)))
        red_kills.append(league.eval_env.episode_facts()["red_kills"])
    assert wins == sum(own > enemy for own, enemy in margins)
    assert kills == pytest.approx(sum(red_kills) / 8)  # the team's own kills, per episode
    assert 0 < wins < 8  # these seeds give both outcomes, so the count is tested
    assert margin == pytest.approx(sum(own - enemy for own, enemy in margins) / 8)
    assert episode_margins == pytest.approx([own - enemy for own, enemy in margins])


@pytest.mark.parametrize("criterion, new, old, keep, gain", [
    ("margin", (1.0, 0), (0.5, 3), True, 0.5), ("margin", (0.5, 3), (1.0, 0), False, -0.5),
    ("margin", (1.0, 0), (1.0, 3), True, 0.0),
    ("wins", (-9.0, 3), (1.0, 2), True, 1.0), ("wins", (9.0, 2), (1.0, 3), False, -1.0),
    ("wins", (1.0, 2), (1.0, 2), True, 0.0), ("wins", (0.5, 2), (1.0, 2), False, 0.0),
])
def test_gate_decision_keeps_by_its_criterion(criterion, new, old, keep, gain):
    assert gate_decision(criterion, GatePlay(*new, ()), GatePlay(*old, ())) == (keep, gain)


def test_the_fights_gate_keeps_a_win_only_with_as_many_kills_as_the_old_actor_and_the_flow_field():
    old, flow = GatePlay(1.0, 2, (), kills=1.5), GatePlay(-3.0, 1, (), kills=1.25)
    # more wins, as many kills
    assert gate_decision("fights", GatePlay(5.0, 3, (), kills=1.5), old, flow) == (True, 1.0)
    assert gate_decision("fights", GatePlay(5.0, 3, (), kills=1.4), old, flow) == (False, 1.0)  # wins bought by fights
    assert gate_decision("fights", GatePlay(0.5, 2, (), kills=2.0), old, flow) == (False, 0.0)  # the wins rule holds
    assert gate_decision("fights", GatePlay(1.0, 2, (), kills=1.5), old, flow) == (True, 0.0)
    # the flow field's kills are a floor of their own: a kept actor that fights less than idle does not pass
    weak_old = GatePlay(1.0, 2, (), kills=0.5)
    assert gate_decision("fights", GatePlay(5.0, 3, (), kills=1.0), weak_old, flow) == (False, 1.0)
    assert gate_decision("fights", GatePlay(5.0, 3, (), kills=1.25), weak_old, flow) == (True, 1.0)
    assert gate_decision("wins", GatePlay(5.0, 3, (), kills=0.0), old) == (True, 1.0)  # wins alone ignores kills
    with pytest.raises(ValueError, match="'fights' needs the flow field's play"):
        gate_decision("fights", GatePlay(5.0, 3, (), kills=2.0), old)
    with pytest.raises(ValueError, match="'fights' needs the kills"):
        gate_decision("fights", GatePlay(5.0, 3, ()), old, flow)


def test_a_fights_gated_league_plays_the_flow_field_as_its_floor_on_drones_only(tmp_path, capsys, monkeypatch):
    from selfplay.league import controller
    from selfplay.teamview.opponents import IdleTeam

    decisions, real_decision = [], controller.gate_decision
    monkeypatch.setattr(controller, "gate_decision",
                        lambda *args: (decisions.append(args), real_decision(*args))[1])
    run_league(tiny(gate_episodes=2, gate_criterion="fights", gate_opponent="idle", rounds=2), tmp_path / "run")
    assert len(decisions) == 4  # simultaneous: both teams train and are gated in both rounds
    league = League(tiny(gate_episodes=2, gate_criterion="fights", gate_opponent="idle"), tmp_path / "replay")
    idle = IdleTeam(12)
    for criterion, new, old, flow in decisions:
        assert criterion == "fights" and flow is not None and flow.kills >= 0.0 and len(flow.episode_margins) == 2
    # the floor is the idle team's own gate play in the trained seat, on the gate's seeds of round 1
    assert league._gate_play("red", idle, idle, 1) == decisions[0][3]
    rows = rows_of(tmp_path / "run")
    assert {row["red_gate"] for row in rows} <= {"kept", "reverted"} and rows[1]["red_gate"] in ("kept", "reverted")
    assert '"gate_criterion": "fights"' in (tmp_path / "run" / "config.json").read_text()
    with pytest.raises(LeagueError, match="fights counts kills: it needs 'uav_confrontation_v0'"):
        LeagueConfig(scenario="mpe2_simple_tag", gate_episodes=2, gate_criterion="fights", quiet=True)
    assert main(["--scenario", "mpe2_simple_tag", "--gate-episodes", "2", "--gate-criterion", "fights",
                 "--rounds", "1", "--quiet"]) == 2
    assert "fights counts kills" in capsys.readouterr().err


def test_the_confident_fights_gate_keeps_a_confident_gain_only_with_as_many_kills_as_the_old_actor():
    old = GatePlay(0.0, 1, (0.0, 1.0, 2.0, 3.0), kills=1.5)
    better = (4.0, 5.2, 5.9, 7.1)  # a gain of about 4 on every seed: confident
    assert gate_decision("confident_fights", GatePlay(5.55, 3, better, kills=1.5), old) == (True, 5.55 - 0.0)
    assert gate_decision("confident_fights", GatePlay(5.55, 3, better, kills=1.75), old)[0]
    assert gate_decision("confident_fights", GatePlay(5.55, 3, better, kills=1.25), old) == (False, 5.55)
    assert gate_decision("confident", GatePlay(5.55, 3, better, kills=1.25), old) == (True, 5.55)
    noisy = (9.0, -8.0, 10.0, -5.0)  # a higher mean the four seeds cannot tell from noise
    assert gate_decision("confident_fights", GatePlay(1.5, 2, noisy, kills=3.0), old) == (False, 1.5 - 0.0)
    with pytest.raises(ValueError, match="'confident_fights' needs the kills of both plays"):
        gate_decision("confident_fights", GatePlay(5.55, 3, better), old)


def test_a_confident_fights_gated_league_runs_on_drones_only(tmp_path, capsys):
    run_league(tiny(gate_episodes=2, gate_criterion="confident_fights", gate_opponent="idle", rounds=2),
               tmp_path / "run")
    rows = rows_of(tmp_path / "run")
    assert {row["red_gate"] for row in rows} <= {"kept", "reverted"} and rows[1]["blue_gate"] in ("kept", "reverted")
    with pytest.raises(LeagueError, match="needs --gate-episodes >= 2"):
        tiny(gate_episodes=1, gate_criterion="confident_fights")
    assert main(["--scenario", "mpe2_simple_tag", "--gate-episodes", "2", "--gate-criterion", "confident_fights",
                 "--rounds", "1", "--quiet"]) == 2
    assert "confident_fights counts kills" in capsys.readouterr().err


def test_gate_decision_refuses_an_unknown_criterion():
    with pytest.raises(ValueError, match="gate criterion must be one of .*'draws'"):
        gate_decision("draws", GatePlay(0.0, 0, ()), GatePlay(0.0, 0, ()))


def test_the_confident_gate_keeps_only_a_gain_a_paired_test_tells_from_noise():
    old = GatePlay(0.0, 1, (-2.0, 0.0, 2.0, 0.0))
    # the same mean gain of +1: steady across the episodes (kept), or one lucky episode (reverted)
    steady = GatePlay(1.0, 2, (-1.0, 1.0, 3.0, 1.0))
    lucky = GatePlay(1.0, 1, (-2.0, 0.0, 6.0, 0.0))
    assert gate_decision("confident", steady, old) == (True, 1.0)
    assert gate_decision("confident", lucky, old) == (False, 1.0)
    assert gate_decision("confident", old, old) == (False, 0.0)  # no change is no improvement
    # the bound is the one-sided Student-t one: mean - t_{0.95, n-1} s / sqrt(n)
    differences = [0.5, 1.5, 1.0, 2.0]
    bound = paired_lower_bound(differences, [0.0] * 4)
    assert bound == pytest.approx(1.25 - 2.3533634 * 0.6454972 / 2.0, rel=1e-6)
    assert paired_lower_bound([1.0, 1.0], [0.0, 0.0]) == 1.0  # every difference the same: the mean
    with pytest.raises(ValueError, match="two equal sequences"):
        paired_lower_bound([1.0], [0.0])
    with pytest.raises(ValueError, match="got 3 and 2"):
        paired_lower_bound([1.0, 2.0, 3.0], [0.0, 0.0])


def test_a_confident_gate_in_the_league_reverts_what_it_cannot_tell_from_noise(tmp_path, monkeypatch):
    league = League(tiny(gate_episodes=4, gate_criterion="confident"), tmp_path)
    league.write_round_files(league.play_round(1))
    before = actors(league, "red")
    scripted_margins(monkeypatch, (1.0, 1, (-2.0, 0.0, 6.0, 0.0)), (0.0, 1, (-2.0, 0.0, 2.0, 0.0)))
    row = league.play_round(2)
    assert row["red_gate"] == "reverted" and row["red_gate_gain"] == 1.0
    assert same(before, actors(league, "red"))
    with pytest.raises(LeagueError, match="confident needs --gate-episodes >= 2"):
        tiny(gate_episodes=1, gate_criterion="confident")
    assert main(["--gate-criterion", "confident", "--gate-episodes", "1", "--rounds", "1", "--quiet"]) == 2
