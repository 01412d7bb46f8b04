"""Search as a best response: arena copies, the search team, and ``selfplay exploit --method search``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envs.config import UAVConfig
from envs.world import World
from selfplay import scenarios
from selfplay.teamview.match import play_episode, play_match, resolve_player, team_env
from selfplay.teamview.opponents import InterceptTeam, make_opponent
from selfplay.teamview.search import SearchConfig, SearchTeam, search_team
from selfplay.teamview.team_env import TeamEnv

FIRST_DETECTION = 142
"""The step of the first detection when both teams fly the flow field (the default arena; no hit roll before it
matters, so every episode is in the same state until then)."""


def _state(world: World, arena: int | None = None) -> dict[str, np.ndarray]:
    out = {}
    for name in World._ARENA_STATE:
        array = getattr(world, name)
        if arena is not None:
            array = array[:, arena] if name in World._COMPONENT_FIRST else array[arena]
        out[name] = np.array(array)
    out["step_count"] = np.array(world.step_count if arena is None else world.step_count[arena])
    return out


def _twin_generator(rng: np.random.Generator) -> np.random.Generator:
    twin = np.random.default_rng()
    twin.bit_generator.state = rng.bit_generator.state
    return twin


def _assert_same(a: dict, b: dict, where) -> None:
    for name in a:
        assert np.array_equal(a[name], b[name]), (where, name)
        assert a[name].dtype == b[name].dtype, (where, name)


@pytest.mark.parametrize("source_arenas", [None, 3])
def test_an_arena_copy_steps_as_its_original_bit_for_bit(source_arenas):
    """Copies of an arena (of a one-arena world, and arena 1 of a three-arena one) stepped with the same actions and
    generators in the same state give the original's next states, rewards and observations, through hits."""
    config = UAVConfig()
    world = World(config, n_arenas=source_arenas)
    index = 0 if source_arenas is None else 1
    rng = np.random.default_rng(0)
    rngs = rng if source_arenas is None else [np.random.default_rng(k) for k in range(source_arenas)]
    shape = (config.n_agents, 3) if source_arenas is None else (source_arenas, config.n_agents, 3)
    for _ in range(FIRST_DETECTION - 2):
        world.step(np.zeros(shape), rngs)
    source_rng = rngs if source_arenas is None else rngs[index]
    copies, single = world.copy_arena(index, n_copies=4), world.copy_arena(index)
    assert copies.n_arenas == 4 and single.n_arenas is None and single.batch_shape == ()
    copy_rngs = [_twin_generator(source_rng) for _ in range(4)]
    single_rng = _twin_generator(source_rng)
    _assert_same(_state(world, None if source_arenas is None else index), _state(single), "copied")
    actions = np.random.default_rng(5)
    hits = 0
    for step in range(40):
        action = actions.uniform(-1.0, 1.0, (config.n_agents, 3))
        if source_arenas is None:
            facts = world.step(action, rngs)
            original = facts.team_reward
            observed = world.observations()
        else:
            full = np.zeros(shape)
            full[index] = action
            facts = world.step(full, rngs)
            original, observed = facts.team_reward[index], world.observations()[index]
        hits += int(np.count_nonzero(facts.hits if source_arenas is None else facts.hits[index]))
        batch_facts = copies.step(np.broadcast_to(action, (4, config.n_agents, 3)), copy_rngs)
        single_facts = single.step(action, single_rng)
        want = _state(world, None if source_arenas is None else index)
        for arena in range(4):
            _assert_same(want, _state(copies, arena), (step, arena))
            assert np.array_equal(batch_facts.team_reward[arena], original), step
            assert np.array_equal(copies.observations()[arena], observed), step
        _assert_same(want, _state(single), (step, "single"))
        assert np.array_equal(single_facts.team_reward, original) and np.array_equal(single.observations(), observed)
    assert hits > 0  # the copies rolled hits as the original did


def test_arena_copies_are_independent():
    config = UAVConfig()
    world = World(config)
    rng = np.random.default_rng(1)
    for _ in range(20):
        world.step(np.zeros((config.n_agents, 3)), rng)
    before = _state(world)
    copies = world.copy_arena(0, 2)
    for name in World._ARENA_STATE:
        assert not np.shares_memory(getattr(world, name), getattr(copies, name)), name
    for _ in range(5):
        copies.step(np.ones((2, config.n_agents, 3)), [np.random.default_rng(k) for k in range(2)])
    _assert_same(before, _state(world), "original after stepping a copy")
    assert int(copies.step_count[0]) == 25 and world.step_count == 20
    world.step(np.zeros((config.n_agents, 3)), rng)  # the original steps on, the copy stays
    assert np.array_equal(copies.step_count, [25, 25])
    with pytest.raises(ValueError, match="index"):
        world.copy_arena(1)
    with pytest.raises(ValueError, match="n_copies"):
        world.copy_arena(0, 0)


