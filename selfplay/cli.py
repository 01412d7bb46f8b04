"""``selfplay``: one command line for the project's tools.

``selfplay SUBCOMMAND [FLAGS...]`` (also ``python -m selfplay ...``) runs the ``main(argv)`` of the
subcommand's module with the rest of the command line, so each subcommand takes exactly the flags of
``python -m <module>``; ``selfplay SUBCOMMAND --help`` lists them under the prog ``selfplay SUBCOMMAND``.
A subcommand's module is imported only when it runs, so ``selfplay --help`` starts without torch.

Bad input (an unknown subcommand, a flag argparse refuses) exits with status 2 after one line on stderr
that names it. This module sits above the layers of ``tests/test_layout.py``: it may import any of them and
none imports it.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType

__all__ = ["COMMANDS", "PROG", "main"]

PROG = "selfplay"


@dataclass(frozen=True)
class Command:
    """A subcommand: the module whose ``main(argv)`` and ``build_parser()`` it runs, and its one-line summary."""

    module: str
    summary: str


COMMANDS: dict[str, Command] = {
    "league": Command("selfplay.league.cli",
                      "one league run: semi-static or simultaneous self-play of two teams"),
    "compare": Command("selfplay.analysis.compare",
                       "a grid of league runs (seeds x obstacle speeds x modes) in parallel, then its report"),
    "report": Command("selfplay.analysis.report",
                      "the report of league runs beside the paper's tables, claims and figures"),
    "ratings": Command("selfplay.analysis.ratings",
                       "a cross-play tournament of league snapshots and scripted teams, rated with OpenSkill"),
    "exploit": Command("selfplay.analysis.exploit",
                       "approximate exploitability: a fresh best response trained against each run's snapshots"),
    "curves": Command("selfplay.analysis.curves",
                      "strength curves: each run's snapshots of several rounds against the scripted anchors"),
    "generations": Command("selfplay.analysis.generations",
                           "a cross-generation matrix: each listed round of one team against each of the other's"),
    "replay": Command("selfplay.analysis.replay",
                      "one match between two snapshots (or scripted teams) as a GIF or MP4"),
    "snapshots": Command("selfplay.teamview.snapshots",
                         "list a run's policy snapshots, or convert older .zip snapshots to .safetensors"),
}
"""Subcommand -> the module it runs, in the order ``selfplay --help`` lists them."""


def _help() -> str:
    width = max(map(len, COMMANDS))
    lines = [f"usage: {PROG} SUBCOMMAND [FLAGS...]", "",
             "Semi-static self-play of two teams (the UAV confrontation by default): train leagues, run the "
             "paper's grid, report, rate and replay.", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {command.summary}" for name, command in COMMANDS.items()]
    lines += ["", f"`{PROG} SUBCOMMAND --help` lists a subcommand's flags; `python -m selfplay` is the same command."]
    return "\n".join(lines)


def _fail(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _one_line_errors(parser: argparse.ArgumentParser) -> None:
    """Make ``parser.error`` print one line (no usage) that points at ``--help``, then exit with status 2."""
    def error(message: str):
        parser.exit(2, f"{parser.prog}: error: {message} (see `{parser.prog} --help`)\n")

    parser.error = error  # type: ignore[method-assign]


def _retitle(parser: argparse.ArgumentParser, prog: str) -> None:
    """Rename ``parser`` (and its sub-parsers, named after it) to ``prog``; errors on one line."""
    old = parser.prog
    parser.prog = prog
    _one_line_errors(parser)
    for action in parser._actions:  # noqa: SLF001 (argparse keeps its sub-parsers only here)
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for sub in action.choices.values():
                if sub.prog.startswith(old):
                    sub.prog = prog + sub.prog[len(old):]
                _one_line_errors(sub)


@contextmanager
def _titled(module: ModuleType, prog: str) -> Iterator[None]:
    """While inside, the parser ``module.main`` builds with ``module.build_parser()`` is named ``prog``."""
    build = module.build_parser

    def build_titled(*args, **kwargs) -> argparse.ArgumentParser:
        parser = build(*args, **kwargs)
        _retitle(parser, prog)
        return parser

    module.build_parser = build_titled
    try:
        yield
    finally:
        module.build_parser = build


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``selfplay SUBCOMMAND [FLAGS...]`` (``argv`` defaults to ``sys.argv[1:]``); returns the exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    names = ", ".join(COMMANDS)
    if not args:
        return _fail(f"missing subcommand: one of {names} (see `{PROG} --help`)")
    name, rest = args[0], args[1:]
    if name in ("-h", "--help"):
        print(_help())
        return 0
    if name not in COMMANDS:
        if name.startswith("-"):
            return _fail(f"unknown option {name!r}: the first argument is a subcommand, one of {names} "
                         f"(see `{PROG} --help`)")
        close = difflib.get_close_matches(name, COMMANDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return _fail(f"unknown subcommand {name!r}{hint}: use one of {names} (see `{PROG} --help`)")
    module = importlib.import_module(COMMANDS[name].module)
    try:
        with _titled(module, f"{PROG} {name}"):
            status = module.main(rest)
    except SystemExit as exit_:  # argparse: --help (0) and refused flags (2)
        status = exit_.code
    if status is None:
        return 0
    if isinstance(status, int):
        return status
    print(status, file=sys.stderr)
    return 1
