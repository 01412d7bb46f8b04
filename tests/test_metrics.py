"""Per-run metrics (docs/environment.md#metrics) on a hand-computed example, windows, and CSV parsing (the intervals: tests/test_measure.py)."""

from __future__ import annotations

import json
import math

import pytest

from selfplay.league.metrics import (
    ROUNDS_COLUMNS,
    compute_metrics,
    read_rounds,
    summarize,
    window_rounds,
)

# round, red_reward, blue_reward, winner, trained
# conversions (all, rounds r > 1): 3 (red->blue), 4 (blue->tie), 6 (tie->red), 7 (red->blue), 9, 10 -> 6;
# 2 (red->red) and 5 (tie->tie) are not. Late window 7..10: only 9 and 10 (7 is its first round).
EXAMPLE = [
    (1, -10.0, -12.0, "red", "red+blue"),
    (2, -11.0, -13.0, "red", "blue"),
    (3, -14.0, -9.0, "blue", "blue"),
    (4, -9.0, -9.0, "tie", "red"),
    (5, -7.0, -7.0, "tie", "red+blue"),
    (6, -6.0, -8.0, "red", "red+blue"),
    (7, -20.0, -4.0, "blue", "blue"),
    (8, -21.0, -3.0, "blue", "red"),
    (9, -2.0, -30.0, "red", "red"),
    (10, -5.0, -5.0, "tie", "blue"),
]


def make_rows(example=EXAMPLE):
    rows = []
    for number, red, blue, winner, trained in example:
        rows.append({
            "round": number, "red_reward": red, "blue_reward": blue, "winner": winner, "trained": trained,
            "train_seconds": float(number), "eval_seconds": 0.5, "env_steps": 100, "gradient_steps": 20,
            "red_kills": 1, "blue_kills": 2, "red_arrivals": 0, "blue_arrivals": 1,
        })
    return rows


def write_csv(path, rows):
    lines = [",".join(ROUNDS_COLUMNS)]
    for row in rows:
        lines.append(",".join(str(row[c]) for c in ROUNDS_COLUMNS))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_window_rounds():
    w = window_rounds(100)
    assert (w["all"].start, w["all"].stop) == (1, 101)
    assert (w["late"][0], w["late"][-1], len(w["late"])) == (61, 100, 40)
    assert list(window_rounds(10)["late"]) == [7, 8, 9, 10]
    assert list(window_rounds(5)["late"]) == [4, 5]
    assert list(window_rounds(3)["late"]) == [2, 3]
    assert list(window_rounds(1)["late"]) == [1]
    assert list(window_rounds(0)["all"]) == [] and list(window_rounds(0)["late"]) == []
    for n in range(1, 300):  # rounds r > floor(0.6 R), exactly
        assert window_rounds(n)["late"][0] == math.floor(0.6 * n + 1e-9) + 1
    with pytest.raises(ValueError):
        window_rounds(-1)


def test_hand_computed_all_window():
    m = compute_metrics(make_rows(), "all")
    assert (m["first_round"], m["last_round"], m["n_rounds"]) == (1, 10, 10)
    assert (m["r_wins"], m["b_wins"], m["ties"]) == (4, 3, 3)
    assert m["conversions"] == 6
    assert m["optimal_reward"] == -2.0
    assert m["avg_reward_diff"] == pytest.approx(73 / 10)
    assert m["avg_train_seconds"] == pytest.approx(5.5)
    assert m["avg_eval_seconds"] == pytest.approx(0.5)
    assert m["total_train_seconds"] == pytest.approx(55.0)
    assert (m["env_steps"], m["gradient_steps"]) == (1000, 200)
    assert (m["red_trained_rounds"], m["blue_trained_rounds"]) == (6, 7)
    assert (m["red_kills"], m["blue_kills"], m["blue_arrivals"]) == (10, 20, 10)