def _lockstep_env(seed: int, steps: int) -> TeamEnv:
    """Red flies the flow field against the intercept team for ``steps`` steps of an episode on ``seed``."""
    env = TeamEnv("red", "intercept", config=UAVConfig(max_steps=400))
    env.reset(seed=seed)
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape))
    return env


def test_the_first_plan_does_not_depend_on_the_real_hit_rolls():
    """Two episodes on different seeds (so different hit rolls to come) in the same state, just before the first
    detection: the search team plans the same, and planning leaves the env's generator and the real opponent's
    memory as they were."""
    config = SearchConfig(candidates=8, horizon=10, iterations=2, replan_every=2)
    plans = []
    for seed in (1, 2):
        env = _lockstep_env(seed, FIRST_DETECTION - 4)
        obs = env._observe()
        rng_state = json.dumps(env.parallel_env.np_random.bit_generator.state, default=int)
        opponent = env.opponent
        memory = np.array(opponent._last)
        team = SearchTeam(config)
        team.observe_game(env, team="red", rival=opponent)
        action, _ = team.predict(obs)
        plans.append((action, team.last_scores))
        assert json.dumps(env.parallel_env.np_random.bit_generator.state, default=int) == rng_state
        assert env.opponent is opponent and np.array_equal(opponent._last, memory)
        assert team.plans == 1
    states = [_state(_lockstep_env(seed, FIRST_DETECTION - 4).parallel_env.world) for seed in (1, 2)]
    _assert_same(*states, "the two episodes' states")
    (first, first_scores), (second, second_scores) = plans
    assert np.array_equal(first, second) and np.array_equal(first_scores, second_scores)
    assert np.count_nonzero(first_scores != first_scores[0])  # the candidates scored differently: it searched


def _flown_actions(player, opponent: str, seed: int):
    """The actions ``player`` flew as red in one episode against ``opponent`` (and the result)."""
    env = team_env("red", scenarios.get("uav_confrontation_v0"), UAVConfig(max_steps=200))
    actions = []
    result = play_episode(env, player, make_opponent(opponent, 12), seed,
                          on_step=lambda e, action, done: action is not None and actions.append(np.array(action)))
    env.close()
    return actions, result


@pytest.mark.parametrize("settings", [dict(candidates=0), dict(iterations=0), dict(candidates=0, base="frozen")])
def test_without_a_budget_it_flies_exactly_its_base_team(settings):
    """candidates=0 or iterations=0: the actions of its base team (intercept; frozen = the intercept opponent's
    own policy), bit for bit, through an episode with kills."""
    searched, result = _flown_actions(search_team(**settings), "intercept", seed=3)
    base, base_result = _flown_actions(InterceptTeam(UAVConfig(max_steps=200)), "intercept", seed=3)
    assert len(searched) == len(base) == result.steps
    assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(searched, base))
    assert result.rewards == base_result.rewards and result.facts == base_result.facts
    assert any(np.count_nonzero(a) for a in base)  # the intercept team steered: a real check
    idle_searched, _ = _flown_actions(search_team(candidates=0, base="idle"), "intercept", seed=3)
    assert all(not np.count_nonzero(a) for a in idle_searched)


@pytest.mark.parametrize("settings, field", [
    (dict(horizon=0), "horizon"), (dict(candidates=-1), "candidates"), (dict(base="greedy"), "base"),
    (dict(candidates=4, elites=5), "elites"), (dict(iterations=-1), "iterations"),
    (dict(horizon=5, replan_every=6), "replan_every"), (dict(offset_scale=0.0), "offset_scale"),
    (dict(tail="value"), "tail"), (dict(segments=0), "segments"), (dict(samples=0), "samples"),
    (dict(seed=-1), "seed"), (dict(horizon=True), "horizon"), (dict(horizon=2.0), "horizon"),
])
def test_bad_settings_raise_naming_the_field(settings, field):
    """The message starts with the field at fault."""
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SearchConfig(**settings)
    with pytest.raises(ValueError, match=rf"^{field}\b"):
        SearchConfig.from_dict(settings)


