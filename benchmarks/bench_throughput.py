"""Throughput of the batched env, the batched team view and the gradient step, each against its baseline
measured in the same run (the targets of the batching work).

Usage::

    python benchmarks/bench_throughput.py [--part env team update predict prior] [--seconds 1.0] [--repeats 5]
                                          [--arenas 1 16 64 256] [--threads 1] [--clock wall|cpu]

Every figure is a rate over about ``--seconds`` of work, taken ``--repeats`` times with the contenders in
rotation (A B C A B C ...), so a slow spell of the shared machine hits them alike; each line gives the
median and the min-max over the repeats, and ratios are taken repeat by repeat (paired), then their median.

* ``env``: arena steps per second of ``uav_confrontation_v0.vector_env(num_envs=B)`` under uniform random
  actions (B arena steps per call) for each ``--arenas``, against mpe2's ``simple_tag_v4`` single env (4 good,
  4 adversaries, 3 obstacles, continuous actions, max_cycles 300) with the same loop; target: B = 64 at
  >= 50x mpe2.
* ``team``: team-view arena steps per second with a frozen opponent at the paper preset's actor (256
  hidden, random weights): ``TeamEnv`` in SB3's DummyVecEnv (today's single env) against ``TeamVecEnv`` at
  each B > 1 of ``--arenas``; target: B = 64 at >= 20x the single env.
* ``update``: milliseconds per gradient step (``model.train(gradient_steps=20)`` on a filled replay
  buffer, batch 32) of the paper presets ``maddpg`` and ``matd3`` (CentralCriticTD3Policy, actor 256, critic
  512, foreach Adam) with the leaner ``train`` (``policies.fast_update``, the default) and with SB3's own
  ``TD3.train`` (``fast_update=False``), the same numbers, against stock SB3 DDPG and TD3 with ``MlpPolicy`` of
  the same hidden sizes; target: <= 0.5x stock.

* ``predict``: microseconds per call of a frozen paper-preset opponent's ``predict`` on one team observation
  (``FrozenPolicy.predict``) against SB3's ``policy.predict`` of the model it was frozen from (the script checks
  the two actions are equal).

* ``prior``: microseconds per call of the intercept prior (``InterceptTeam.over`` at scale 0.25, one team
  observation), which every step of the drones' default learner runs twice, cycling through the 300-odd
  observations of one episode the prior flew against ``idle``: the lean rule against :func:`plain_intercept_actions`
  (the rule written plainly, as it was before; the script checks they give the same actions).

``--clock cpu`` times by this process's CPU time instead of the wall clock: on a shared machine a spell
where another process holds the core then does not count, and the repeats agree far better.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

import numpy as np
import torch as th

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from envs import uav_confrontation_v0  # noqa: E402

PARTS = ("env", "team", "update", "predict", "prior")


# ("wall", time.perf_counter) or ("cpu", time.process_time): what a rate is measured in (--clock)
_CLOCK = ["wall", time.perf_counter]


def _timed_rate(step, units_per_call: int, seconds: float) -> float:
    """Units per second of ``step()`` called repeatedly for about ``seconds`` of the chosen clock."""
    clock = _CLOCK[1]
    calls, start = 0, clock()
    while True:
        step()
        calls += 1
        elapsed = clock() - start
        if elapsed >= seconds:
            return calls * units_per_call / elapsed


def _rotate(contenders: dict, seconds: float, repeats: int) -> dict[str, list[float]]:
    """contenders: name -> (step, units per call). Warm up each, then ``repeats`` rotations."""
    for step, units in contenders.values():
        _timed_rate(step, units, min(0.2, seconds))
    rates = {name: [] for name in contenders}
    for _ in range(repeats):
        for name, (step, units) in contenders.items():
            rates[name].append(_timed_rate(step, units, seconds))
    return rates


def _summary(values: list[float], digits: int = 1) -> str:
    return f"{statistics.median(values):,.{digits}f} [{min(values):,.{digits}f}, {max(values):,.{digits}f}]"


def _ratios(a: list[float], b: list[float]) -> list[float]:
    return [x / y for x, y in zip(a, b)]


# ---------------------------------------------------------------------------------------------- env
def vector_stepper(n_arenas: int, seed: int = 0):
    env = uav_confrontation_v0.vector_env(num_envs=n_arenas)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    shape = env.action_space.shape

    def step():
        env.step(rng.uniform(-1.0, 1.0, shape))
    return step


def mpe_stepper(seed: int = 0):
    from mpe2 import simple_tag_v4

    env = simple_tag_v4.parallel_env(num_good=4, num_adversaries=4, num_obstacles=3, continuous_actions=True,
                                     max_cycles=300)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    space = env.action_space(env.possible_agents[0])

    def step():
        if not env.agents:
            env.reset()
        values = rng.uniform(space.low[0], space.high[0], (len(env.agents),) + space.shape).astype(np.float32)
        env.step(dict(zip(env.agents, values)))
    return step


def bench_env(arenas: list[int], seconds: float, repeats: int) -> None:
    contenders = {"mpe2 simple_tag": (mpe_stepper(), 1)}
    for b in arenas:
        contenders[f"vector_env B={b}"] = (vector_stepper(b), b)
    _print_rates("env: arena steps per second (median [min, max] over repeats)",
                 _rotate(contenders, seconds, repeats), "mpe2 simple_tag", "mpe2", 20)


def _print_rates(title: str, rates: dict, baseline: str, short: str, width: int) -> None:
    """Each contender's rate, and its ratio to ``baseline``'s measured in the same repeats."""
    print(title)
    for name, values in rates.items():
        line = f"  {name:<{width}} {_summary(values)}"
        if name != baseline:
            line += f"   x {short}: {_summary(_ratios(values, rates[baseline]))}"
        print(line)


# ---------------------------------------------------------------------------------------------- team view
def _frozen_opponent(seed: int = 0):
    from policies import make_model
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.team_env import TeamEnv, team_layout

    env = TeamEnv("red", "idle")
    n, local, _ = team_layout(env.config)
    # output_init_scale=None: PyTorch's init, so the opponent's actions are not all zero
    model = make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=seed,
                       overrides={"output_init_scale": None})
    return FrozenPolicy.from_model(model)


def team_steppers(arenas: list[int], seed: int = 0) -> dict:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from selfplay.teamview.team_env import TeamEnv
    from selfplay.teamview.team_vec_env import TeamVecEnv

    opponent = _frozen_opponent(seed)
    out = {}
    for b in [1] + [b for b in arenas if b > 1]:
        env = DummyVecEnv([lambda: TeamEnv("red", opponent)]) if b == 1 else TeamVecEnv("red", opponent, num_envs=b)
        env.seed(seed)
        env.reset()
        rng = np.random.default_rng(seed)
        shape = (b,) + env.action_space.shape

        def step(env=env, rng=rng, shape=shape):
            env.step(rng.uniform(-1.0, 1.0, shape).astype(np.float32))
        out["TeamEnv (DummyVecEnv)" if b == 1 else f"TeamVecEnv B={b}"] = (step, b)
    return out


def bench_team(arenas: list[int], seconds: float, repeats: int) -> None:
    _print_rates("team view with a frozen opponent (actor 256): arena steps per second",
                 _rotate(team_steppers(arenas), seconds, repeats), "TeamEnv (DummyVecEnv)", "TeamEnv", 22)


# ---------------------------------------------------------------------------------------------- predict
def predict_steppers(seed: int = 0) -> dict:
    """A frozen paper-preset opponent's ``predict`` on one team observation: ``FrozenPolicy.predict`` against
    SB3's ``policy.predict`` of the model it was frozen from."""
    from policies import make_model
    from selfplay.teamview.opponents import FrozenPolicy
    from selfplay.teamview.team_env import TeamEnv, team_layout

    env = TeamEnv("red", "idle")
    n, local, _ = team_layout(env.config)
    model = make_model("maddpg", env, n_agents=n, local_obs_dim=local, seed=seed,
                       overrides={"output_init_scale": None})
    frozen = FrozenPolicy.from_model(model)
    obs, _ = env.reset(seed=seed)

    if not np.array_equal(model.policy.predict(obs, deterministic=True)[0], frozen.predict(obs)[0]):
        raise SystemExit("FrozenPolicy.predict and SB3's policy.predict disagree: a bug")
    return {"FrozenPolicy.predict": (lambda: frozen.predict(obs), 1),
            "SB3 policy.predict": (lambda: model.policy.predict(obs, deterministic=True), 1)}


