"""The same games scored by every tool give the same win share (ties ½) and margin.

Every tool's episodes are replaced by one fixed table of games (a fake ``play_match`` under the measurement
core's ``play_games``), and each tool is given the same seeds. Player A (the scripted name ``idle``) meets
player B (``random``) from both seats; the table has wins, losses and ties in both seats. Head to head, the
tournament, exploitability's evaluation, the strength curves and the evaluation helpers must all report A's
win share and margin as the table gives them.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from envs.config import UAVConfig
from selfplay.teamview.match import MatchResult

A, B = "idle", "random"
SEEDS = [5, 6, 7, 8, 9, 10]
NOISE = 0.1


def _rewards(seed: int, a_seat: str) -> tuple[float, float]:
    """(A's summed reward, B's) in a game on ``seed`` with A flying ``a_seat``: wins, ties and losses in both
    seats."""
    if a_seat == "red":
        return float(seed % 3), float((2 * seed) % 3)
    return float((seed + 1) % 4), float(seed % 2) * 2.0


def _expected() -> tuple[float, float]:
    outcomes, margins = [], []
    for seat in ("red", "blue"):
        for seed in SEEDS:
            a, b = _rewards(seed, seat)
            outcomes.append(1.0 if a > b else 0.5 if a == b else 0.0)
            margins.append(a - b)
    assert 0.5 in outcomes and 1.0 in outcomes and 0.0 in outcomes  # the table holds every outcome
    return float(np.mean(outcomes)), float(np.mean(margins))


def _fake_play_match(first, second, env_config=None, *, seed=0, noise=0.0, scenario=None, noise_seeds=None):
    assert {first, second} == {A, B}, (first, second)
    a_seat = "red" if first == A else "blue"
    a, b = _rewards(int(seed), a_seat)
    rewards = {"red": a, "blue": b} if a_seat == "red" else {"red": b, "blue": a}
    winner = "tie" if a == b else max(rewards, key=rewards.get)
    return MatchResult(teams=("red", "blue"), winner=winner, rewards=rewards, steps=1,
                       facts={"red_kills": 0, "blue_kills": 0, "red_arrivals": 0, "blue_arrivals": 0},
                       seed=int(seed), noise=float(noise))


@pytest.fixture()
def fixed_games(monkeypatch):
    import selfplay.teamview.match as match

    monkeypatch.setattr(match, "play_match", _fake_play_match)
    return _expected()


def test_head_to_head_scores_the_table(fixed_games, monkeypatch, tmp_path):
    from selfplay.analysis import head_to_head
    import selfplay.teamview.opponents as opponents

    monkeypatch.setattr(head_to_head, "_episode_seeds", lambda episodes: SEEDS[:episodes])
    monkeypatch.setattr(opponents, "load_snapshot", lambda path, team, round=None: A if "semi" in str(path) else B)
    config = {"env_resolved": UAVConfig().to_dict(), "eval_noise_used": NOISE}
    runs = [SimpleNamespace(path=Path(f"/runs/{mode}_seed1"), mode=mode, algo="maddpg", obstacle_speed=0.05,
                            scenario="uav_confrontation_v0", rows=[{}], config=config, is_uav=True)
            for mode in ("semi-static", "simultaneous")]
    rows = head_to_head.play_head_to_head(runs, tmp_path, episodes=len(SEEDS))
    (result,) = head_to_head.summarize(head_to_head.read_head_to_head(tmp_path / "head_to_head.csv"))
    share, margin = fixed_games
    assert result.win_share[0] == pytest.approx(share) and result.margin[0] == pytest.approx(margin)
    assert len(rows) == 2 * len(SEEDS)


def test_the_tournament_scores_the_table(fixed_games, monkeypatch, tmp_path):
    from selfplay.analysis import ratings

    monkeypatch.setattr(ratings, "episode_seeds", lambda seed, episodes: SEEDS[:episodes])
    result = ratings.run_tournament([], tmp_path, scripted=[A, B], episodes=len(SEEDS), noise=NOISE, plots=False)
    players = result["players"]
    rates = ratings.win_rates(players, result["matches"])
    index = {p.name: i for i, p in enumerate(players)}
    margins = [(m["red_reward"] - m["blue_reward"]) * (1 if m["red"] == A else -1) for m in result["matches"]]
    share, margin = fixed_games
    assert rates[index[A], index[B]] == pytest.approx(share)
    assert rates[index[B], index[A]] == pytest.approx(1.0 - share)
    assert float(np.mean(margins)) == pytest.approx(margin)


def test_exploits_evaluation_scores_the_table(fixed_games, monkeypatch):
    from selfplay.analysis import exploit
    import selfplay.league.training as training

    monkeypatch.setattr(exploit, "evaluation_seeds", lambda episodes: SEEDS[:episodes])
    monkeypatch.setattr(training, "train_team", lambda *args, **kwargs: A)  # the "best response" is A itself
    rows = [exploit.exploit_target(B, seat, UAVConfig().to_dict(), steps=1, episodes=len(SEEDS), seed=0, noise=NOISE)
            for seat in ("red", "blue")]
    share, margin = fixed_games
    assert np.mean([row["win_rate"] for row in rows]) == pytest.approx(share)
    assert np.mean([row["start_win_rate"] for row in rows]) == pytest.approx(share)
    assert np.mean([row["margin"] for row in rows]) == pytest.approx(margin)


def test_the_evaluation_helpers_score_the_table(fixed_games):
    from selfplay.analysis.evaluation import evaluate_matchup, summarize_matches

    config = UAVConfig()
    red = summarize_matches(evaluate_matchup(A, B, config, SEEDS, NOISE), team="red")
    blue = summarize_matches(evaluate_matchup(B, A, config, SEEDS, NOISE), team="blue")
    share, margin = fixed_games
    assert (red["win_rate"] + blue["win_rate"]) / 2 == pytest.approx(share)
    assert (red["margin"] + blue["margin"]) / 2 == pytest.approx(margin)


def test_the_strength_curves_score_the_table(fixed_games, monkeypatch):
    from selfplay.analysis import curves
    import selfplay.teamview.opponents as opponents

    facts = SimpleNamespace(noise=NOISE, path=Path("/runs/semi-static_seed1"), env=UAVConfig(),
                            scenario="uav_confrontation_v0", name="semi-static_seed1", mode="semi-static",
                            obstacle_speed=0.05, seed=1, gradient_steps={})
    monkeypatch.setattr(curves, "load_run", lambda run_dir: facts)
    monkeypatch.setattr(curves, "episode_seeds", lambda episodes: SEEDS[:episodes])
    monkeypatch.setattr(opponents, "load_snapshot", lambda path, team, round=None: A)  # the snapshot is A
    rows = [row for team in ("red", "blue")
            for row in curves.play_snapshot(("run", team, 100, (B,), len(SEEDS), None, 1))]
    for row in rows:
        row["key"] = row["run"]
    figures = curves.snapshot_figures(rows)
    share, margin = fixed_games
    assert np.mean([figures[("semi-static_seed1", team, 100)].panel_share for team in ("red", "blue")]) == \
        pytest.approx(share)
    assert np.mean([figures[("semi-static_seed1", team, 100)].panel_margin for team in ("red", "blue")]) == \
        pytest.approx(margin)
