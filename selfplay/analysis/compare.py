"""The paper's experiment grid, run in parallel: seeds × obstacle speeds × {semi-static, simultaneous}.

Usage::

    python -m selfplay.analysis.compare [--seeds 1 4 5 8 16] [--obstacle-speeds 0.05 0.1]
                               [--modes semi-static simultaneous] [--rounds 100] [--out runs/compare]
                               [--backend local|ray] [--address ADDR] [--workers N]
                               [--algo maddpg] [--episodes-per-round 1] [--eval-episodes 1] [--eval-noise S]
                               [--env key=value ...] [--preset key=value ...] [--equal-compute] [--device cpu] [--quiet]

Every cell of the grid is one league run (:func:`selfplay.league.run_league`) in its own run directory
``OUT/<LeagueConfig.run_name>`` (e.g. ``semi-static_maddpg_v0.05_seed4``); ``--env``, ``--preset`` and the
other league flags apply to every run. Backends:

* ``local`` (default): a :class:`concurrent.futures.ProcessPoolExecutor` of ``--workers`` processes (default:
  the number of CPUs) started with ``spawn`` (safe with torch); each run's torch uses one thread
  (``--threads-per-run``; the presets' small networks step fastest on one, and more contend with the other
  runs: ``BENCHMARKS.md``). If a worker process dies (killed, out of memory), the pool is
  rebuilt and the runs it took down are retried; a run whose worker died twice is failed.
* ``ray``: each run is a Ray task (``num_cpus=1``) calling :func:`run_one`. With ``--address`` (``auto``,
  ``HOST:PORT`` or ``ray://HOST:10001``) the grid spreads over that cluster; the cluster's nodes need
  this package installed and ``--out`` on a filesystem every node sees. Without ``--address`` a local Ray
  instance of ``--workers`` CPUs is started (and shut down after); a Ray instance already initialised in
  the calling process is used as it is.

Both backends start the runs costliest first (:func:`longest_first`: simultaneous runs train two teams a round,
resumed runs have fewer rounds left), so the workers finish close together; the report and ``compare.json`` keep
the plan's order.

Restarting the same command continues the grid: a finished run (``rounds.csv`` has ``--rounds`` rows and
``checkpoint/LATEST`` names the last round) is not redone, a partly finished one is resumed from its
checkpoint (``run_league(..., resume=True)``), so raising ``--rounds`` extends every run. A run that fails
(any exception, :class:`~selfplay.league.DivergenceError` included) is reported on the console, in
``OUT/failures.json`` and at the end of ``OUT/report.md``; the other runs go on and the exit status is 1.

When the runs are done, the head to head (``--h2h-episodes``, :mod:`selfplay.analysis.head_to_head`) plays every
semi-static snapshot against every simultaneous one of its cell, and :func:`selfplay.analysis.report.write_report`
writes the report into ``OUT`` (``report.md``,
``report_tables.csv``, ``claims.csv``, Figure 2 ``fig_reward_difference_speed{v}.png``) with
:func:`selfplay.analysis.figures.figure3_callback` for Figure 3 (``fig3_trajectories_speed{v}_{mode}.png`` and
``figure3.json``). The report covers every run directory under ``OUT``. ``OUT/compare.json`` records the
status of every run of this invocation.

Equal compute (``--equal-compute``): simultaneous play trains both teams every round, semi-static play only
the loser, so per round semi-static play spends about half the gradient steps. With ``--equal-compute`` the
semi-static runs train ``2 x --episodes-per-round`` episodes a round (the loser trains two episodes where
simultaneous play trains one per team), so both modes spend about the same gradient steps per round
(SB3's updates follow the env steps). Round 1 and tied rounds, where semi-static play trains both teams,
then spend twice simultaneous play's; the report's "Strength" section uses the gradient steps each run
actually spent (``rounds.csv``) to set strength per gradient step beside strength per round. The run
directories are named as without the flag, so give the equal-compute grid its own ``--out``.

Bad input (an unknown mode or algorithm, a bad ``--env`` / ``--preset``, a run directory in ``OUT`` that holds
another configuration, ``--backend ray`` without Ray, ...) is a one-line error with exit status 2, and
nothing is written: every run's :class:`~selfplay.league.LeagueConfig` and directory is checked first.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from selfplay.league import MODES, LeagueConfig, LeagueError, prepare_run_dir, run_league
from selfplay.league.cli import parse_overrides as _parse_overrides

__all__ = ["DEFAULT_SEEDS", "DEFAULT_SPEEDS", "GridRun", "grid_configs", "finished", "plan_grid", "run_one",
           "run_grid", "main"]

DEFAULT_SEEDS = (1, 4, 5, 8, 16)
DEFAULT_SPEEDS = (0.05, 0.1)
BACKENDS = ("local", "ray")
MAX_WORKER_DEATHS = 2
"""A run is retried after its local worker process died, up to this many deaths."""


# ---------------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class GridRun:
    """One cell of the grid: its config, its run directory and what is to be done (``new``, ``resume``,
    ``finished``)."""

    config: LeagueConfig
    run_dir: Path
    state: str


def grid_configs(seeds: Iterable[int], speeds: Iterable[float], modes: Iterable[str], equal_compute: bool = False,
                 **common: Any) -> list[LeagueConfig]:
    """Every (speed, mode, seed) LeagueConfig, validated (``common``: the other LeagueConfig fields).

    :param equal_compute: semi-static runs train ``2 x episodes_per_round`` episodes a round (module
        docstring, "Equal compute").
    :raises LeagueError: for a bad value or two cells with the same run name.
    """
    if equal_compute and "episodes_per_round" in common:
        common = dict(common)
        episodes = common.pop("episodes_per_round")
    else:
        episodes = None
    configs: list[LeagueConfig] = []
    names: dict[str, tuple] = {}
    for speed in speeds:
        if not (isinstance(speed, (int, float)) and math.isfinite(speed)):
            raise LeagueError(f"obstacle speeds must be finite numbers, got {speed!r}")
        for mode in modes:
            for seed in seeds:
                extra = {} if episodes is None else {
                    "episodes_per_round": 2 * episodes if mode == "semi-static" else episodes}
                config = LeagueConfig(mode=mode, seed=seed, obstacle_speed=float(speed), **common, **extra)
                key = (speed, mode, seed)
                if config.run_name in names:
                    if names[config.run_name] == key:
                        continue  # a value listed twice
                    raise LeagueError(f"grid cells {names[config.run_name]} and {key} share the run name "
                                      f"{config.run_name!r}")
                names[config.run_name] = key
                configs.append(config)
    if not configs:
        raise LeagueError("the grid is empty")
    return configs


def _latest_round(run_dir: Path) -> int | None:
    latest = run_dir / "checkpoint" / "LATEST"
    try:
        name = latest.read_text().strip()
    except OSError:
        return None
    if not name.startswith("round_") or not name[6:].isdigit():
        return None
    return int(name[6:])


def _csv_rows(run_dir: Path) -> int | None:
    try:
        with open(run_dir / "rounds.csv", newline="") as handle:
            return sum(1 for _ in csv.DictReader(handle))
    except (OSError, csv.Error):
        return None


def finished(config: LeagueConfig, run_dir: str | os.PathLike[str]) -> bool:
    """A run is finished when its checkpoint names round ``config.rounds`` (or later) and ``rounds.csv`` has
    exactly as many rows."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        return False
    latest = _latest_round(run_dir)
    return latest is not None and latest >= config.rounds and _csv_rows(run_dir) == latest


