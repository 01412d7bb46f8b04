"""The UAV league's numbers are pinned: ``rounds.csv`` of tiny leagues, timing columns left out, and the team
view's per-step numbers must equal the fixtures in ``tests/data/uav_rounds/``: integers and text exactly,
floats to a relative 1e-7 (``conftest.FIXTURE_REL``).

The fixtures were written by the code of commit e5a9eb1 (before the scenario layer) with
``python3 tests/test_uav_regression.py --regenerate``; any later change that moves a UAV number fails here.
``semi_static_default_prior`` (the scenario's training defaults: the residual over the intercept prior,
zero-sum) was added with ``--regenerate semi_static_default_prior`` by the commit that made them the default.
Regenerate only for a change that is meant to change the numbers, and say so in docs/experiments.md.

On the machine that wrote them, with the same package versions and torch thread count (the test pins 1
thread), the numbers are the same to the last bit; another CPU's kernels round differently in the last bits
(SIMD width, BLAS dispatch), hence the tolerance on floats. The rounds' CSVs are of the machine of earlier stops; the
team-view traces were rewritten with e5a9eb1's code on an AMD EPYC (AVX2) one when the traces changed from
digests to numbers.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import pytest
import torch as th

from selfplay.scenarios.uav import UAV_BARE_LEARNER

ROOT = Path(__file__).resolve().parent
FIXTURES = ROOT / "data" / "uav_rounds"
TIMING_COLUMNS = ("train_seconds", "eval_seconds")
# the learner's values of the commit that wrote the fixtures, pinned: the fixtures check the code path, and a
# change of the presets' or the scenario's training defaults (docs/experiments.md) must not move them
PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000,
          "preactivation_penalty": 1.0}
TRAINING = {"potential_shaping": False, **UAV_BARE_LEARNER}
# the scenario's training defaults (the residual over the intercept prior, zero-sum), pinned from the commit that
# made them the default (its fixture written then; docs/design.md)
PRIOR_PRESET = {"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10, "buffer_size": 5000}
CASES = {
    "semi_static_maddpg": dict(mode="semi-static", rounds=5, eval_noise=0.3),
    "simultaneous_matd3": dict(mode="simultaneous", rounds=3, algo="matd3"),
    "semi_static_shaped_zero_sum": dict(mode="semi-static", rounds=4, eval_episodes=2,
                                        training_overrides=dict(TRAINING, potential_shaping=True, zero_sum=True)),
    "semi_static_default_prior": dict(mode="semi-static", rounds=5, preset_overrides=dict(PRIOR_PRESET),
                                      training_overrides={}),
}


def league_config(case: str):
    from selfplay.league import LeagueConfig

    kwargs = dict(CASES[case])
    preset = kwargs.pop("preset_overrides", dict(PRESET))
    training = kwargs.pop("training_overrides", dict(TRAINING))
    return LeagueConfig(seed=3, env={"max_steps": 300}, preset_overrides=preset, training_overrides=training,
                        rate_every=0, quiet=True, **kwargs)


def rows_without_timing(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with open(path, newline="") as handle:
        reader = csv.DictReader(handle)
        rows = [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in reader]
        fields = [f for f in reader.fieldnames or () if f not in TIMING_COLUMNS]
    return fields, rows


def run_case(case: str, out: Path) -> Path:
    from selfplay.league import run_league

    threads = th.get_num_threads()
    th.set_num_threads(1)
    try:
        run_league(league_config(case), out)
    finally:
        th.set_num_threads(threads)
    return out / "rounds.csv"


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.slow
def test_uav_rounds_csv_is_unchanged(case, tmp_path, matches_fixture):
    expected_fields, expected = rows_without_timing(FIXTURES / f"{case}.csv")
    fields, rows = rows_without_timing(run_case(case, tmp_path / case))
    assert fields == expected_fields
    matches_fixture(rows, expected)


TEAM_ENV_CASES = {
    "red_random": dict(team="red", opponent="random", kwargs={}),
    "blue_random_paper_obs": dict(team="blue", opponent="random", kwargs={"obs_mode": "paper", "n_per_team": 3}),
    "red_shaped_zero_sum": dict(team="red", opponent="random", kwargs={"shaping_gamma": 0.95, "zero_sum": True}),
}


def team_env_trace(case: str) -> dict:
    """One 120-step episode of the UAV team view under seeded random actions, step by step: the reward, the
    observation's sum and sum of squares, the sum of every ``info`` value (every key, every step), and the
    episode's end facts."""
    import numpy as np

    from selfplay.teamview.team_env import TeamEnv

    spec = TEAM_ENV_CASES[case]
    env = TeamEnv(spec["team"], spec["opponent"], max_steps=120, **spec["kwargs"])
    rng = np.random.default_rng(7)
    obs, info = env.reset(seed=11)
    trace: dict = {"obs": [], "reward": [], "info": [], "info_keys": sorted(info)}

    def record(obs: np.ndarray, info: dict) -> None:
        values = np.asarray(obs, dtype=np.float64)
        trace["obs"].append([float(values.sum()), float((values * values).sum())])
        trace["info"].append([float(np.sum(np.asarray(info[key], dtype=np.float64))) for key in sorted(info)])

    record(obs, info)
    done, steps = False, 0
    while not done:
        obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        trace["reward"].append(float(reward))
        record(obs, info)
        done, steps = terminated or truncated, steps + 1
    trace["steps"] = steps
    trace["obs_shape"] = list(env.observation_space.shape)
    trace["end"] = {k: info[k] for k in ("kills", "losses", "arrivals", "enemy_arrivals", "episode_reward")}
    return trace


