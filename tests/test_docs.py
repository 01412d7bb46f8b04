"""The docs hold together: their links resolve, and the README's commands exist.

* Every relative link in ``README.md``, ``docs/*.md``, ``BENCHMARKS.md`` and ``results/README.md`` names an existing
  file or folder, and an anchor ``#x`` names a heading of the linked Markdown file (GitHub's slugs).
* Every command of the README's ``bash`` blocks that runs this project (``selfplay SUB ...``,
  ``python3 -m selfplay...``) prints its ``--help`` with exit status 0, and every ``--flag`` that a command of the
  README or of ``docs/guide.md`` uses is one its ``--help`` lists.
* The link checker itself finds a broken link and a broken anchor.

``selfplay SUB`` runs as ``python -m selfplay SUB`` where ``selfplay/__main__.py`` exists, else as the module the
subcommand stands for (:data:`SUBCOMMAND_MODULES`), so the test runs before the console script is installed.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import unicodedata
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import unquote

import pytest

from selfplay.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]

DOC_FILES = ("README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md")),
             "BENCHMARKS.md", "results/README.md")
"""The Markdown files whose links are checked."""

SUBCOMMAND_MODULES = {name: command.module for name, command in COMMANDS.items()}
"""``selfplay SUB`` -> the module that takes the same flags (``python -m MODULE``)."""

HELP_TIMEOUT_S = 180


# --- Markdown: headings, slugs, links ------------------------------------------------------------------------------

_FENCE = re.compile(r"^ {0,3}(```|~~~)")
_INLINE_CODE = re.compile(r"(`+)(?:(?!\1).)+?\1")
_INLINE_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*(<[^>]*>|[^()\s]*(?:\([^()\s]*\)[^()\s]*)*)"
                          r"(?:\s+(?:\"[^\"]*\"|'[^']*'))?\s*\)")
_REFERENCE_DEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)")
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the lines outside fenced code blocks."""
    out, fence = [], None
    for number, line in enumerate(text.splitlines(), 1):
        match = _FENCE.match(line)
        if fence is None and match:
            fence = match.group(1)
            continue
        if fence is not None:
            if line.strip().startswith(fence):
                fence = None
            continue
        out.append((number, line))
    return out