def test_unknown_settings_and_misuse_are_refused():
    with pytest.raises(ValueError, match="unknown search setting 'depth'"):
        SearchConfig.from_dict({"depth": 3})
    assert SearchConfig(candidates=0, elites=9).elite_count == 9  # elites only bound a budget that exists
    assert SearchConfig().elite_count == 8 and SearchConfig(candidates=1).elite_count == 1
    team = search_team(candidates=2, horizon=2, replan_every=2)
    with pytest.raises(RuntimeError, match="observe_game"):
        team.predict(np.zeros(12 * 31))
    with pytest.raises(ValueError, match="drones"):
        play_match(team, "idle", {"max_cycles": 5}, scenario="mpe2_simple_tag", seed=0)
    with pytest.raises(ValueError, match="another search team"):
        play_match(search_team(candidates=2, horizon=2, replan_every=2),
                   search_team(candidates=2, horizon=2, replan_every=2), UAVConfig(max_steps=5), seed=0)


def test_search_by_name_and_from_either_seat_with_noise():
    """``"search"`` names a default search team; a search team plays the second seat (the env's opponent, inside
    ``TeamEnv.step``) through a noisy wrapper, and the match is reproducible."""
    assert isinstance(resolve_player("search", 12, scenario=scenarios.get("uav_confrontation_v0")), SearchTeam)
    with pytest.raises(ValueError, match="drones"):
        play_match("search", "idle", {"max_cycles": 5}, scenario="mpe2_simple_tag", seed=0)
    config = UAVConfig(max_steps=20)
    by_name = play_match("search", "idle", config, seed=0)
    assert by_name.steps == 20
    results = []
    for _ in range(2):
        team = search_team(candidates=4, horizon=5, replan_every=5)
        results.append(play_match("intercept", team, config, seed=4, noise=0.1))
        assert team.plans == 4
    assert results[0] == results[1]


