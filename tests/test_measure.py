"""The measurement core: the match loop, the tie rule, the intervals, the OpenSkill update and the thread rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from selfplay.measure import (TIE, Game, cluster_bootstrap, outcome, paired_t_interval, pinned_threads, play_games,
                              rank_pair, rate_against_fixed, run_bootstrap, score, t_interval, update_pair)
from selfplay.measure.intervals import bootstrap_interval, gain_rates, welch_interval
from selfplay.measure.skill import model
from selfplay.measure.threads import check_threads
from selfplay.teamview.match import play_match


def _game(winner: str, seat: str = "red", own: float = 0.0, other: float = 0.0) -> Game:
    return Game(seat=seat, opponent_seat="blue" if seat == "red" else "red", episode=0, seed=0, noise=0.0,
                own_reward=own, other_reward=other, winner=winner, steps=1)


def test_the_tie_rule_is_one_half_for_either_player():
    assert outcome("red", "red") == 1.0 and outcome("blue", "red") == 0.0
    assert outcome("tie", "red") == outcome("tie", "blue") == TIE == 0.5
    games = [_game("red", own=3.0, other=1.0), _game("tie"), _game("blue", own=-1.0, other=1.0), _game("tie")]
    result = score(games)
    assert result.win_share == pytest.approx((1 + 0.5 + 0 + 0.5) / 4)
    assert result.margin == pytest.approx((2.0 + 0.0 - 2.0 + 0.0) / 4)
    assert result.ties == 2 and result.games == 4
    with pytest.raises(ValueError, match="no games"):
        score([])


def test_play_games_plays_both_seats_on_the_same_seeds_as_play_match_does():
    seeds = [11, 12]
    games = play_games("intercept", "pursuit", seeds, noise=0.1)
    assert [(g.seat, g.seed, g.episode) for g in games] == [("red", 11, 0), ("red", 12, 1), ("blue", 11, 0),
                                                            ("blue", 12, 1)]
    for game in games:
        first, second = ("intercept", "pursuit") if game.seat == "red" else ("pursuit", "intercept")
        direct = play_match(first, second, seed=game.seed, noise=0.1)
        assert game.own_reward == direct.rewards[game.seat]
        assert game.other_reward == direct.rewards[game.opponent_seat]
        assert game.winner == direct.winner and game.facts == direct.facts
        assert game.outcome == outcome(direct.winner, game.seat)
    # the two seats are different games: the rewards are not merely relabelled
    assert [g.own_reward for g in games[:2]] != [g.other_reward for g in games[2:]]


def test_play_games_takes_a_scenarios_own_team_names_and_refuses_a_bad_seat():
    games = play_games("idle", "random", [3], scenario="mpe2_simple_tag", seats=["good"])
    assert [(g.seat, g.opponent_seat) for g in games] == [("good", "adversary")]
    with pytest.raises(ValueError, match="unknown seat 'red'.*adversary, good"):
        play_games("idle", "random", [3], scenario="mpe2_simple_tag", seats=["red"])
    with pytest.raises(ValueError, match="episodes has 1 entries for 2 seeds"):
        play_games("idle", "idle", [1, 2], seats=["red"], episodes=[0])


def test_t_welch_and_bootstrap_intervals():
    # a sample scaled to s / sqrt(n) = 1 has the t quantile t(0.975, n - 1) as its half-width (tables' values)
    for df, expected in ((1, 12.7062), (2, 4.3027), (4, 2.7764), (9, 2.2622), (30, 2.0423), (1000, 1.9623)):
        raw = [float(i * i % 7) for i in range(df + 1)]
        mean = sum(raw) / len(raw)
        sem = math.sqrt(sum((v - mean) ** 2 for v in raw) / (len(raw) - 1) / len(raw))
        centre, low, high = t_interval([v / sem for v in raw])
        assert (high - low) / 2 == pytest.approx(expected, abs=1e-4)
        assert centre == pytest.approx(mean / sem) and low < centre < high
    mean, low, high = t_interval([1.0, 2.0, 3.0, 4.0])
    half = 3.1824463 * math.sqrt(5 / 3) / math.sqrt(4)  # t(0.975, 3) * s / sqrt(n)
    assert mean == 2.5 and (high - low) / 2 == pytest.approx(half, rel=1e-6)
    assert t_interval([1.0]) is None
    # Welch: variances of the means 1/3 and 5/3, df = 216/53, t(0.975, 216/53) = 2.75625
    diff, low, high = welch_interval([1.0, 2.0, 3.0], [2.0, 4.0, 6.0, 8.0])
    assert diff == -3.0
    assert (low, high) == pytest.approx((-3.0 - 2.75625 * math.sqrt(2.0), -3.0 + 2.75625 * math.sqrt(2.0)), abs=1e-4)
    assert welch_interval([1.0, 1.0], [3.0, 3.0]) == (-2.0, -2.0, -2.0)  # no spread: the exact difference
    assert welch_interval([1.0], [2.0, 3.0]) is None
    ratio = lambda a, b: (a.mean() - b.mean()) / abs(b.mean())  # noqa: E731
    first = bootstrap_interval([1.0, 1.1, 0.9], [2.0, 2.2, 1.8], ratio)
    assert first == bootstrap_interval([1.0, 1.1, 0.9], [2.0, 2.2, 1.8], ratio)  # fixed RNG seed
    assert first[0] == pytest.approx(-0.5) and first[1] <= -0.5 <= first[2] < 0
    # with 3 values a side the resampled ratios are discrete; the 2.5 % and 97.5 % points are two of them
    assert first[1] == pytest.approx(-0.5625) and first[2] == pytest.approx(-3 / 7)
    assert bootstrap_interval([1.0, 1.0], [2.0, 2.0], ratio) == (-0.5, -0.5, -0.5)
    assert bootstrap_interval([1.0], [2.0, 3.0], ratio) is None
    # a statistic that is not finite on the data, or on some resamples (here b = (-2, 1, 1)), gives no interval
    safe_ratio = lambda a, b: ratio(a, b) if b.mean() != 0 else math.nan  # noqa: E731
    assert bootstrap_interval([1.0, 2.0], [-1.0, 1.0], safe_ratio) is None
    assert bootstrap_interval([1.0, 2.0], [-2.0, 1.0, 4.0], safe_ratio) is None
    assert t_interval([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)  # no spread: the mean itself
    assert paired_t_interval([2.0, 3.0, 1.0, 4.0], [1.0, 2.0, 1.0, 2.0]) == t_interval([1.0, 1.0, 0.0, 2.0])
    with pytest.raises(ValueError):
        paired_t_interval([1.0, 2.0], [1.0])


def test_the_run_bootstrap_resamples_runs_not_their_values():
    # one run of 100 wins, one of a single loss: resampling values would give a narrow interval near 0.99;
    # resampling the two runs gives means 1 (a, a), 100/101 (a, b) and 0 (b, b)
    mean, low, high = run_bootstrap({"a": [1.0] * 100, "b": [0.0]})
    assert mean == pytest.approx(100 / 101)
    assert (low, high) == (0.0, 1.0)
    assert run_bootstrap({"a": [1.0, 0.0], "b": [0.5]}) == run_bootstrap({"b": [0.5], "a": [1.0, 0.0]})
    with pytest.raises(ValueError, match="run 'b' has no values"):
        run_bootstrap({"a": [1.0], "b": []})


def test_the_crossed_bootstrap_resamples_both_sets_of_runs():
    # the rows are equal: resampling rows alone would give no width; the columns give 0, 0.5 and 1
    mean, low, high = cluster_bootstrap(np.array([[1.0, 0.0], [1.0, 0.0]]))
    assert mean == 0.5 and (low, high) == (0.0, 1.0)
    mean, low, high = cluster_bootstrap(np.array([[1.0, 1.0], [0.0, 0.0]]))
    assert mean == 0.5 and (low, high) == (0.0, 1.0)


def test_gain_rates():
    assert gain_rates(2.0, 4, 20_000) == (0.5, 1.0)
    assert gain_rates(2.0, 0, 0) == (None, None)
    assert gain_rates(None, 4, 100) == (None, None)


def test_one_openskill_update_ranks_by_the_outcome():
    assert rank_pair(1.0) == [0, 1] and rank_pair(0.5) == [0, 0] and rank_pair(0.0) == [1, 0]
    with pytest.raises(ValueError, match="0.25"):
        rank_pair(0.25)
    m = model()
    winner, loser = update_pair(m, m.rating(), m.rating(), 1.0)
    assert winner.mu > 25.0 > loser.mu
    again_loser, again_winner = update_pair(m, m.rating(), m.rating(), 0.0)
    assert again_winner.mu == pytest.approx(winner.mu) and again_loser.mu == pytest.approx(loser.mu)
    tie_a, tie_b = update_pair(m, m.rating(), m.rating(), 0.5)
    assert tie_a.mu == pytest.approx(25.0) and tie_b.mu == pytest.approx(25.0) and tie_a.sigma < 25 / 3
    # against a fixed opponent: wins raise, losses lower, and the order of the games matters only through them
    up = rate_against_fixed([((25.0, 1.0), 1.0)] * 3)
    down = rate_against_fixed([((25.0, 1.0), 0.0)] * 3)
    assert up[0] > 25.0 > down[0]
    assert rate_against_fixed([]) == (25.0, pytest.approx(25 / 3))


def test_pinned_threads_sets_and_restores_the_count():
    import torch

    before = torch.get_num_threads()
    with pinned_threads(1) as threads:
        assert threads == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="torch threads"):
            check_threads(bad)


def test_a_round_is_won_by_the_summed_reward_or_by_the_scenarios_episode_wins():
    from types import SimpleNamespace

    from selfplay import scenarios
    from selfplay.measure.games import round_winner

    def result(winner, rewards):
        return SimpleNamespace(winner=winner, rewards=rewards)

    drones = scenarios.get("uav_confrontation_v0")
    # red wins two episodes by a little, blue one by a lot: the drones sum the rewards
    episodes = [result("red", {"red": 1.0, "blue": 0.0}), result("red", {"red": 1.0, "blue": 0.0}),
                result("blue", {"red": 0.0, "blue": 5.0})]
    assert round_winner(drones, episodes) == "blue"
    tag = scenarios.get("mpe2_simple_tag")
    caught = [result("adversary", {"adversary": 30.0, "good": -10.0}), result("good", {"adversary": 0.0, "good": 0.0}),
              result("adversary", {"adversary": 10.0, "good": -50.0})]
    assert round_winner(tag, caught) == "adversary"  # two catches in three
    assert round_winner(tag, caught[:2]) == "tie"
    with pytest.raises(ValueError, match="no episodes"):
        round_winner(tag, [])