def github_slug(heading: str) -> str:
    """GitHub's anchor of a heading: its text (links and code marks dropped) lower-cased, every character but
    letters, digits, ``_``, ``-`` and spaces dropped, spaces turned into ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text stays, its target goes
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    kept = "".join(c for c in text if c in " -_" or unicodedata.category(c)[0] in "LMN")
    return kept.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The anchors of a Markdown file's headings, repeated headings numbered ``-1``, ``-2`` as GitHub does."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose_lines(path.read_text(encoding="utf-8")):
        match = _HEADING.match(line)
        if not match:
            continue
        slug = github_slug(match.group(2))
        if slug in seen:
            seen[slug] += 1
            out.add(f"{slug}-{seen[slug]}")
        else:
            seen[slug] = 0
            out.add(slug)
    return out


def links(path: Path) -> list[tuple[int, str]]:
    """(line number, target) of every inline link, image and reference definition outside code."""
    out = []
    for number, line in prose_lines(path.read_text(encoding="utf-8")):
        line = _INLINE_CODE.sub("", line)
        for match in _INLINE_LINK.finditer(line):
            out.append((number, match.group(1)))
        match = _REFERENCE_DEF.match(line)
        if match:
            out.append((number, match.group(1)))
    return [(n, t[1:-1] if t.startswith("<") and t.endswith(">") else t) for n, t in out]


def broken_links(path: Path, root: Path) -> list[str]:
    """What is wrong with a Markdown file's relative links: a missing file, or an anchor that no heading of the
    linked Markdown file has. ``root`` is the repository root (for links starting with ``/``)."""
    problems = []
    for number, target in links(path):
        if not target or _SCHEME.match(target) or target.startswith("//"):
            continue  # a web address, mailto:, ...
        file_part, _, anchor = target.partition("#")
        file_part = unquote(file_part)
        if not file_part:
            linked = path
        elif file_part.startswith("/"):
            linked = root / file_part.lstrip("/")
        else:
            linked = path.parent / file_part
        where = f"{path.relative_to(root) if path.is_relative_to(root) else path}:{number}: {target}"
        if not linked.exists():
            problems.append(f"{where}: no such file {linked}")
            continue
        if not anchor:
            continue
        if linked.is_file() and linked.suffix.lower() in (".md", ".markdown"):
            if unquote(anchor).lower() not in anchors(linked):
                problems.append(f"{where}: no heading #{anchor} in {linked.name}")
        elif not re.fullmatch(r"L\d+(-L\d+)?", anchor):  # GitHub's line anchors are the only others that resolve
            problems.append(f"{where}: anchor #{anchor} into a file that is not Markdown")
    return problems


@pytest.mark.parametrize("name", DOC_FILES)
def test_links_resolve(name):
    path = ROOT / name
    assert path.is_file(), f"{name} is missing"
    assert broken_links(path, ROOT) == []


def test_link_checker_finds_broken_links(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "other.md").write_text("# Other page\n\n## The `league`: rounds & files\n\ntext\n")
    (tmp_path / "data.csv").write_text("a,b\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# Page title\n\n"
        "Good: [other](docs/other.md), [section](docs/other.md#the-league-rounds--files), [self](#page-title),\n"
        "[a folder](docs/), [data](data.csv), [web](https://example.com/x#y), [root](/docs/other.md#other-page).\n\n"
        "Bad: [missing](docs/missing.md) and [anchor](docs/other.md#no-such-heading) and [self](#nowhere)\n"
        "and ![image](img/none.png) and [anchored csv](data.csv#top).\n\n"
        "[ref]: docs/gone.md\n\n"
        "```bash\n# [not a link](nowhere.md) inside code\n```\n"
        "Inline code `[not a link](nowhere.md)` is not a link either.\n")
    problems = broken_links(page, tmp_path)
    assert len(problems) == 6, problems
    for needle in ("docs/missing.md", "#no-such-heading", "#nowhere", "img/none.png", "data.csv#top",
                   "docs/gone.md"):
        assert sum(needle in p for p in problems) == 1, (needle, problems)


def test_github_slugs(tmp_path):
    assert github_slug("The environment: `uav_confrontation_v0`") == "the-environment-uav_confrontation_v0"
    assert github_slug("Today's figures") == "todays-figures"
    assert github_slug("12. Reproducing the paper: the grid with each learner") == \
        "12-reproducing-the-paper-the-grid-with-each-learner"
    assert github_slug("Snapshots & [the format](x.md)") == "snapshots--the-format"
    page = tmp_path / "page.md"
    page.write_text("# A\n\n## Same\n\n## Same\n\n```\n# not a heading\n```\n")
    assert anchors(page) == {"a", "same", "same-1"}


# --- Commands in the docs ------------------------------------------------------------------------------------------


def strip_comment(line: str) -> str:
    """A shell line without its comment: from a ``#`` that starts a word, outside quotes, to the end."""
    quote = None
    for index, char in enumerate(line):
        if quote:
            if char == quote:
                quote = None
        elif char in "'\"":
            quote = char
        elif char == "#" and (index == 0 or line[index - 1].isspace()):
            return line[:index]
    return line


def bash_commands(path: Path) -> list[list[str]]:
    """The commands of a Markdown file's ``bash`` / ``sh`` / ``shell`` code blocks, each a token list: lines
    continued with ``\\`` joined, comments dropped, ``&&``, ``||``, ``;`` and ``|`` splitting commands."""
    commands, block = [], None
    for line in path.read_text(encoding="utf-8").splitlines():
        stripped = line.strip()
        if block is None:
            if re.match(r"^(```|~~~)\s*(bash|sh|shell|console)\b", stripped):
                block = []
            continue
        if stripped.startswith("```") or stripped.startswith("~~~"):
            text = "\n".join(block).replace("\\\n", " ")
            for source in text.splitlines():
                lexer = shlex.shlex(strip_comment(source), posix=True, punctuation_chars=True)
                lexer.whitespace_split = True
                lexer.commenters = ""
                command: list[str] = []
                for token in lexer:
                    if token in ("&&", "||", ";", "|", "&"):
                        if command:
                            commands.append(command)
                        command = []
                    else:
                        command.append(token)
                if command:
                    commands.append(command)
            block = None
            continue
        block.append(line.removeprefix("$ "))
    return commands


