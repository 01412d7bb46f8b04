"""The benchmark scripts run end to end (tiny settings; what they print is measured, never asserted)."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import pytest

BENCHMARKS = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"


def load_script(name: str):
    """A benchmark script of ``benchmarks/`` imported as a module (they are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _load():
    return load_script("bench_env")


@pytest.mark.slow
def test_bench_env_prints_rates_and_the_ratio(capsys):
    assert _load().main(["--steps", "20", "--repeats", "2", "--chunk-seconds", "0.005"]) == 0
    out = capsys.readouterr().out
    assert out.count("steps/s") == 3
    assert "ratio ours/mpe2 = " in out and "the 5x target" in out


@pytest.mark.parametrize("argv", [["--steps", "0"], ["--repeats", "0"], ["--chunk-seconds", "0"]])
def test_bench_env_rejects_bad_arguments(argv):
    with pytest.raises(SystemExit) as exit_info:
        _load().main(argv)
    assert exit_info.value.code == 2


def _load_learning():
    return load_script("bench_learning")


@pytest.mark.slow
def test_bench_learning_writes_the_curve(tmp_path, capsys):
    argv = ["--steps", "120", "--eval-every", "60", "--eval-episodes", "2", "--env", "max_steps=30",
            "--preset", "learning_starts=20", "--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[8]",
            "--preset", "buffer_size=500", "--also-target", "--out", str(tmp_path)]
    assert _load_learning().main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("margin") == 6  # idle, then steps 0, 60 and 120, and the target actor at 60 and 120
    assert out.count("target  margin") == 2
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert rows[0].startswith("steps,") and [r.split(",")[0] for r in rows[1:]] == ["0", "60", "120"]
    assert (tmp_path / "curve.png").stat().st_size > 0
    record = json.loads((tmp_path / "curve.json").read_text())
    assert record["training"] == {"action_prior": "intercept", "action_prior_scale": 0.25, "zero_sum": True,
                                  "potential_shaping": True}  # the drones' training defaults, as the league's
    assert record["preset"]["actor_hidden"] == [8] and record["env"]["max_steps"] == 30
    # one seed gives one run: the same points again (but the seconds)
    assert _load_learning().main([*argv[:-2], "--out", str(tmp_path / "again")]) == 0
    again = json.loads((tmp_path / "again" / "curve.json").read_text())

    def untimed(points):
        return [{k: v for k, v in p.items() if k != "seconds"} for p in points]
    assert untimed(again["curve"]) == untimed(record["curve"]) and untimed(again["target_curve"]) == untimed(
        record["target_curve"])


@pytest.mark.slow
def test_bench_learning_selects_checkpoints_on_validation_seeds(tmp_path, capsys):
    import json

    from envs.config import UAVConfig
    from policies import make_model
    from selfplay.teamview.team_env import TeamEnv

    module = _load_learning()
    argv = ["--steps", "120", "--eval-every", "60", "--eval-episodes", "2", "--env", "max_steps=30",
            "--preset", "learning_starts=20", "--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[8]",
            "--preset", "buffer_size=500", "--out", str(tmp_path), "--select-episodes", "3"]
    assert module.main(argv) == 0
    out = capsys.readouterr().out
    assert out.count("selected  margin") == 2 and "validation env steps" in out
    record = json.loads((tmp_path / "curve.json").read_text())
    selected = record["selected_curve"]
    assert [p["steps"] for p in selected] == [60, 120]
    assert all(p["kept_actor"] in ("online", "target") and p["kept_step"] in (60, 120) for p in selected)
    assert record["validation_env_steps"] == 2 * 2 * 3 * 30  # 2 points x 2 actors x 3 episodes of 30 steps
    seen = []
    real = module.evaluate_matchup
    module.evaluate_matchup = lambda *a, **k: (seen.append(list(a[3])), real(*a, **k))[1]
    try:
        module.CheckpointSelection(UAVConfig(max_steps=30), 3, 0.1, "red").offer(
            make_model("maddpg", TeamEnv("red", "idle", max_steps=30), overrides={"buffer_size": 100}), 0, 0.0)
    finally:
        module.evaluate_matchup = real
    assert seen == [[20_000, 20_001, 20_002]] * 2  # validation seeds, never the evaluation seeds 10_000 + k
    assert module.main([*argv[:-1], "-1"]) == 2
    assert module.main([*argv, "--select-every", "40"]) == 2  # must divide --eval-every
    assert module.main([*argv, "--select-every", "30"]) == 0
    record = json.loads((tmp_path / "curve.json").read_text())
    assert record["validation_env_steps"] == 4 * 2 * 3 * 30  # validations at 30, 60, 90, 120
    assert [p["steps"] for p in record["selected_curve"]] == [60, 120]
    assert {p["kept_step"] for p in record["selected_curve"]} <= {30, 60, 90, 120}


TINY = ["--preset", "learning_starts=20", "--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[8]",
        "--preset", "buffer_size=500"]


@pytest.mark.parametrize("algo", ["maddpg", "matd3"])
def test_bench_learning_trains_the_leagues_learner(algo):
    """The training env and model are the league's (make_team_env, make_team_model) under the run's LeagueConfig,
    seeded as train_team seeds them: evaluations between the chunks of training leave its streams as they were
    (matd3's target smoothing draws from torch's, which freezing an actor draws from), so the trained weights are
    train_team's with the same arguments."""
    import torch as th

    from selfplay.league import make_team_env, make_team_model, train_team
    from selfplay.teamview.opponents import NoisyTeam

    module = _load_learning()
    config = module.league_config(algo, 3, TINY[1::2], [], ["max_steps=30", "obstacle_max_speed=0.1"])
    assert config.obstacle_speed == 0.1 and config.env_config().max_steps == 30
    league_env = make_team_env(config, "red")
    league_model = make_team_model(config, "red", league_env)
    env, model = module.build(config, "red")  # after the other model: building one reseeds the global streams
    assert type(env) is type(league_env) and model.policy.action_prior == "intercept"  # the training defaults
    first = {k: v.clone() for k, v in model.policy.state_dict().items()}
    assert all(th.equal(v, league_model.policy.state_dict()[k]) for k, v in first.items())
    model.learn(50, reset_num_timesteps=False, progress_bar=False)
    with module.training_streams_kept():
        for actor in ("online", "target"):
            module.evaluate(module.frozen_actor(model, actor), config.env_config(), 1, 0.1, 0, 0.0)
    model.learn(70, reset_num_timesteps=False, progress_bar=False)
    tiny = {"learning_starts": 20, "actor_hidden": [8], "critic_hidden": [8], "buffer_size": 500}
    reference = train_team("red", "idle", 120, 3, algo=algo, preset=tiny, env={"max_steps": 30}, obstacle_speed=0.1)
    trained = model.policy.state_dict()
    assert all(th.equal(v, reference.policy.state_dict()[k]) for k, v in trained.items())
    assert not all(th.equal(v, first[k]) for k, v in trained.items())  # it did train
    # the target actor is the Polyak average, not the online actor
    target = module.frozen_actor(model, "target").state_dict()
    assert all(th.equal(v, model.policy.actor_target.state_dict()[k]) for k, v in target.items())
    assert not all(th.equal(v, model.policy.actor.state_dict()[k]) for k, v in target.items())
    with pytest.raises(ValueError, match="actor"):
        module.frozen_actor(model, "average")
    # the bare actor flies no prior; a noisy idle draws from a stream of the run seed
    bare = module.league_config("maddpg", 3, TINY[1::2], ["action_prior=null", "zero_sum=false"], ["max_steps=30"])
    env, model = module.build(bare, "blue", opponent_noise=0.2)
    assert model.policy.action_prior is None and env.unwrapped is env and env.team == "blue"
    noisy = env.opponent
    assert isinstance(noisy, NoisyTeam) and noisy.sigma == 0.2
    again = module.build(bare, "blue", opponent_noise=0.2)[0].opponent
    assert noisy.rng.normal() == again.rng.normal()


@pytest.mark.slow
def test_bench_learning_trains_the_same_whatever_it_evaluates(tmp_path):
    """One seed, one training: the target actor's points and checkpoint selection's validations change no training
    (matd3: its target smoothing draws from the stream freezing an actor draws from)."""
    argv = ["--algo", "matd3", "--steps", "120", "--eval-every", "60", "--eval-episodes", "2", "--env",
            "max_steps=30", *TINY]
    script = _load_learning()
    assert script.main([*argv, "--out", str(tmp_path / "plain")]) == 0
    assert script.main([*argv, "--also-target", "--select-episodes", "2", "--select-every", "30",
                        "--out", str(tmp_path / "busy")]) == 0
    plain, busy = (json.loads((tmp_path / name / "curve.json").read_text())["curve"] for name in ("plain", "busy"))
    assert [{k: v for k, v in p.items() if k != "seconds"} for p in plain] == [
        {k: v for k, v in p.items() if k != "seconds"} for p in busy]


@pytest.mark.parametrize("flag", ["--gate-every", "--gate-episodes", "--gate-criterion", "--action-prior",
                                  "--snapshot-actor"])
def test_bench_learning_has_no_removed_option(tmp_path, flag):
    with pytest.raises(SystemExit) as exit_info:
        _load_learning().main([flag, "1", "--out", str(tmp_path)])
    assert exit_info.value.code == 2


def test_bench_learning_trains_the_blue_team_from_its_side(tmp_path, capsys):
    import json

    argv = ["--steps", "60", "--eval-every", "60", "--eval-episodes", "3", "--env", "max_steps=30", "--team", "blue",
            "--preset", "learning_starts=20", "--preset", "actor_hidden=[8]", "--preset", "critic_hidden=[8]",
            "--preset", "buffer_size=500", "--out", str(tmp_path)]
    assert _load_learning().main(argv) == 0
    record = json.loads((tmp_path / "curve.json").read_text())
    baseline, start = record["baseline"], record["curve"][0]
    # blue's margin is blue − red: idle against idle from blue's seat is the negated red-seat margin, and the
    # untrained (zero-action) blue team plays exactly as idle does
    assert baseline["own_reward"] != baseline["red_reward"]
    assert start["margin"] == baseline["margin"] and start["kills"] == baseline["kills"]
    # every point stores each evaluation episode's kills; the zero-action start kills exactly as idle does, seed by
    # seed, so its paired gain is zero with a zero-width interval
    assert len(start["episode_kills"]) == 3 and start["episode_kills"] == baseline["episode_kills"]
    assert record["machine"]["machine"]  # the CPU it computed on
    assert sum(start["episode_kills"]) / 3 == pytest.approx(start["kills"])
    assert (start["kills_gain"], start["kills_gain_low"], start["kills_gain_high"]) == (0.0, 0.0, 0.0)
    trained = record["curve"][-1]
    assert trained["kills_gain"] == pytest.approx(trained["kills"] - baseline["kills"])
    red_side = _load_learning().evaluate(_load_learning().IdleTeam(12), _load_learning().UAVConfig(max_steps=30),
                                         3, 0.1, 0, 0.0)
    assert baseline["margin"] == pytest.approx(-red_side["margin"])


@pytest.mark.parametrize("argv, message", [(["--steps", "0"], "--steps"), (["--preset", "depth=3"], "depth"),
                                           (["--algo", "ppo"], "ppo"), (["--team", "green"], "--team"),
                                           (["--training", "depth=3"], "depth"),
                                           (["--training", "zero_sum=maybe"], "zero_sum"),
                                           (["--env", "obstacle_max_speed=-1"], "obstacle_max_speed")])
def test_bench_learning_rejects_bad_arguments(tmp_path, capsys, argv, message):
    assert _load_learning().main([*argv, "--out", str(tmp_path)]) == 2
    assert message in capsys.readouterr().err


def _throughput_module():
    return load_script("bench_throughput")


@pytest.mark.slow
def test_bench_throughput_prints_every_part(capsys):
    assert _throughput_module().main(["--seconds", "0.02", "--repeats", "1", "--arenas", "1", "4"]) == 0
    out = capsys.readouterr().out
    for label in ("mpe2 simple_tag", "vector_env B=4", "x mpe2", "TeamVecEnv B=4", "x TeamEnv",
                  "stock SB3 DDPG", "/ stock DDPG", "/ stock TD3", "maddpg, SB3 step", "/ SB3 step",
                  "matd3, fast step", "FrozenPolicy.predict", "/ SB3", "SB3 policy.predict",
                  "InterceptTeam.over (lean rule)", "/ plain rule"):
        assert label in out, label


@pytest.mark.parametrize("argv", [["--seconds", "0"], ["--repeats", "0"], ["--arenas", "0"], ["--threads", "0"],
                                  ["--clock", "sun"]])
def test_bench_throughput_rejects_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        _throughput_module().main(argv)
    assert exc.value.code == 2


@pytest.mark.slow
def test_bench_league_measures_the_code_paths_in_turn_and_checks_they_play_the_same_rounds(capsys, monkeypatch):
    """Both paths play the same rounds, gradient steps included: the script's leagues are made small (a 10-step
    warm-up instead of the preset's 2,000, 30-step episodes, small networks), so both of its rounds train."""
    import functools

    bench = load_script("bench_league")
    from selfplay.league import LeagueConfig, training
    from policies import presets

    monkeypatch.setattr(bench, "LeagueConfig", functools.partial(
        LeagueConfig, env={"max_steps": 30}, preset_overrides={"learning_starts": 10, "actor_hidden": [16],
                                                               "critic_hidden": [32], "buffer_size": 1000}))
    paths = []
    use_path = bench.use_path

    def spy(league, path):
        paths.append((path, [(model.fast_update, model.fast_update_applies())
                             for model in use_path(league, path).models.values()]))
        return league
    monkeypatch.setattr(bench, "use_path", spy)
    measured = []
    measure = bench.measure

    def measure_spy(*args, **kwargs):
        measured.append(measure(*args, **kwargs))
        return measured[-1]
    monkeypatch.setattr(bench, "measure", measure_spy)
    bench.main(["--rounds", "2", "--modes", "semi-static", "--paths", "fast", "sb3"])
    out = capsys.readouterr().out
    for label in ("path fast, repeat 1", "path sb3, repeat 1", "semi-static   train"):
        assert label in out, label
    assert paths == [("fast", [(True, True)] * 2), ("sb3", [(False, False)] * 2)]
    fast, sb3 = (m["rows"] for m in measured)
    assert all(row["gradient_steps"] > 0 for row in fast), fast  # the two paths' updates ran in every round
    assert fast == sb3  # the script's own check passed (it exits otherwise); the rows are the same, here too
    assert out.count("2 training rounds:") == 2 and "training rounds (train + eval), all repeats:" in out
    assert training.make_model is presets.make_model  # the league's model factory is the library's, unpatched


@pytest.mark.slow
def test_bench_league_measures_each_learner(capsys, monkeypatch):
    bench = load_script("bench_league")
    seen = []
    measure = bench.measure

    def spy(mode, rounds, seed, speed, path="lean", learner="default"):
        seen.append(learner)
        return measure(mode, rounds, seed, speed, path, learner)
    monkeypatch.setattr(bench, "measure", spy)
    priors = []
    league = bench.League

    def built(config, out):  # the league each learner runs: its training settings and its models' prior
        made = league(config, out)
        priors.append((config.training().action_prior, config.training().zero_sum,
                       {model.policy.action_prior for model in made.models.values()}))
        return made
    monkeypatch.setattr(bench, "League", built)
    bench.main(["--rounds", "1", "--modes", "semi-static", "--learners", "default", "bare"])
    out = capsys.readouterr().out
    assert seen == ["default", "bare"]
    assert priors == [("intercept", True, {"intercept"}), (None, False, {None})]
    assert "learner default, path fast, repeat 1" in out and "learner bare, path fast, repeat 1" in out
    assert bench.LEARNERS["bare"] == {"action_prior": None, "zero_sum": False}


def test_bench_league_counts_the_evaluation_steps_of_a_round(tmp_path):
    bench = load_script("bench_league")
    from selfplay.league import League, LeagueConfig

    league = League(LeagueConfig(rounds=1, quiet=True, eval_episodes=2, env={"max_steps": 30},
                                 preset_overrides=dict(actor_hidden=(8,), critic_hidden=(8,), buffer_size=100)),
                    tmp_path)
    count = bench._count_steps(league.eval_env)
    steps, ends = [0], [0]
    step = league.eval_env.step

    def recorded(action):  # every step of the evaluation env, and its episode ends
        steps[0] += 1
        result = step(action)
        ends[0] += bool(result[2] or result[3])
        return result

    league.eval_env.step = recorded
    league.play_round(1)
    league.close()
    assert ends[0] == 2 and 2 <= count[0] == steps[0] <= 60  # two evaluation episodes of at most 30 steps


def test_bench_league_breaks_the_evaluation_step_down_and_restores_predict(monkeypatch):
    """On a clock that moves only inside the calls (2 us in each ``FrozenPolicy.predict``, 10 us in each step of the
    game, 1 us in the rest of each env step), the breakdown reads exactly those costs: both teams' predict and the
    game's step timed apart from the rest, per step of the timed episodes (the warm-up left out)."""
    from types import SimpleNamespace

    import torch

    bench = load_script("bench_league")
    from selfplay.teamview.opponents import FrozenPolicy

    now = [0.0]
    monkeypatch.setattr(bench, "time", SimpleNamespace(perf_counter=lambda: now[0]))

    def costing(seconds, call):
        def wrapper(*args, **kwargs):
            now[0] += seconds
            return call(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(FrozenPolicy, "predict", costing(2e-6, FrozenPolicy.predict))
    env_steps, played = [0], {}  # env steps so far; evaluation round -> its env steps
    league_class = bench.League

    def league(config, out):  # the breakdown's league, its evaluation env's calls made to cost
        made = league_class(config, out)
        env, evaluate = made.eval_env, made.evaluate
        env.game.step = costing(10e-6, env.game.step)
        step = costing(1e-6, env.step)

        def env_step(action):
            env_steps[0] += 1
            return step(action)

        def counted_evaluate(round_index):
            before = env_steps[0]
            result = evaluate(round_index)
            played[round_index] = env_steps[0] - before
            return result

        env.step, made.evaluate = env_step, counted_evaluate
        return made
    monkeypatch.setattr(bench, "League", league)
    predict = FrozenPolicy.predict
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the script's default (--threads 1): tiny products are slow on a busy machine otherwise
    try:
        parts = bench.evaluation_breakdown(seed=1, speed=0.05, episodes=2)
    finally:
        torch.set_num_threads(threads)
    assert FrozenPolicy.predict is predict
    assert sorted(played) == [0, 1, 2] and all(50 < n <= 400 for n in played.values())  # a warm-up, two timed
    assert parts == pytest.approx({"step": 2 * 2 + 10 + 1, "predict": 2 * 2, "game": 10, "rest": 1,
                                   "steps": (played[1] + played[2]) / 2}, rel=1e-6)


def test_bench_league_builds_each_paths_models(tmp_path):
    bench = load_script("bench_league")
    from selfplay.league import League, LeagueConfig

    for path, fast in {"fast": True, "sb3": False}.items():
        league = bench.use_path(League(LeagueConfig(rounds=1, quiet=True, preset_overrides=dict(
            actor_hidden=(8,), critic_hidden=(8,), buffer_size=100)), tmp_path), path)
        for model in league.models.values():
            assert model.fast_update is fast and model.fast_update_applies() is fast, path


@pytest.mark.parametrize("argv", [["--repeats", "0"], ["--paths", "lean"], ["--rounds", "0"]])
def test_bench_league_rejects_bad_arguments(argv):
    with pytest.raises(SystemExit) as exc:
        load_script("bench_league").main(argv)
    assert exc.value.code == 2


def t_interval_by_hand(values, confidence=0.95):
    """(mean, low, high): mean ± t_{(1+c)/2, n-1} · s / sqrt(n), written out with ``scipy.stats.t`` (not the
    measurement core's :func:`~selfplay.measure.t_interval`, which the code under test calls)."""
    import numpy as np
    from scipy import stats

    sample = np.asarray(values, dtype=float)
    mean = sample.mean()
    half = stats.t.ppf(0.5 + confidence / 2, sample.size - 1) * sample.std(ddof=1) / np.sqrt(sample.size)
    return mean, mean - half, mean + half


def _load_strength():
    return load_script("bench_league_strength")


@pytest.fixture(scope="module")
def tiny_league(tmp_path_factory):
    from selfplay.league import LeagueConfig, run_league

    out = tmp_path_factory.mktemp("strength") / "run"
    config = LeagueConfig(rounds=2, seed=3, quiet=True, env={"max_steps": 25, "n_per_team": 2},
                          preset_overrides={"actor_hidden": (8,), "critic_hidden": (8,), "learning_starts": 10,
                                            "buffer_size": 500})
    run_league(config, out)
    return out


def test_bench_league_strength_plays_both_teams_against_idle(tiny_league, tmp_path, capsys):
    target = tmp_path / "strength.json"
    assert _load_strength().main([str(tiny_league), "--episodes", "3", "--out", str(target)]) == 0
    out = capsys.readouterr().out
    assert "(round 2)" in out and out.count("margin") == 3
    import json

    (result,) = json.loads(target.read_text())
    assert result["red"]["episodes"] == result["blue"]["episodes"] == 3
    assert _load_strength().main(["--from-json", str(target)]) == 0
    summary = capsys.readouterr().out
    assert "semi-static v_max 0.05 round 2: 2 snapshots" in summary
    advantage = result["red"]["margin"] - result["idle"]["margin"]
    blue_advantage = result["blue"]["margin"] + result["idle"]["margin"]
    assert f"margin over idle's {(advantage + blue_advantage) / 2:+6.1f}" in summary
    # the episodes are stored, so each snapshot is also tested against idle paired by seed
    assert len(result["red"]["episode_margins"]) == len(result["idle"]["episode_margins"]) == 3
    assert sum(result["red"]["episode_margins"]) / 3 == pytest.approx(result["red"]["margin"])
    for team in ("red", "blue"):  # and each episode's kills, idle's in both seats
        assert sum(result[team]["episode_kills"]) / 3 == pytest.approx(result[team]["kills"])
        assert sum(result["idle"]["episode_kills"][team]) / 3 == pytest.approx(
            result["idle"]["kills"] if team == "red" else result["idle"]["losses"])
        gain = _load_strength().paired_kills_against_idle(result, team)
        idle_kills = result["idle"]["kills"] if team == "red" else result["idle"]["losses"]
        assert gain[0] == pytest.approx(result[team]["kills"] - idle_kills)
        # the interval pairs the episodes seed by seed: the t interval of the per-episode differences
        assert gain == pytest.approx(t_interval_by_hand(
            [a - b for a, b in zip(result[team]["episode_kills"], result["idle"]["episode_kills"][team])]))
    assert "kills minus idle's in the seat" in summary
    assert out.count("advantage over idle in its seat") == 2
    module = _load_strength()
    assert module.paired_against_idle(result, "blue")[0] == pytest.approx(blue_advantage)
    for team, seat in (("red", 1.0), ("blue", -1.0)):  # idle's margin in the seat: red - blue, or its negation
        assert module.paired_against_idle(result, team) == pytest.approx(t_interval_by_hand(
            [a - seat * b for a, b in zip(result[team]["episode_margins"], result["idle"]["episode_margins"])]))
    assert "significantly" in summary
    row = module.summarize([result])[0]
    bounds = [module.paired_against_idle(result, team) for team in ("red", "blue")]
    assert row["significantly_below_idle"] == sum(b[2] < 0 for b in bounds)
    assert row["significantly_above_idle"] == sum(b[1] > 0 for b in bounds)
    older = {**result, "red": {k: v for k, v in result["red"].items() if k != "episode_margins"}}
    assert module.paired_against_idle(older, "red") is None and "significantly_below_idle" not in module.summarize(
        [older])[0]


def test_bench_league_strength_pairs_snapshots_seat_by_seat(tiny_league, tmp_path, capsys):
    import json

    target = tmp_path / "strength.json"
    assert _load_strength().main([str(tiny_league), "--episodes", "2", "--out", str(target)]) == 0
    (result,) = json.loads(target.read_text())
    shifted = dict(result, red=dict(result["red"], margin=result["red"]["margin"] - 4.0, win_rate=0.25,
                                    kills=result["red"]["kills"] - 0.5),
                   blue=dict(result["blue"], margin=result["blue"]["margin"] - 2.0, win_rate=0.75,
                             kills=result["blue"]["kills"] + 0.25))
    baseline = tmp_path / "baseline.json"
    baseline.write_text(json.dumps([shifted]))
    capsys.readouterr()
    assert _load_strength().main(["--from-json", str(target), "--versus", str(baseline)]) == 0
    out = capsys.readouterr().out
    win_gain = 100 * ((result["red"]["win_rate"] - 0.25) + (result["blue"]["win_rate"] - 0.75)) / 2
    assert "paired, 2 snapshots: margin +3.0" in out and f"win rate {win_gain:+.1f}" in out
    assert "kills +0.12 [" in out  # (0.5 - 0.25) / 2
    other = dict(result, run=str(tmp_path / "elsewhere"), config=dict(result["config"], mode="simultaneous"))
    baseline.write_text(json.dumps([other]))
    assert _load_strength().main(["--from-json", str(target), "--versus", str(baseline)]) == 2
    assert "--versus has no snapshot" in capsys.readouterr().err
    assert _load_strength().main([str(tiny_league), "--versus", str(baseline)]) == 2
    assert "--versus needs --from-json" in capsys.readouterr().err
    # a result written before the run facts were stored reads them from its run's config.json
    older = {k: v for k, v in other.items() if k != "config"}
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "config.json").write_text(json.dumps({"mode": "simultaneous", "seed": 3}))
    baseline.write_text(json.dumps([older]))
    assert _load_strength().main(["--from-json", str(target), "--versus", str(baseline)]) == 2
    assert "no snapshot for (mode, obstacle speed, seed, round, team) ('semi-static'" in capsys.readouterr().err


def test_bench_league_strength_summaries_need_no_run_folder(tiny_league, tmp_path, capsys):
    """A result stores its run's mode, speed and seed, so ``--from-json`` summarizes it where the run folder is
    gone; an older result without them, whose run is gone, is refused by name."""
    import json

    target = tmp_path / "strength.json"
    assert _load_strength().main([str(tiny_league), "--episodes", "2", "--out", str(target)]) == 0
    (result,) = json.loads(target.read_text())
    assert result["config"] == {"mode": "semi-static", "obstacle_speed": 0.05, "seed": 3}
    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps([dict(result, run=str(tmp_path / "gone"))]))
    capsys.readouterr()
    assert _load_strength().main(["--from-json", str(moved)]) == 0
    summary = capsys.readouterr().out
    assert "semi-static v_max 0.05 round 2: 2 snapshots" in summary
    # a result stored while the league had --snapshot-actor (always "online" in results/) reads the same
    moved.write_text(json.dumps([dict(result, run=str(tmp_path / "gone"),
                                      config=dict(result["config"], snapshot_actor="online"))]))
    assert _load_strength().main(["--from-json", str(moved)]) == 0
    assert capsys.readouterr().out == summary
    moved.write_text(json.dumps([{k: v for k, v in result.items() if k != "config"} | {"run": str(tmp_path / "gone")}]))
    assert _load_strength().main(["--from-json", str(moved)]) == 2
    err = capsys.readouterr().err
    assert "stores no run facts" in err and "gone" in err