@pytest.mark.parametrize("case", sorted(TEAM_ENV_CASES))
def test_uav_team_view_trace_is_unchanged(case, matches_fixture):
    expected = json.loads((FIXTURES / "team_env_traces.json").read_text())[case]
    trace = team_env_trace(case)
    assert trace.keys() == expected.keys()
    for key in expected:
        matches_fixture(trace[key], expected[key])


def test_the_fixture_comparison_allows_rounding_only(matches_fixture):
    row = {"round": "3", "winner": "red", "red_reward": "-672.6873027250978"}
    matches_fixture([{**row, "red_reward": "-672.6873048320917"}], [row])  # another CPU's last bits
    for changed in ({"red_reward": "-672.70"}, {"round": "4"}, {"winner": "blue"}):
        with pytest.raises(AssertionError, match="item 0 differs"):
            matches_fixture([{**row, **changed}], [row])
    matches_fixture({"reward": [1.0, -2.5]}, {"reward": [1.0 + 1e-12, -2.5]})
    with pytest.raises(AssertionError):
        matches_fixture({"reward": [1.0, -2.5]}, {"reward": [1.0, -2.5, 0.0]})
    with pytest.raises(AssertionError):
        matches_fixture({"kills": 1}, {"kills": 2})


def regenerate(cases: list[str] | None = None) -> None:
    """Write the fixtures of ``cases`` (default: every league case and the team-view traces)."""
    import tempfile

    FIXTURES.mkdir(parents=True, exist_ok=True)
    unknown = sorted(set(cases or ()) - set(CASES))
    if unknown:
        sys.exit(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(sorted(CASES))}")
    for case in sorted(cases or CASES):
        with tempfile.TemporaryDirectory() as tmp:
            fields, rows = rows_without_timing(run_case(case, Path(tmp) / case))
        with open(FIXTURES / f"{case}.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {FIXTURES / f'{case}.csv'} ({len(rows)} rounds)")
    if cases:
        return
    traces = {case: team_env_trace(case) for case in sorted(TEAM_ENV_CASES)}
    (FIXTURES / "team_env_traces.json").write_text(json.dumps(traces) + "\n")
    print(f"wrote {FIXTURES / 'team_env_traces.json'}")


if __name__ == "__main__":
    if sys.argv[1:2] != ["--regenerate"]:
        sys.exit("usage: python3 tests/test_uav_regression.py --regenerate [CASE ...]")
    sys.path.insert(0, str(ROOT.parent))
    regenerate(sys.argv[2:] or None)