def test_hand_computed_late_window_and_border():
    rows = make_rows()
    late = compute_metrics(rows, "late")
    assert (late["first_round"], late["last_round"]) == (7, 10)
    assert (late["r_wins"], late["b_wins"], late["ties"]) == (1, 2, 1)
    assert late["conversions"] == 2  # 9 and 10; the change 6 -> 7 lies on the border and is not counted
    assert late["optimal_reward"] == -2.0
    assert late["avg_reward_diff"] == pytest.approx((16 + 18 + 28 + 0) / 4)
    assert late["avg_train_seconds"] == pytest.approx((7 + 8 + 9 + 10) / 4)
    assert (late["env_steps"], late["gradient_steps"]) == (400, 80)
    assert compute_metrics(rows, range(7, 11)) == late
    assert compute_metrics(rows, range(6, 11))["conversions"] == 3  # now 7 is inside
    assert compute_metrics(rows, range(8, 11))["conversions"] == 2
    # optimal reward of a window without round 9's -2
    assert compute_metrics(rows, range(1, 9))["optimal_reward"] == -3.0


def test_ties_are_their_own_outcome():
    rows = make_rows([(1, 0.0, 0.0, "tie", "red+blue"), (2, 0.0, 0.0, "tie", ""), (3, 1.0, 0.0, "red", ""),
                      (4, 0.0, 0.0, "tie", "")])
    m = compute_metrics(rows, "all")
    assert m["conversions"] == 2  # tie->red, red->tie; tie->tie is none
    assert (m["r_wins"], m["b_wins"], m["ties"]) == (1, 0, 3)


def test_summarize_share_and_json():
    summary = summarize(make_rows())
    assert summary["rounds"] == 10
    assert summary["windows"] == {"all": {"first": 1, "last": 10}, "late": {"first": 7, "last": 10}}
    assert summary["conversion_share"] == pytest.approx(2 / 6)
    assert summary["all"] == compute_metrics(make_rows(), "all")
    text = json.dumps(summary, allow_nan=False)
    assert json.loads(text) == summary

    def plain(value):
        if isinstance(value, dict):
            return all(isinstance(k, str) and plain(v) for k, v in value.items())
        return value is None or type(value) in (int, float, str, bool)
    assert plain(summary)


def test_summarize_without_conversions_and_empty():
    rows = make_rows([(1, 1.0, 0.0, "red", "red+blue"), (2, 1.0, 0.0, "red", "blue"), (3, 2.0, 0.0, "red", "blue")])
    summary = summarize(rows)
    assert summary["all"]["conversions"] == 0 and summary["conversion_share"] is None
    empty = summarize([])
    assert empty["rounds"] == 0 and empty["all"]["avg_reward_diff"] is None
    assert empty["windows"]["late"] == {"first": None, "last": None}
    json.dumps(empty, allow_nan=False)
    with pytest.raises(ValueError):
        summarize(make_rows()[1:])  # rounds 2..10


def test_read_rounds_types_and_errors(tmp_path):
    path = write_csv(tmp_path / "rounds.csv", list(reversed(make_rows())))
    rows = read_rounds(path)
    assert [r["round"] for r in rows] == list(range(1, 11))
    assert rows == make_rows()
    assert type(rows[0]["env_steps"]) is int and type(rows[0]["red_reward"]) is float
    assert read_rounds(tmp_path) == rows  # a run directory works too
    assert summarize(rows) == summarize(make_rows())

    bad = make_rows()
    bad[2]["winner"] = "green"
    with pytest.raises(ValueError, match="winner"):
        read_rounds(write_csv(tmp_path / "bad.csv", bad))
    gap = make_rows()
    del gap[4]
    with pytest.raises(ValueError, match="1..9"):
        read_rounds(write_csv(tmp_path / "gap.csv", gap))
    nan = make_rows()
    nan[0]["red_reward"] = "nan"
    with pytest.raises(ValueError, match="finite"):
        read_rounds(write_csv(tmp_path / "nan.csv", nan))
    (tmp_path / "short.csv").write_text("round,red_reward\n1,2\n")
    with pytest.raises(ValueError, match="lacks"):
        read_rounds(tmp_path / "short.csv")