def plan_grid(configs: Sequence[LeagueConfig], out: str | os.PathLike[str]) -> list[GridRun]:
    """Check every run directory under ``out`` against its config (writes nothing).

    :raises LeagueError: if ``out`` is not a directory, or a run directory holds another configuration or
        unrelated files.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise LeagueError(f"--out {str(out)!r} exists and is not a directory")
    plan = []
    for config in configs:
        run_dir = out / config.run_name
        resume = (run_dir / "config.json").is_file()
        prepare_run_dir(config, run_dir, resume)
        state = "finished" if finished(config, run_dir) else "resume" if resume else "new"
        plan.append(GridRun(config, run_dir, state))
    return plan


# ---------------------------------------------------------------------------------------------- worker
def run_one(config: LeagueConfig, run_dir: str, torch_threads: int | None = None) -> dict[str, Any]:
    """Run (or resume, or skip if finished) one grid cell; never raises: a failure comes back as a record.

    This is the function a local worker process or a Ray task executes.

    :returns: ``run_name``, ``run_dir``, ``status`` (``done``, ``skipped`` or ``failed``), ``resumed``,
        ``rounds`` (rows in ``rounds.csv`` afterwards), ``seconds``, ``host``, ``pid`` and, on failure,
        ``error_type``, ``error`` and ``traceback``.
    """
    import platform

    start = time.perf_counter()
    path = Path(run_dir)
    record: dict[str, Any] = {"run_name": config.run_name, "run_dir": str(path), "status": "done",
                              "resumed": False, "rounds": 0, "seconds": 0.0, "host": platform.node(),
                              "pid": os.getpid()}
    from selfplay.measure import TORCH_THREADS, pinned_threads

    try:
        with pinned_threads(TORCH_THREADS if torch_threads is None else int(torch_threads)):
            if finished(config, path):
                record["status"] = "skipped"
            else:
                record["resumed"] = (path / "config.json").is_file()
                rows = run_league(config, path, resume=record["resumed"])
                record["last_winner"] = rows[-1]["winner"] if rows else None
    except Exception as exc:  # noqa: BLE001 - every failure is reported, the grid goes on
        record.update(status="failed", error_type=type(exc).__name__, error=str(exc),
                      traceback=traceback.format_exc())
    record["rounds"] = _csv_rows(path) or 0
    record["seconds"] = time.perf_counter() - start
    return record


def expected_cost(item: GridRun) -> float:
    """A rough measure of the work left in ``item``, for ordering a grid: the rounds still to play times the
    episodes a round plays (each training team's ``episodes_per_round`` x ``n_envs``, two teams in simultaneous
    mode, plus the evaluation episodes). Only its order matters."""
    config = item.config
    done = (_latest_round(item.run_dir) or 0) if item.state == "resume" else 0
    rounds_left = max(config.rounds - done, 0)
    training_teams = 2 if config.mode == "simultaneous" else 1
    return rounds_left * (training_teams * config.episodes_per_round * config.n_envs + config.eval_episodes)


def longest_first(todo: Sequence[GridRun]) -> list[GridRun]:
    """``todo`` with the costliest runs first (:func:`expected_cost`; ties keep the plan's order): workers that
    take runs in this order finish close together (the longest-processing-time rule), where the plan's order
    can leave one worker running a long simultaneous run alone at the end."""
    return sorted(todo, key=expected_cost, reverse=True)


def _failure(item: GridRun, exc: BaseException, what: str | None = None) -> dict[str, Any]:
    return {"run_name": item.config.run_name, "run_dir": str(item.run_dir), "status": "failed",
            "resumed": item.state == "resume", "rounds": _csv_rows(item.run_dir) or 0, "seconds": 0.0,
            "error_type": type(exc).__name__, "error": what or str(exc) or type(exc).__name__,
            "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))}


def _run_local(todo: list[GridRun], workers: int, threads: int | None,
               report: Callable[[dict[str, Any]], None]) -> None:
    context = multiprocessing.get_context("spawn")
    deaths = {item.run_dir: 0 for item in todo}
    pending = longest_first(todo)
    while pending:
        again: list[GridRun] = []
        with ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=context) as pool:
            futures = {pool.submit(run_one, item.config, str(item.run_dir), threads): item for item in pending}
            for future in as_completed(futures):
                item = futures[future]
                try:
                    result = future.result()
                except BrokenProcessPool as exc:
                    deaths[item.run_dir] += 1
                    if deaths[item.run_dir] < MAX_WORKER_DEATHS:
                        again.append(item)
                        continue
                    result = _failure(item, exc, f"its worker process died {deaths[item.run_dir]} times "
                                                 "(killed or out of memory?)")
                except Exception as exc:  # noqa: BLE001 - e.g. a config that cannot be pickled
                    result = _failure(item, exc)
                report(result)
        pending = longest_first(again)


def _run_ray(todo: list[GridRun], workers: int, address: str | None, threads: int | None,
             report: Callable[[dict[str, Any]], None]) -> None:
    import ray

    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(run_one)
        refs = {task.remote(item.config, str(item.run_dir), threads): item for item in longest_first(todo)}
        remaining = list(refs)
        while remaining:
            done, remaining = ray.wait(remaining, num_returns=1)
            item = refs[done[0]]
            try:
                result = ray.get(done[0])
            except Exception as exc:  # noqa: BLE001 - a worker or node died, the task could not run, ...
                result = _failure(item, exc, f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
            report(result)
    finally:
        if started:
            ray.shutdown()


def run_grid(plan: Sequence[GridRun], backend: str = "local", workers: int | None = None,
             address: str | None = None, torch_threads: int | None = None,
             report: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
    """Run every unfinished cell of ``plan`` on ``backend``; finished ones are reported as ``skipped``.

    :param workers: parallel runs (local processes, or the CPUs of a local Ray instance); default: CPUs.
    :param torch_threads: torch threads per run; default 1.
    :param report: called with each run's record as it completes.
    :returns: one :func:`run_one` record per cell, in plan order.
    """
    if backend not in BACKENDS:
        raise LeagueError(f"unknown backend {backend!r}: use one of {', '.join(BACKENDS)}")
    cpus = os.cpu_count() or 1
    workers = workers or cpus
    results: dict[Path, dict[str, Any]] = {}

    def collect(record: dict[str, Any]) -> None:
        results[Path(record["run_dir"])] = record
        if report is not None:
            report(record)

    todo = []
    for item in plan:
        if item.state == "finished":
            collect({"run_name": item.config.run_name, "run_dir": str(item.run_dir), "status": "skipped",
                     "resumed": False, "rounds": _csv_rows(item.run_dir) or 0, "seconds": 0.0})
        else:
            todo.append(item)
    if todo:
        if backend == "local":
            _run_local(todo, workers, 1 if torch_threads is None else torch_threads, collect)
        else:
            _run_ray(todo, workers, address, 1 if torch_threads is None else torch_threads, collect)
    return [results[item.run_dir] for item in plan]


# ---------------------------------------------------------------------------------------------- CLI
def _split(values: Sequence[str]) -> list[str]:
    return [part for value in values for part in value.replace(",", " ").split()]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m selfplay.analysis.compare",
        description="Run the paper's grid (seeds x obstacle speeds x modes) of league runs in parallel, "
                    "then write the report with Figures 2 and 3.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seeds", nargs="+", default=[str(s) for s in DEFAULT_SEEDS], help="run seeds")
    parser.add_argument("--scenario", default="uav_confrontation_v0",
                        help="registered scenario of every run (selfplay.scenarios); obstacle speeds are the UAVs'")
    parser.add_argument("--obstacle-speeds", nargs="+", default=None,
                        help="peak obstacle speeds v_max, m/s (UAV scenario; default 0.05 0.1)")
    parser.add_argument("--modes", nargs="+", default=list(MODES), help="league modes")
    parser.add_argument("--rounds", type=int, default=100, help="rounds per run")
    parser.add_argument("--out", default=str(Path("runs") / "compare"), help="folder of the run directories "
                        "and the report")
    parser.add_argument("--backend", default="local", help="local (process pool) or ray (Ray tasks)")
    parser.add_argument("--address", default=None, help="Ray cluster address (--backend ray; default: start "
                        "a local instance)")
    parser.add_argument("--workers", type=int, default=None,
                        help="parallel runs (local processes / CPUs of a local Ray instance); default: CPUs")
    parser.add_argument("--threads-per-run", type=int, default=None,
                        help="torch threads per run (default 1: the presets' small networks step fastest on one)")
    parser.add_argument("--algo", default="maddpg", help="algorithm preset: maddpg (DDPG-style) or matd3")
    parser.add_argument("--episodes-per-round", type=int, default=1, help="training episodes per training team")
    parser.add_argument("--n-envs", type=int, default=1,
                        help="arenas each training team steps at once (the league's --n-envs; 1 = the paper's protocol)")
    parser.add_argument("--eval-episodes", type=int, default=1, help="evaluation episodes per round")
    parser.add_argument("--eval-noise", type=float, default=None,
                        help="std of the evaluation action noise (default: the training noise; 0: deterministic)")
    parser.add_argument("--env", action="append", default=[], metavar="KEY=VALUE",
                        help="scenario override for every run (repeatable), a field of envs.config.UAVConfig")
    parser.add_argument("--preset", action="append", default=[], metavar="KEY=VALUE",
                        help="algorithm preset override for every run (repeatable), a field of "
                             "policies.presets.AlgoPreset, over the scenario's training defaults (as the league's)")
    parser.add_argument("--training", action="append", default=[], metavar="KEY=VALUE",
                        help="the league's --training (repeatable), for every run")
    parser.add_argument("--equal-compute", action="store_true",
                        help="semi-static runs train 2 x --episodes-per-round episodes a round: as many gradient "
                             "steps as simultaneous play spends on its two teams (use its own --out)")
    parser.add_argument("--rate-every", type=int, default=25,
                        help="the league's --rate-every for every run (live ratings against the anchor panel; 0: none)")
    parser.add_argument("--h2h-episodes", type=int, default=2,
                        help="head to head: episodes of every semi-static snapshot against every simultaneous one "
                             "of its cell, per pairing and seat, at the last round (0: none); head_to_head.csv and "
                             "the report's 'Head to head'")
    parser.add_argument("--device", default="cpu", help="torch device of every run")
    parser.add_argument("--quiet", action="store_true", help="print only the final summary")
    return parser


def _ints(values: Sequence[str], flag: str) -> list[int]:
    out = []
    for value in _split(values):
        try:
            out.append(int(value))
        except ValueError:
            raise LeagueError(f"{flag} expects integers, got {value!r}") from None
    return out


def _floats(values: Sequence[str], flag: str) -> list[float]:
    out = []
    for value in _split(values):
        try:
            number = float(value)
        except ValueError:
            raise LeagueError(f"{flag} expects numbers, got {value!r}") from None
        if not math.isfinite(number) or number < 0:
            raise LeagueError(f"{flag} expects finite numbers >= 0, got {value!r}")
        out.append(number)
    return out


def configs_from_args(args: argparse.Namespace) -> list[LeagueConfig]:
    """The grid's validated configs (LeagueError for bad input)."""
    from envs.config import parse_env_overrides

    uav = args.scenario == "uav_confrontation_v0"
    try:
        env = parse_env_overrides(args.env) if uav else _parse_overrides(args.env, "--env")
    except ValueError as exc:
        raise LeagueError(f"--env: {exc}") from exc
    if uav:
        speeds = _floats(args.obstacle_speeds or [f"{v:g}" for v in DEFAULT_SPEEDS], "--obstacle-speeds")
    elif args.obstacle_speeds is not None:
        raise LeagueError(f"--obstacle-speeds applies to the UAV scenario only, not {args.scenario!r}")
    else:
        speeds = [LeagueConfig.obstacle_speed]  # unused by the scenario; one grid column
    common = dict(algo=args.algo, rounds=args.rounds, episodes_per_round=args.episodes_per_round, n_envs=args.n_envs,
                  eval_episodes=args.eval_episodes, eval_noise=args.eval_noise, env=env,
                  preset_overrides=_parse_overrides(args.preset, "--preset"),
                  training_overrides=_parse_overrides(args.training, "--training"), rate_every=args.rate_every,
                  device=args.device, quiet=True,
                  scenario=args.scenario)
    return grid_configs(_ints(args.seeds, "--seeds"), speeds, _split(args.modes), equal_compute=args.equal_compute,
                        **common)


def _check_backend(args: argparse.Namespace) -> None:
    if args.backend not in BACKENDS:
        raise LeagueError(f"unknown --backend {args.backend!r}: use one of {', '.join(BACKENDS)}")
    if args.address and args.backend != "ray":
        raise LeagueError("--address needs --backend ray")
    for flag, value in (("--workers", args.workers), ("--threads-per-run", args.threads_per_run)):
        if value is not None and value < 1:
            raise LeagueError(f"{flag} must be >= 1, got {value}")
    if args.backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise LeagueError("--backend ray needs Ray: pip install 'ray>=2.9' (or the package's [ray] extra)") \
                from None


def _write_json(path: Path, data: Any) -> None:
    from selfplay.teamview.snapshots import atomic_write

    atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(data, indent=2, default=str)))