def project_invocation(command: list[str]) -> tuple[list[str], list[str]] | None:
    """For a command that runs this project: (``-m`` arguments up to the subcommand, the remaining arguments);
    None for any other command (``pip``, ``pytest``, ``git``, ...).

    ``selfplay SUB ...`` and ``python -m selfplay SUB ...`` become ``-m selfplay SUB`` where ``selfplay/__main__.py``
    exists, else ``-m MODULE`` of :data:`SUBCOMMAND_MODULES`; ``python -m selfplay.x.y ...`` stays ``-m selfplay.x.y``.

    :raises AssertionError: for a ``selfplay`` subcommand this test does not know.
    """
    words = [w for w in command if not re.match(r"^[A-Z_][A-Z0-9_]*=", w)]  # drop leading VAR=value
    if not words:
        return None
    if words[0] == "selfplay":
        rest = words[1:]
    elif re.fullmatch(r"(python3?(\.\d+)?|.*/python3?(\.\d+)?)", words[0]) and words[1:2] == ["-m"] \
            and len(words) > 2 and words[2].split(".")[0] == "selfplay":
        if words[2] != "selfplay":
            return ["-m", words[2]], words[3:]
        rest = words[3:]
    else:
        return None
    assert rest and not rest[0].startswith("-"), f"{' '.join(command)}: no subcommand after `selfplay`"
    sub = rest[0]
    assert sub in SUBCOMMAND_MODULES, f"{' '.join(command)}: unknown subcommand {sub!r} (known: " \
                                      f"{', '.join(SUBCOMMAND_MODULES)})"
    if (ROOT / "selfplay" / "__main__.py").is_file():
        return ["-m", "selfplay", sub], rest[1:]
    return ["-m", SUBCOMMAND_MODULES[sub]], rest[1:]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT)
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _run_help(prefix: tuple[str, ...]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *prefix, "--help"], cwd=ROOT, env=_env(), capture_output=True,
                          text=True, timeout=HELP_TIMEOUT_S)


def readme_invocations() -> list[tuple[str, ...]]:
    found = []
    for command in bash_commands(ROOT / "README.md"):
        invocation = project_invocation(command)
        if invocation is not None and tuple(invocation[0]) not in found:
            found.append(tuple(invocation[0]))
    return found


def test_readme_commands_print_help():
    """Each distinct command word and subcommand of the README, run with ``--help`` (in parallel: each one starts
    torch)."""
    invocations = readme_invocations()
    assert len(invocations) >= 2, f"the README's bash blocks should show the project's commands, found {invocations}"
    with ThreadPoolExecutor(max_workers=min(4, len(invocations))) as pool:
        results = dict(zip(invocations, pool.map(_run_help, invocations)))
    failed = {" ".join(k): (r.returncode, r.stderr[-2000:]) for k, r in results.items()
              if r.returncode != 0 or "usage:" not in r.stdout}
    assert not failed, failed


_HELP_SCRIPT = r"""
import contextlib, io, json, re, runpy, sys, warnings

def run_help(module, args):
    buffer, code = io.StringIO(), 0
    sys.argv = [module, *args, "--help"]
    with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except Exception as exc:  # noqa: BLE001  (reported as a failure of that command)
            code, _ = 1, buffer.write(f"{type(exc).__name__}: {exc}")
    return [code, buffer.getvalue()]

out = {}
for module, args, words in json.loads(sys.argv[1]):
    key = json.dumps([module, args])
    if key not in out:
        out[key] = run_help(module, args)
    choices = re.search(r"\{([\w,-]+)\}", out[key][1])  # a sub-subcommand, as {export,list} in the usage
    for word in words:
        deeper = json.dumps([module, [*args, word]])
        if choices and word in choices.group(1).split(",") and deeper not in out:
            out[deeper] = run_help(module, [*args, word])
print(json.dumps(out))
"""