def _print_microseconds(title: str, contenders: dict, seconds: float, repeats: int, baseline: str, label: str) -> None:
    """Rotate ``contenders`` (name -> (call, 1)) and print each one's microseconds per call and its ratio to
    ``baseline``'s, paired repeat by repeat (printed as ``/ label``)."""
    rates = _rotate(contenders, seconds, repeats)
    us = {name: [1e6 / r for r in values] for name, values in rates.items()}
    print(f"{title}, microseconds per call ({_CLOCK[0]} time; median [min, max])")
    for name, values in us.items():
        print(f"  {name:<32} {_summary(values).replace(',', '')}   / {label}: {_summary(_ratios(values, us[baseline]), 2)}")


def bench_predict(seconds: float, repeats: int) -> None:
    _print_microseconds("frozen opponent's predict at one row", predict_steppers(), seconds, repeats,
                        "SB3 policy.predict", "SB3")


# ---------------------------------------------------------------------------------------------- prior
def plain_intercept_actions(team, observation: np.ndarray, last: np.ndarray | None) -> np.ndarray:
    """The intercept rule of :class:`selfplay.teamview.opponents.InterceptTeam` written plainly (np.linalg.norm,
    einsum, every angle computed), as it was before ``InterceptTeam.actions`` was made lean: the baseline of part
    ``prior``, and the reference ``tests/test_intercept_prior.py`` checks the lean rule's bits against. ``last`` is
    the team's remembered offsets (``None``: none)."""
    from envs.observations import EXTENDED_ALIVE, EXTENDED_DONE, EXTENDED_STEPS_LEFT
    from selfplay.teamview.opponents import _wrap

    obs = np.asarray(observation, dtype=np.float64)
    local = obs[..., : team.n_agents * team.local_obs_dim].reshape(obs.shape[:-1] + (team.n_agents, -1))
    shape = local.shape[:-1] + (3,)
    last = np.zeros(shape) if last is None or last.shape != shape else last
    last = np.where((local[..., EXTENDED_STEPS_LEFT] == 1.0)[..., None], 0.0, last)
    target, velocity, enemy = local[..., 0:3], local[..., 9:12], local[..., 12:15]
    distance = np.linalg.norm(enemy, axis=-1)
    ahead = np.einsum("...i,...i->...", enemy[..., :2], target[..., :2]) > 0.0
    steer = ((local[..., EXTENDED_ALIVE] > 0.5) & (local[..., EXTENDED_DONE] < 0.5) & (distance > 0.0)
             & (distance < team.intercept_radius) & ahead)
    flow_heading = np.arctan2(velocity[..., 1], velocity[..., 0]) - last[..., 1] * team.yaw_step
    flow_pitch = np.arctan2(velocity[..., 2], np.hypot(velocity[..., 0], velocity[..., 1])) - last[..., 2] * team.max_pitch
    want_heading = np.arctan2(enemy[..., 1], enemy[..., 0])
    want_pitch = np.arctan2(enemy[..., 2], np.hypot(enemy[..., 0], enemy[..., 1]))
    actions = np.zeros(shape)
    actions[..., 1] = np.where(steer, np.clip(_wrap(want_heading - flow_heading) / team.yaw_step, -1.0, 1.0), 0.0)
    actions[..., 2] = np.where(steer, np.clip((want_pitch - flow_pitch) / team.max_pitch, -1.0, 1.0), 0.0)
    return actions