def _describe(record: dict[str, Any], rounds: int) -> str:
    name = record["run_name"]
    if record["status"] == "skipped":
        return f"{name}: already finished ({record['rounds']} rounds), skipped"
    if record["status"] == "failed":
        return (f"{name}: FAILED after {record['rounds']} of {rounds} rounds: "
                f"{record.get('error_type', 'Error')}: {record.get('error', '')}".splitlines()[0])
    how = "resumed, now" if record.get("resumed") else "ran"
    last = f", last winner {record['last_winner']}" if record.get("last_winner") else ""
    return f"{name}: {how} {record['rounds']} rounds in {record['seconds']:.1f} s{last}"


def _append_failures(report_md: Path, failures: list[dict[str, Any]]) -> None:
    lines = ["", "## Failed runs", "",
             f"{len(failures)} run(s) of the last `selfplay.analysis.compare` invocation failed (details in "
             "`failures.json`); a run directory that holds completed rounds is still in the tables above.", ""]
    for f in failures:
        lines.append(f"* `{f['run_name']}` after {f['rounds']} round(s): {f.get('error_type', 'Error')}: "
                     f"{(f.get('error') or '').splitlines()[0] if f.get('error') else ''}")
    with open(report_md, "a", encoding="utf-8") as handle:
        handle.write("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        _check_backend(args)
        configs = configs_from_args(args)
        out = Path(args.out)
        plan = plan_grid(configs, out)
    except LeagueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.h2h_episodes < 0:
        print(f"error: --h2h-episodes must be >= 0, got {args.h2h_episodes}", file=sys.stderr)
        return 2
    say = (lambda *_, **__: None) if args.quiet else print
    todo = sum(item.state != "finished" for item in plan)
    where = args.address or ("a local Ray instance" if args.backend == "ray" else "local processes")
    say(f"grid: {len(plan)} runs ({todo} to run or resume, {len(plan) - todo} finished) on {where}, "
        f"{args.rounds} rounds each, into {out}", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    counter = {"n": 0}

    def report(record: dict[str, Any]) -> None:
        counter["n"] += 1
        say(f"[{counter['n']}/{len(plan)}] {_describe(record, args.rounds)}", flush=True)

    start = time.perf_counter()
    results = run_grid(plan, backend=args.backend, workers=args.workers, address=args.address,
                       torch_threads=args.threads_per_run, report=report)
    seconds = time.perf_counter() - start
    failures = [r for r in results if r["status"] == "failed"]
    _write_json(out / "failures.json", failures)
    _write_json(out / "compare.json", {"command": " ".join(sys.argv), "backend": args.backend,
                                       "address": args.address, "workers": args.workers or os.cpu_count(),
                                       "rounds": args.rounds, "seconds": seconds, "runs": results})

    from selfplay.analysis.figures import figure3_callback
    from selfplay.analysis.head_to_head import play_head_to_head
    from selfplay.analysis.report import find_runs, write_report

    if args.h2h_episodes and not failures:
        rows = play_head_to_head(find_runs(out)[0], out, episodes=args.h2h_episodes)
        say(f"head to head: {len(rows)} episodes into {out / 'head_to_head.csv'}", flush=True)

    report_md = None
    try:
        written = write_report(out, figure3_callback=figure3_callback)
        report_md = Path(written["report_md"])
    except ValueError as exc:
        print(f"no report: {exc}", file=sys.stderr)
    if report_md is not None and failures:
        _append_failures(report_md, failures)

    counts = {status: sum(r["status"] == status for r in results) for status in ("done", "skipped", "failed")}
    print(f"grid finished in {seconds:.1f} s: {counts['done']} ran, {counts['skipped']} already finished, "
          f"{counts['failed']} failed" + (f"; report: {report_md}" if report_md else ""))
    for f in failures:
        print(f"  failed: {_describe(f, args.rounds)}", file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