@pytest.mark.parametrize("argv, message", [(["--round", "7"], "round 7"), (["--episodes", "0"], "--episodes")])
@pytest.mark.slow
def test_bench_league_strength_rejects_bad_input(tiny_league, capsys, argv, message):
    assert _load_strength().main([str(tiny_league), *argv]) == 2
    assert message in capsys.readouterr().err


def test_bench_league_strength_rejects_a_folder_that_is_not_a_run(tmp_path, capsys):
    assert _load_strength().main([str(tmp_path)]) == 2
    assert "config.json" in capsys.readouterr().err


def test_summaries_from_blue_side_flip_margin_wins_kills_and_losses():
    from selfplay.analysis.evaluation import summarize_matches

    rows = [{"red_reward": -10.0, "blue_reward": -4.0, "winner": "blue", "red_kills": 1, "blue_kills": 3},
            {"red_reward": -2.0, "blue_reward": -6.0, "winner": "red", "red_kills": 2, "blue_kills": 0}]
    red, blue = summarize_matches(rows), summarize_matches(rows, team="blue")
    assert (red["margin"], blue["margin"]) == (-1.0, 1.0)
    assert (red["win_rate"], blue["win_rate"]) == (0.5, 0.5)
    assert (red["kills"], red["losses"], blue["kills"], blue["losses"]) == (1.5, 1.5, 1.5, 1.5)
    rows[1]["winner"] = "tie"  # a tie is worth a half to either side
    assert summarize_matches(rows, team="blue")["win_rate"] == (1.0 + 0.5) / 2
    assert summarize_matches(rows)["win_rate"] == (0.0 + 0.5) / 2
    with pytest.raises(ValueError, match="team"):
        summarize_matches(rows, team="green")