def prior_steppers(seed: int = 0) -> dict:
    """The intercept prior's ``over`` at scale 0.25 (lean rule) against the plain rule, each cycling through the
    observations of one episode the prior flew against idle (the same observations, the same memory updates)."""
    from selfplay.teamview.opponents import make_prior
    from selfplay.teamview.team_env import TeamEnv

    env = TeamEnv("red", "idle")
    obs, _ = env.reset(seed=seed)
    flyer, observations = make_prior("intercept", env.config, 0.25), [obs]
    residual = np.zeros(env.action_space.shape, dtype=np.float32)
    while True:
        obs, _, terminated, truncated, _ = env.step(flyer.over(obs, residual))
        if terminated or truncated:
            break
        observations.append(obs)
    lean, plain = make_prior("intercept", env.config, 0.25), make_prior("intercept", env.config, 0.25)
    for row in observations:  # the same actions, step by step
        expected = plain_intercept_actions(plain, row, plain._last)
        plain._last = expected
        if not np.array_equal(lean.actions(row), expected):
            raise SystemExit("the lean and the plain intercept rule disagree: a bug")
    cursor = {"lean": 0, "plain": 0}

    def lean_over():
        i = cursor["lean"] = (cursor["lean"] + 1) % len(observations)
        return lean.over(observations[i], residual)

    def plain_over():  # InterceptTeam.over with the plain rule for its actions
        i = cursor["plain"] = (cursor["plain"] + 1) % len(observations)
        own = plain_intercept_actions(plain, observations[i], plain._last)
        total = np.clip(own.reshape(-1) + plain.residual_scale * residual.astype(np.float64), -1.0, 1.0)
        plain.remember(total.astype(np.float32))
        return total
    return {"InterceptTeam.over (lean rule)": (lean_over, 1), "the same, plain rule": (plain_over, 1)}