def test_exploit_search_with_a_bad_setting_exits_2_with_one_line(tmp_path, capsys):
    """Bad search settings are refused before any run is read or anything is written."""
    from selfplay.analysis.exploit import main

    out = tmp_path / "x"
    for argv, message in ((["--method", "search", "--search", "horizon=0"], "--search: horizon must be"),
                          (["--method", "search", "--search", "base=greedy"], "--search: base must be"),
                          (["--method", "search", "--search", "depth=3"], "unknown search setting"),
                          (["--method", "search", "--training", "action_prior_scale=1"], "--training"),
                          (["--search", "horizon=5"], "--method search")):
        assert main([str(tmp_path), "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, (argv, err)
    assert not out.exists()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from selfplay.league import LeagueConfig, run_league

    out = tmp_path_factory.mktemp("search") / "run"
    run_league(LeagueConfig(rounds=2, seed=3, env={"max_steps": 30}, rate_every=0, quiet=True,
                            preset_overrides={"actor_hidden": [16], "critic_hidden": [32], "learning_starts": 10,
                                              "buffer_size": 5000}), out)
    return out


@pytest.mark.slow
def test_exploit_method_search_records_its_settings_and_refuses_others(tiny_run, tmp_path, capsys):
    from selfplay.analysis.exploit import main, read_exploitability

    out = tmp_path / "exploit"
    base = [str(tiny_run), "--out", str(out), "--episodes", "2", "--references", "idle", "--teams", "red",
            "--method", "search", "--search", "candidates=4", "--search", "horizon=5"]
    assert main([*base, "--search", "horizon=0"]) == 2 and not out.exists()
    capsys.readouterr()
    assert main(base) == 0
    rows = read_exploitability(out / "exploitability.csv")
    assert [(r["target"], r["best_response_team"], r["steps"]) for r in rows] == [
        ("run/red/r002", "blue", 0), ("idle", "blue", 0)]
    assert all(r["gain"] == pytest.approx(r["margin"] - r["start_margin"]) for r in rows)
    settings = json.loads((out / "exploit.json").read_text())
    assert settings["method"] == "search" and "algo" not in settings and "steps" not in settings
    assert settings["search"] == {**SearchConfig().to_dict(), "candidates": 4, "horizon": 5}
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    for extra, differs in ((["--search", "candidates=8"], "search"), (["--method", "learned"], "method")):
        argv = [*base, *extra] if extra[0] == "--search" else [a for a in base if a not in (
            "--search", "candidates=4", "horizon=5", "--method", "search")] + extra
        assert main(argv) == 2, extra
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and "other settings" in err and differs in err, (extra, err)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert main(base) == 0  # the same settings resume: nothing played again
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.slow
def test_a_frozen_base_is_the_targets_own_policy(tiny_run):
    """base=frozen: the start is the target snapshot itself flying the other seat (a fresh copy: its prior's memory
    is its own), and the search over it runs against the snapshot."""
    from selfplay.analysis.exploit import evaluation_seeds, search_target
    from selfplay.measure import play_games
    from selfplay.teamview.opponents import load_snapshot

    env = {"max_steps": 200}  # long enough for the prior to steer (and so to remember) in an engagement
    target = load_snapshot(tiny_run, "red")
    assert target.prior is not None  # the drones' default learner flies over the intercept prior
    row = search_target(target, "blue", env, episodes=2, noise=0.1,
                        search=SearchConfig(base="frozen", candidates=4, horizon=5))
    itself = play_games(load_snapshot(tiny_run, "red"), load_snapshot(tiny_run, "red"), evaluation_seeds(2),
                        seats=["blue"], noise=0.1, env_config=UAVConfig(**env))
    assert row["start_margin"] == pytest.approx(np.mean([g.margin for g in itself]), abs=1e-12)
    assert np.isfinite(row["margin"]) and row["steps"] == 0


@pytest.mark.slow
def test_search_against_idle_runs_and_is_scored_over_its_base():
    """A cheap search against ``idle`` on a few full-length episodes: the row's start is exactly the intercept
    team's games on the same seeds, and the figures are those of its games (a smoke check, not a strength claim)."""
    from selfplay.analysis.exploit import evaluation_seeds, search_target
    from selfplay.measure import play_games

    env = {"max_steps": 400}
    search = SearchConfig(candidates=8, horizon=15, iterations=1)
    row = search_target("idle", "red", env, episodes=3, noise=0.0, search=search)
    seeds = evaluation_seeds(3)
    base = play_games("intercept", "idle", seeds, seats=["red"], env_config=UAVConfig(**env))
    searched = play_games(search_team(search), "idle", seeds, seats=["red"], env_config=UAVConfig(**env))
    assert row["start_margin"] == pytest.approx(np.mean([g.margin for g in base]), abs=1e-12)
    assert row["margin"] == pytest.approx(np.mean([g.margin for g in searched]), abs=1e-12)
    assert row["steps"] == 0 and row["episodes"] == 3 and np.isfinite(row["gain"])
    assert all(g.steps > 200 for g in searched)  # whole episodes, engagements included


def test_search_is_a_player_by_name_for_ratings_and_curves_but_never_a_default():
    from selfplay.analysis.curves import CurvesError, check_anchors
    from selfplay.analysis.ratings import RatingsError, scripted_players
    from selfplay.teamview.opponents import SEARCH_PLAYER, flies, make_opponent, scripted_names

    assert SEARCH_PLAYER not in scripted_names() and SEARCH_PLAYER in scripted_names(search=True)
    assert flies(SEARCH_PLAYER, "red") and flies(SEARCH_PLAYER, "blue")
    assert [p.name for p in scripted_players([SEARCH_PLAYER, "idle"])] == [SEARCH_PLAYER, "idle"]
    assert check_anchors([SEARCH_PLAYER, "intercept"], "uav_confrontation_v0") == (SEARCH_PLAYER, "intercept")
    with pytest.raises(RatingsError, match="'search'"):
        scripted_players([SEARCH_PLAYER], "mpe2_simple_tag")
    with pytest.raises(CurvesError, match="'search'"):
        check_anchors([SEARCH_PLAYER], "mpe2_simple_tag")
    with pytest.raises(ValueError, match="plans with the live game"):
        make_opponent(SEARCH_PLAYER, 12)


@pytest.mark.slow
def test_a_tournament_rates_the_search_team_by_name(tmp_path):
    from selfplay.analysis.ratings import run_tournament

    out = run_tournament([], tmp_path / "t", scripted=["search", "idle"], episodes=1, noise=0.0, plots=False)
    assert {(m["red"], m["blue"]) for m in out["matches"]} == {("search", "idle"), ("idle", "search")}
    assert all(m["steps"] > 0 for m in out["matches"])