def _load_mpe():
    return load_script("bench_mpe")


@pytest.mark.slow
def test_bench_mpe_runs_end_to_end(capsys, tmp_path):
    argv = ["--seeds", "0", "1", "--steps", "60", "--eval-every", "30", "--eval-episodes", "1",
            "--learning-starts", "20", "--league-rounds", "1", "--league-episodes", "2",
            "--preset", "actor_hidden=[8, 8]", "--preset", "critic_hidden=[8]", "--out", str(tmp_path)]
    assert _load_mpe().main(argv) == 0
    out = capsys.readouterr().out
    assert "adversaries trained vs fleeing prey: 0:" in out and out.count("league ") == 2
    assert "'actor_hidden': [8, 8]" in out and "x 2 training episodes" in out
    import csv
    import json

    rows = list(csv.DictReader(open(tmp_path / "curves.csv")))
    # 3 curves x 2 seeds x 3 points (0, 30, 60)
    assert len(rows) == 18 and {r["curve"] for r in rows} == {"random", "flee", "prey"}
    assert {r["env_steps"] for r in rows} == {"0", "30", "60"}
    stored = json.loads((tmp_path / "curves.json").read_text())
    assert stored["seeds"] == [0, 1] and len(stored["curves"]) == 2
    assert (tmp_path / "curves.png").stat().st_size > 0