def bench_prior(seconds: float, repeats: int) -> None:
    _print_microseconds("intercept prior at one row", prior_steppers(), seconds, repeats, "the same, plain rule",
                        "plain rule")


# ---------------------------------------------------------------------------------------------- update
def _filled(model, transitions: int = 2000, seed: int = 0):
    rng = np.random.default_rng(seed)
    buffer = model.replay_buffer
    obs_dim, act_dim = model.observation_space.shape[0], model.action_space.shape[0]
    for _ in range(transitions):
        buffer.add(rng.normal(size=(1, obs_dim)).astype(np.float32), rng.normal(size=(1, obs_dim)).astype(np.float32),
                   rng.uniform(-1, 1, (1, act_dim)).astype(np.float32), rng.normal(size=1).astype(np.float32),
                   np.zeros(1), [{}])
    model._logger = __import__("stable_baselines3.common.logger", fromlist=["configure"]).configure(None, [""])
    return model


def update_steppers(steps_per_call: int = 20) -> dict:
    """Contender name -> (step, gradient steps per call): the presets with the leaner ``train`` and with SB3's,
    and stock SB3 with the same nets."""
    from stable_baselines3 import DDPG, TD3

    from policies import make_model
    from selfplay.teamview.team_env import TeamEnv, team_layout

    env = TeamEnv("red", "idle")
    n, local, _ = team_layout(env.config)
    stock_kwargs = dict(learning_rate=1e-3, batch_size=32, tau=0.01, gamma=0.95, buffer_size=10_000,
                        learning_starts=0, policy_kwargs={"net_arch": {"pi": [256], "qf": [512]}}, seed=0)

    def preset(name: str, **overrides):
        return make_model(name, env, n_agents=n, local_obs_dim=local, seed=0,
                          overrides={"buffer_size": 10_000, **overrides})
    models = {
        "maddpg, fast step": preset("maddpg"),
        "maddpg, SB3 step": preset("maddpg", fast_update=False),
        "stock SB3 DDPG": DDPG("MlpPolicy", env, **stock_kwargs),
        "matd3, fast step": preset("matd3"),
        "matd3, SB3 step": preset("matd3", fast_update=False),
        "stock SB3 TD3": TD3("MlpPolicy", env, **stock_kwargs),
    }
    out = {}
    for name, model in models.items():
        _filled(model)

        def step(model=model):
            model.train(gradient_steps=steps_per_call, batch_size=32)
        out[name] = (step, steps_per_call)
    return out


def bench_update(seconds: float, repeats: int) -> None:
    rates = _rotate(update_steppers(), seconds, repeats)
    ms = {name: [1000.0 / r for r in values] for name, values in rates.items()}
    print(f"gradient step, batch 32, ms per step ({_CLOCK[0]} time; median [min, max])")
    for name, values in ms.items():
        line = f"  {name:<26} {_summary(values).replace(',', '')}"
        algo = "DDPG" if name.startswith("maddpg") else "TD3" if name.startswith("matd3") else None
        if algo is not None:
            line += f"   / stock {algo}: {_summary(_ratios(values, ms['stock SB3 ' + algo]), 2)}"
            if "fast" in name:
                line += f"   / SB3 step: {_summary(_ratios(values, ms[name.split(',')[0] + ', SB3 step']), 2)}"
        print(line)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", nargs="+", default=list(PARTS), choices=PARTS)
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds of work per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="rotations of the contenders")
    parser.add_argument("--arenas", type=int, nargs="+", default=[1, 16, 64, 256], help="arena counts B")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time rates by the wall clock, or by this process's CPU time (less sensitive to other "
                             "processes on a shared machine; with --threads 1 the two agree on an idle one)")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not args.seconds > 0:
        parser.error(f"--seconds must be > 0, got {args.seconds}")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    if any(b < 1 for b in args.arenas):
        parser.error(f"--arenas must all be >= 1, got {args.arenas}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    th.set_num_threads(args.threads)
    _CLOCK[:] = [args.clock, time.perf_counter if args.clock == "wall" else time.process_time]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; python "
          f"{platform.python_version()}, numpy {np.__version__}, torch {th.__version__}, {args.threads} torch thread(s), {args.clock} clock")
    if "env" in args.part:
        bench_env(args.arenas, args.seconds, args.repeats)
    if "team" in args.part:
        bench_team(args.arenas, args.seconds, args.repeats)
    if "update" in args.part:
        bench_update(args.seconds, args.repeats)
    if "predict" in args.part:
        bench_predict(args.seconds, args.repeats)
    if "prior" in args.part:
        bench_prior(args.seconds, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())