def _helps(requests: list[tuple[str, list[str], list[str]]]) -> dict[tuple[str, tuple[str, ...]], tuple[int, str]]:
    """``--help`` of many commands in one Python process (one torch import). A request is (module, arguments up
    to the subcommand, the first positional words that follow); a word that the usage offers as a choice is a
    sub-subcommand, whose ``--help`` is taken too. Returns (module, arguments) -> (exit status, text)."""
    result = subprocess.run([sys.executable, "-c", _HELP_SCRIPT, json.dumps(requests)], cwd=ROOT, env=_env(),
                            capture_output=True, text=True, timeout=HELP_TIMEOUT_S)
    assert result.returncode == 0, result.stderr[-3000:]
    raw = json.loads(result.stdout.strip().splitlines()[-1])
    return {(m, tuple(a)): (code, text) for (m, a), (code, text) in
            ((json.loads(k), v) for k, v in raw.items())}


def _flag_names(args: list[str]) -> list[str]:
    return [a.split("=", 1)[0] for a in args if re.match(r"^--[A-Za-z]", a)]


def test_doc_commands_use_real_flags():
    """Every ``--flag`` of a project command in the README's and the guide's bash blocks is listed by that
    command's ``--help`` (a sub-subcommand such as ``snapshots export`` by its own)."""
    uses = []  # (file, command text, module, subcommand args, remaining args)
    for name in ("README.md", "docs/guide.md"):
        for command in bash_commands(ROOT / name):
            invocation = project_invocation(command)
            if invocation is not None:
                prefix, rest = invocation
                uses.append((name, " ".join(command), prefix[1], prefix[2:], rest))
    assert uses, "no project commands found in the README and the guide"
    words: dict[tuple[str, tuple[str, ...]], set[str]] = {}
    for _, _, module, sub, rest in uses:
        found = words.setdefault((module, tuple(sub)), set())
        if rest and not rest[0].startswith("-"):
            found.add(rest[0])
    helps = _helps([(module, list(sub), sorted(found)) for (module, sub), found in sorted(words.items())])
    problems = []
    for name, text, module, sub, rest in uses:
        key = (module, tuple(sub))
        if rest and (module, (*sub, rest[0])) in helps:
            key = (module, (*sub, rest[0]))
        code, help_text = helps[key]
        if code != 0:
            problems.append(f"{name}: `{text}`: --help exited {code}: {help_text[-500:]}")
            continue
        for flag in _flag_names(rest):
            if not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", help_text):
                problems.append(f"{name}: `{text}`: {flag} is not an option of `python -m {module} {' '.join(key[1])}`")
    assert not problems, "\n".join(problems)


def test_command_parser_maps_subcommands(tmp_path):
    """The command parsing itself: continuation lines, comments, chains; unknown subcommands fail."""
    via_main = (ROOT / "selfplay" / "__main__.py").is_file()
    league = ["-m", "selfplay", "league"] if via_main else ["-m", "selfplay.league"]
    assert project_invocation(["selfplay", "league", "--rounds", "100"]) == (league, ["--rounds", "100"])
    assert project_invocation(["python3", "-m", "selfplay", "league", "--quiet"]) == (league, ["--quiet"])
    assert project_invocation(["python", "-m", "selfplay.analysis.report", "runs/x"]) == \
        (["-m", "selfplay.analysis.report"], ["runs/x"])
    assert project_invocation(["python3", "-m", "pip", "install", "-e", "."]) is None
    assert project_invocation(["python3", "-m", "pytest", "-q", "tests"]) is None
    with pytest.raises(AssertionError, match="unknown subcommand"):
        project_invocation(["selfplay", "leauge", "--rounds", "3"])
    page = tmp_path / "page.md"
    page.write_text("```bash\npython3 -m pip install -e . && selfplay league --rounds 2 \\\n"
                    "    --quiet   # a comment\nselfplay report runs/x#1; echo 'a # b'\n```\n"
                    "```python\nselfplay compare\n```\n")
    assert bash_commands(page) == [["python3", "-m", "pip", "install", "-e", "."],
                                   ["selfplay", "league", "--rounds", "2", "--quiet"],
                                   ["selfplay", "report", "runs/x#1"], ["echo", "a # b"]]