def test_the_fleeing_prey_runs_from_a_lone_adversary():
    import numpy as np

    obs = np.zeros(14, dtype=np.float32)
    obs[8:14] = [0.3, 0.0, 5.0, 5.0, 5.0, -5.0]  # one adversary close on the right, two far away
    action, _ = _load_mpe().FleeingPrey().predict(obs)
    box = (action + 1) / 2  # [no_action, left, right, down, up]
    assert box[1] > 0.9 and box[2] == 0.0  # pushed left, away from it


@pytest.mark.parametrize("argv", [["--steps", "0"], ["--workers", "0"], ["--preset", "no_such_field=1"],
                                  ["--preset", "learning_rate"], ["--learning-starts", "-1"]])
def test_bench_mpe_rejects_bad_arguments(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        _load_mpe().main(argv)
    assert exit_info.value.code == 2
    assert argv[-1].split("=")[0].lstrip("-").replace("-", "_") in capsys.readouterr().err.replace("-", "_")


def test_bench_yardsticks_prints_every_team(monkeypatch, capsys):
    module = load_script("bench_yardsticks")
    from envs.config import UAVConfig

    monkeypatch.setattr(module, "UAVConfig", lambda: UAVConfig(max_steps=30))
    monkeypatch.setattr("sys.argv", ["bench_yardsticks.py", "--episodes", "2"])
    module.main()
    out = capsys.readouterr().out
    for name in ("idle", "random", "pursuit", "evade", "intercept"):
        assert f"{name} as red" in out and f"{name} as blue" in out


def test_bench_low_attack_prints_the_three_teams(capsys):
    module = load_script("bench_low_attack")
    assert module.main(["--episodes", "2", "--max-steps", "40"]) == 0
    out = capsys.readouterr().out
    assert out.count("margin") == 3 and "low attack (z 0.25)" in out
    with pytest.raises(SystemExit) as exit_info:
        module.main(["--cruise-z", "5"])
    assert exit_info.value.code == 2


def test_bench_intercept_prints_idle_and_each_radius(capsys):
    module = load_script("bench_intercept")
    assert module.main(["--episodes", "2", "--max-steps", "40", "--radius", "1.5", "3", "--team", "blue"]) == 0
    out = capsys.readouterr().out
    assert out.count("margin") == 3 and "intercept 1.5 m" in out and "intercept 3 m" in out
    assert out.count("gain over idle (paired)") == 2 and "as blue" in out
    for argv in (["--episodes", "1"], ["--radius", "0"], ["--noise", "-1"], ["--max-steps", "0"]):
        with pytest.raises(SystemExit) as exit_info:
            module.main(argv)
        assert exit_info.value.code == 2


def test_bench_learning_trains_a_residual_over_the_intercept_prior(tmp_path, capsys):
    import json

    script = _load_learning()
    argv = ["--steps", "60", "--eval-every", "60", "--eval-episodes", "2", "--env", "max_steps=40", *TINY,
            "--out", str(tmp_path), "--training", "action_prior=intercept", "--training", "action_prior_scale=0.5"]
    assert script.main(argv) == 0
    record = json.loads((tmp_path / "curve.json").read_text())
    assert record["args"]["training"] == ["action_prior=intercept", "action_prior_scale=0.5"]
    assert record["training"]["action_prior"] == "intercept" and record["training"]["action_prior_scale"] == 0.5
    # the untrained actor (action 0) over the prior flies the intercept team: the same episodes
    from selfplay.teamview.opponents import PriorTeam, make_prior

    config = script.UAVConfig(max_steps=40)
    alone = script.evaluate(PriorTeam(script.IdleTeam(12), make_prior("intercept", config)), config, 2, 0.1, 0, 0.0)
    assert record["curve"][0]["margin"] == alone["margin"] and record["curve"][0]["kills"] == alone["kills"]
    assert script.main(["--training", "action_prior=chase", "--out", str(tmp_path)]) == 2
    assert "action_prior" in capsys.readouterr().err


def test_bench_learning_trains_the_bare_actor_from_the_flow_field(tmp_path):
    import json

    script = _load_learning()
    argv = ["--steps", "30", "--eval-every", "30", "--eval-episodes", "2", "--env", "max_steps=40", *TINY,
            "--out", str(tmp_path), "--training", "action_prior=null", "--training", "zero_sum=false"]
    assert script.main(argv) == 0
    record = json.loads((tmp_path / "curve.json").read_text())
    assert record["training"] == {"action_prior": None, "action_prior_scale": 1.0, "zero_sum": False,
                                  "potential_shaping": True}
    # no prior: the untrained actor (action 0) is the flow field, idle itself, episode by episode
    start, baseline = record["curve"][0], record["baseline"]
    assert start["margin"] == baseline["margin"] and start["episode_kills"] == baseline["episode_kills"]


def _curve_file(folder, seed, wins, target=None):
    import json

    def point(steps, win):
        return {"steps": steps, "win_rate": win, "margin": 10 * win, "kills": 0.5, "losses": 0.25}

    record = {"args": {"seed": seed}, "baseline": point(0, 0.5), "curve": [point(0, 0.5), point(10, wins)]}
    if target is not None:
        record["target_curve"] = [point(10, target)]
    folder.mkdir()
    (folder / "curve.json").write_text(json.dumps(record))
    return str(folder)


def test_summarize_learning_averages_the_seeds(tmp_path, capsys):
    module = load_script("summarize_learning")
    runs = [_curve_file(tmp_path / "a", 0, 0.2, target=0.6), _curve_file(tmp_path / "b", 1, 0.4, target=0.8)]
    assert module.main(runs) == 0
    out = capsys.readouterr().out
    assert "seeds [0, 1]" in out and "win %  20  40  mean  30.0" in out
    assert module.main([*runs, "--curve", "target"]) == 0
    assert "win %  60  80  mean  70.0" in capsys.readouterr().out
    assert module.main([_curve_file(tmp_path / "c", 2, 0.5), "--curve", "target"]) == 2
    assert "no target curve" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:  # the actor average is a removed option (docs/experiments.md)
        module.main([*runs, "--curve", "average"])
    assert exit_info.value.code == 2


def test_summarize_learning_pairs_the_kills_with_idles_seed_by_seed(tmp_path, capsys):
    import json

    module = load_script("summarize_learning")

    def run(folder, seed, kills):
        record = json.loads(pathlib.Path(_curve_file(tmp_path / folder, seed, 0.7), "curve.json").read_text())
        record["baseline"]["episode_kills"] = [1, 2, 1, 2]
        for point in record["curve"]:
            point["episode_kills"] = kills
        (tmp_path / folder / "curve.json").write_text(json.dumps(record))
        return str(tmp_path / folder)

    # seed 0 kills one more than idle on every seed (significantly above), seed 1 one fewer (significantly below)
    runs = [run("a", 0, [2, 3, 2, 3]), run("b", 1, [0, 1, 0, 1])]
    assert module.main(runs) == 0
    out = capsys.readouterr().out
    assert "vs idle, paired by seed: +1.00 -1.00  mean +0.00" in out
    assert "1 of 2 at least idle's, 1 significantly below (95 %)" in out
    # runs without per-episode kills print no paired line
    assert module.main([_curve_file(tmp_path / "c", 2, 0.5)]) == 0
    assert "paired by seed" not in capsys.readouterr().out


def test_same_rounds_compares_grids_without_their_timings(tmp_path, capsys):
    module = load_script("same_rounds")
    header = "round,red_reward,blue_reward,winner,train_seconds,eval_seconds\n"
    for grid, seconds in (("a", "1.0"), ("b", "2.5")):
        for run in ("r1", "r2"):
            folder = tmp_path / grid / "runs" / run
            folder.mkdir(parents=True)
            (folder / "rounds.csv").write_text(header + f"1,-3.0,-4.0,red,{seconds},0.1\n")
    (tmp_path / "b" / "runs" / "r3").mkdir()
    (tmp_path / "b" / "runs" / "r3" / "rounds.csv").write_text(header)
    assert module.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "r1: same" in out and "r3: only in" in out and "2 of 2 shared runs the same" in out
    (tmp_path / "b" / "runs" / "r2" / "rounds.csv").write_text(header + "1,-3.0,-4.5,red,2.5,0.1\n")
    assert module.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1
    assert "r2: DIFFERS at round 1: blue_reward" in capsys.readouterr().out
    assert module.main([str(tmp_path / "a" / "runs" / "r1"), str(tmp_path / "b" / "runs" / "r1")]) == 0
    assert module.main([str(tmp_path / "a" / "runs"), str(tmp_path / "b")]) == 1  # compare's own layout
    assert module.main([str(tmp_path / "a"), str(tmp_path / "empty")]) == 2
    assert "holds no rounds.csv" in capsys.readouterr().err


def test_grid_schedule_reads_the_overhead_off_compare_json(tmp_path, capsys):
    bench = load_script("grid_schedule")
    runs = [{"run_name": "simultaneous_maddpg_v0.05_seed1", "status": "done", "seconds": 150.0},
            {"run_name": "semi-static_maddpg_v0.05_seed1", "status": "done", "seconds": 90.0},
            {"run_name": "semi-static_maddpg_v0.05_seed4", "status": "done", "seconds": 70.0},
            {"run_name": "semi-static_maddpg_v0.05_seed5", "status": "skipped", "seconds": 0.0}]
    (tmp_path / "compare.json").write_text(json.dumps({"seconds": 170.5, "workers": 2, "runs": runs}))
    figures = bench.schedule(tmp_path)
    assert figures["busy"] == pytest.approx(155.0) and figures["overhead"] == pytest.approx(170.5 / 155.0 - 1)
    assert figures["mean semi-static"] == pytest.approx(80.0) and figures["mean simultaneous"] == pytest.approx(150.0)
    assert bench.main([str(tmp_path)]) == 0 and "scheduling overhead 10.0 %" in capsys.readouterr().out
    assert bench.main([str(tmp_path / "missing")]) == 2


def test_mkl_alignment_compares_each_offset_with_the_aligned_product(monkeypatch):
    """Each offset's product is compared with the one at offset 0, in units in the last place: a product that
    rounds by its input's alignment (made here: one ulp up off a 16-byte boundary) shows at exactly those offsets,
    one that does not shows nowhere."""
    import numpy as np
    import torch
    from types import SimpleNamespace

    bench = load_script("mkl_alignment")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the script's (tiny products are slow on a busy machine with more)
    try:
        worst = bench.ulp_differences(rows=4, inputs=31, outputs=8, trials=2)  # this machine's own product
    finally:
        torch.set_num_threads(threads)
    assert sorted(worst) == list(range(0, 64, 4)) and all(isinstance(v, int) and v >= 0 for v in worst.values())

    def linear(ulps):  # an exact product (the same bits at any address), moved `ulps` up off a 16-byte boundary
        def product(x, weight, bias):
            exact = (x.double() @ weight.double().T + bias.double()).float().numpy()
            for _ in range(ulps if x.data_ptr() % 16 else 0):
                exact = np.nextafter(exact, np.float32(np.inf))
            return torch.as_tensor(exact)
        return product

    for ulps in (0, 1, 3):
        monkeypatch.setattr(bench, "F", SimpleNamespace(linear=linear(ulps)))
        worst = bench.ulp_differences(rows=4, inputs=31, outputs=8, trials=2)
        assert worst == {offset: ulps if offset % 16 else 0 for offset in range(0, 64, 4)}, worst


def test_bench_rating_cost_sets_the_ratings_against_the_run(tmp_path, capsys):
    from selfplay.league import LeagueConfig, run_league

    bench = load_script("bench_rating_cost")
    run = tmp_path / "run"
    run_league(LeagueConfig(rounds=2, seed=3, env={"max_steps": 20}, rate_every=0, quiet=True,
                            preset_overrides={"actor_hidden": [8], "critic_hidden": [16], "learning_starts": 10}), run)
    assert bench.main([str(run), "--repeats", "1", "--rate-every", "2"]) == 0
    out = capsys.readouterr().out
    assert "2 rated rounds" in out and "ratings' share of a run" in out
    with pytest.raises(SystemExit):
        bench.main([str(run), "--repeats", "0"])
