"""A run's files: the resume checkpoint, ``rounds.csv``, the run record, and checking a run directory.

The checkpoint (``checkpoint/`` of a run) holds both full models with their optimizers in SB3's own
``model.save`` (a ``.zip`` with cloudpickled objects) and the replay buffers in this module's compact
:func:`save_replay_buffer` (``.npz``, no pickle). It is a run's own file in its own run directory, read only by
``--resume``; **never resume from a checkpoint taken from someone else**: loading it unpickles, and so can run any
code it holds.

Layout: ``checkpoint/round_XXX/`` (the models and ``state.json``), ``checkpoint/buffers/`` (the buffers'
incremental files) and ``checkpoint/LATEST``, which names the complete round folder and is switched by an atomic
rename, so a run killed at any moment (SIGKILL included) resumes from its last completed round. Every file is
written to a temporary name and renamed.
"""

from __future__ import annotations

import csv
import json
import platform
import shutil
import subprocess
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import torch as th

from policies.presets import without_removed_fields
from selfplay.league.config import ROUND_FIELDS, LeagueConfig, LeagueError
from selfplay.teamview.snapshots import atomic_write

__all__ = ["BUFFER_FOLDER", "Checkpoint", "code_version", "filled_rows", "load_replay_buffer", "machine_facts",
           "package_versions", "prepare_run_dir", "read_progress", "save_replay_buffer", "write_rounds_csv"]

BUFFER_FOLDER = "buffers"
"""Inside ``checkpoint/``: the replay buffers' incremental files."""


_BUFFER_ARRAYS = ("observations", "actions", "rewards", "dones", "timeouts")
_NEXT_ROWS, _NEXT_VALUES = "next_observation_rows", "next_observations_at_rows"


def _following_observations(observations: np.ndarray) -> np.ndarray:
    """Each row's following row (circularly): what a row's next observation is inside an episode."""
    return np.roll(observations, -1, axis=0)


def filled_rows(buffer) -> int:
    """How many rows of an SB3 replay buffer hold transitions (all of them once it has wrapped round)."""
    return buffer.buffer_size if buffer.full else buffer.pos


def save_replay_buffer(buffer, path: str | Path, start: int = 0) -> int:
    """Write the filled part of an SB3 ``ReplayBuffer`` from row ``start`` on (compressed ``.npz``, atomic).

    SB3's own ``save_replay_buffer`` pickles the whole preallocated buffer (1e6 rows at the paper preset,
    gigabytes); this keeps only the rows written so far, so a resume checkpoint stays small. Every array the
    buffer holds comes back exactly: observations, actions, rewards, dones, the timeouts that mark truncated
    episodes and, for a buffer without ``optimize_memory_usage``, the next observations. Inside an episode a
    row's next observation is the following row's observation, so only the rows where it is not (an
    episode's last step, the file's last row) are written.

    With ``start`` > 0 the file is one chunk of an incremental checkpoint: the rows ``start`` to the newest,
    for a buffer whose rows before ``start`` are already on disk and unchanged (SB3 only appends until the
    buffer wraps round). :func:`load_replay_buffer` loads the chunks in order.

    :returns: the end of the rows written (the buffer's filled length).
    :raises ValueError: if ``start`` is not within the filled rows, or is > 0 for a buffer that has wrapped
        round (its older rows are overwritten in place, so it is written whole).
    """
    filled = filled_rows(buffer)
    if not 0 <= start <= filled or (start > 0 and buffer.full):
        raise ValueError(f"cannot write a replay buffer chunk from row {start}: the buffer holds {filled} rows"
                         + (" and has wrapped round (write it whole, start=0)" if buffer.full else ""))
    arrays: dict[str, Any] = {"pos": np.array(buffer.pos), "full": np.array(buffer.full), "start": np.array(start)}
    for name in _BUFFER_ARRAYS:
        end = filled
        if name == "observations" and buffer.optimize_memory_usage and not buffer.full:
            end = min(filled + 1, buffer.buffer_size)  # next_obs of the last row lives one row further
        arrays[name] = getattr(buffer, name)[start:end]
    if not buffer.optimize_memory_usage:
        next_observations = buffer.next_observations[start:filled]
        differs = next_observations != _following_observations(buffer.observations[start:filled])
        rows = np.flatnonzero(differs.reshape(filled - start, -1).any(axis=1))
        arrays[_NEXT_ROWS], arrays[_NEXT_VALUES] = rows, next_observations[rows]

    def write(tmp: str) -> None:
        with open(tmp, "wb") as handle:
            np.savez_compressed(handle, **arrays)

    atomic_write(path, write)
    return filled


def _restore(target: np.ndarray, rows: np.ndarray, name: str, start: int) -> None:
    if rows.shape[1:] != target.shape[1:] or start + rows.shape[0] > target.shape[0]:
        raise ValueError(f"replay buffer {name} of shape {rows.shape} from row {start} does not fit {target.shape}")
    target[start: start + rows.shape[0]] = rows


def load_replay_buffer(buffer, path: str | Path) -> tuple[int, int]:
    """Restore rows written by :func:`save_replay_buffer` into a buffer of the same shape and kind; the
    buffer's ``pos`` and ``full`` become the file's. Chunks of an incremental checkpoint load in order.

    :returns: the file's rows, ``(start, end)``; files written without ``start`` start at row 0.
    :raises ValueError: if an array does not fit, or the file and the buffer disagree on whether next
        observations are stored apart (``optimize_memory_usage``).
    """
    with np.load(path) as data:
        start = int(data["start"]) if "start" in data.files else 0
        for name in _BUFFER_ARRAYS:
            _restore(getattr(buffer, name), data[name], name, start)
        has_next = _NEXT_ROWS in data.files
        if has_next == buffer.optimize_memory_usage:
            raise ValueError(f"replay buffer file {str(path)!r} {'holds' if has_next else 'lacks'} next "
                             f"observations, the buffer has optimize_memory_usage={buffer.optimize_memory_usage}")
        end = start + data["actions"].shape[0]
        if has_next:
            _restore(buffer.next_observations, _following_observations(data["observations"]), "next_observations",
                     start)
            buffer.next_observations[start + data[_NEXT_ROWS]] = data[_NEXT_VALUES]
        buffer.pos = int(data["pos"])
        buffer.full = bool(data["full"])
    return start, end


class Checkpoint:
    """The rolling resume point of one run directory (module docstring)."""

    def __init__(self, out: str | Path, teams: Sequence[str]):
        self.root = Path(out) / "checkpoint"
        self.teams = tuple(teams)
        # per team, the files that rebuild its replay buffer, in order: {"file", "start", "end"}
        self.buffer_files: dict[str, list[dict[str, Any]]] = {team: [] for team in self.teams}

    def write(self, round_index: int, models: Mapping[str, Any], state: Mapping[str, Any]) -> None:
        """Both models (with optimizers) and the run's ``state`` in ``checkpoint/round_XXX/``, the replay buffers
        in ``checkpoint/buffers/``; moving ``LATEST`` commits.

        The buffers are written incrementally: each checkpoint adds one file of the rows a team collected since the
        last one (``<team>_round_XXX.npz``), and the state lists the files that rebuild each buffer, in order (a
        buffer that has wrapped round is written whole). Files no state refers to are removed only after
        ``LATEST`` has moved, so a crash at any point leaves the previous round resumable.
        """
        folder = self.root / f"round_{round_index:03d}"
        buffers = self.root / BUFFER_FOLDER
        if folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True)
        for team in self.teams:
            model = models[team]
            atomic_write(folder / f"{team}.zip", lambda tmp, m=model: m.save(tmp, exclude=["replay_buffer"]))
            if getattr(model, "replay_buffer", None) is not None:  # an on-policy learner keeps no buffer
                self.buffer_files[team] = self._append_buffer_file(model.replay_buffer, team, round_index, buffers)
        record = {"round": round_index, **state,
                  "num_timesteps": {t: models[t].num_timesteps for t in self.teams}, "buffers": self.buffer_files}
        atomic_write(folder / "state.json", lambda tmp: Path(tmp).write_text(json.dumps(record)))
        atomic_write(self.root / "LATEST", lambda tmp: Path(tmp).write_text(folder.name))
        for old in self.root.glob("round_*"):
            if old.name != folder.name:
                shutil.rmtree(old, ignore_errors=True)
        kept = {entry["file"] for files in self.buffer_files.values() for entry in files}
        for old in buffers.glob("*.npz"):
            if old.name not in kept:
                old.unlink(missing_ok=True)

    def _append_buffer_file(self, buffer, team: str, round_index: int, folder: Path) -> list[dict[str, Any]]:
        """The files that rebuild ``team``'s replay buffer after writing the rows not yet on disk."""
        files = list(self.buffer_files[team])
        written = files[-1]["end"] if files else 0
        filled = filled_rows(buffer)
        if buffer.full or filled < written:  # wrapped round: older rows were overwritten in place
            files, written = [], 0
        if files and filled == written:
            return files
        name = f"{team}_round_{round_index:03d}.npz"
        end = save_replay_buffer(buffer, folder / name, start=written)
        return files + [{"file": name, "start": written, "end": end}]

    def restore(self, algo: type, envs: Mapping[str, Any], device: str) -> tuple[dict[str, Any], dict[str, Any]] | None:
        """``(models, state)`` of the last completed round, the models loaded for ``envs`` with their replay
        buffers; ``None`` when there is no checkpoint.

        :raises LeagueError: for a buffer file that does not hold the rows the checkpoint expects.
        """
        latest = self.root / "LATEST"
        if not latest.is_file():
            return None
        folder = self.root / latest.read_text().strip()
        state = json.loads((folder / "state.json").read_text())
        models = {}
        for team in self.teams:
            model = algo.load(folder / f"{team}.zip", env=envs[team], device=device)
            files = state["buffers"][team]
            expected = 0
            for entry in files:
                path = self.root / BUFFER_FOLDER / entry["file"]
                rows = load_replay_buffer(model.replay_buffer, path)
                if rows != (expected, entry["end"]):
                    raise LeagueError(f"checkpoint buffer file {str(path)!r} holds rows {rows[0]}-{rows[1]}, "
                                      f"the checkpoint expects {expected}-{entry['end']}")
                expected = entry["end"]
            self.buffer_files[team] = files
            models[team] = model
        return models, state


def read_progress(out: str | Path) -> int:
    """The rounds a run directory's checkpoint has completed (0 without one)."""
    root = Path(out) / "checkpoint"
    latest = root / "LATEST"
    if not latest.is_file():
        return 0
    return len(json.loads((root / latest.read_text().strip() / "state.json").read_text())["rows"])


def write_rounds_csv(path: Path, rows: list[dict[str, Any]], fields: Sequence[str] = ROUND_FIELDS) -> None:
    """Write ``rows`` with the columns ``fields`` (:attr:`LeagueConfig.round_fields`), floats as ``repr``."""
    def write(tmp: str) -> None:
        with open(tmp, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(fields))
            writer.writeheader()
            for row in rows:
                writer.writerow({k: (repr(row[k]) if isinstance(row[k], float) else row[k]) for k in fields})

    atomic_write(path, write)


def prepare_run_dir(config: LeagueConfig, out: Path, resume: bool) -> None:
    """Check ``out`` against the request before anything is written.

    :raises LeagueError: for a file where the folder should be, a run that would be overwritten, a resume whose
        config differs from the run's (naming the keys), or a non-empty folder that holds no run.
    """
    out = Path(out)
    config_path = out / "config.json"
    if out.exists() and not out.is_dir():
        raise LeagueError(f"--out {str(out)!r} exists and is not a directory")
    if config_path.is_file():
        try:
            stored = json.loads(config_path.read_text())
        except (OSError, ValueError) as exc:
            raise LeagueError(f"--out {str(out)!r} holds an unreadable config.json: {exc}") from exc
        if not resume:
            raise LeagueError(f"--out {str(out)!r} already holds a run ({stored.get('run_name', '?')}); "
                              "pass --resume to continue it or choose another --out")
        if isinstance(stored.get("preset_resolved"), dict):  # fields removed since: at their default, or refused
            try:
                stored["preset_resolved"] = without_removed_fields(stored["preset_resolved"], "the run's preset")
            except ValueError as exc:
                raise LeagueError(f"--resume: {exc}") from exc
        identity = config.identity()
        mismatched = sorted(k for k, v in identity.items() if stored.get(k) != v)
        if mismatched:
            detail = ""
            for key in ("preset_resolved", "training_resolved"):
                if key in mismatched and isinstance(stored.get(key), dict):
                    fields = sorted(set(identity[key]) | set(stored[key]))
                    differ = [f for f in fields if stored[key].get(f) != identity[key].get(f)]
                    detail += f" ({key.split('_')[0]} fields: {', '.join(differ)})"
            raise LeagueError(f"--resume: the config differs from the run in {str(out)!r} in: "
                              f"{', '.join(mismatched)}{detail}")
    elif resume:
        raise LeagueError(f"--resume: no run to resume in {str(out)!r} (no config.json)")
    elif out.is_dir() and any(out.iterdir()):
        raise LeagueError(f"--out {str(out)!r} is not empty and holds no run; choose an empty or new directory")


def package_versions() -> dict[str, str]:
    """The versions of the packages a run's numbers depend on."""
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import supersuit

    return {"python": platform.python_version(), "numpy": np.__version__, "torch": th.__version__,
            "gymnasium": gymnasium.__version__, "pettingzoo": pettingzoo.__version__,
            "stable_baselines3": stable_baselines3.__version__, "supersuit": supersuit.__version__}


def machine_facts() -> dict[str, str]:
    """The CPU the run computes on: the last bits of a run depend on it (numpy's and torch's kernels dispatch
    by CPU). ``cpu`` is ``/proc/cpuinfo``'s model name where there is one, else ``platform.processor()``;
    ``simd`` the highest of torch's CPU capability levels."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"machine": platform.machine(), "cpu": cpu, "simd": th.backends.cpu.get_cpu_capability()}


def code_version() -> dict[str, Any] | None:
    """``{"commit", "dirty"}`` of the git checkout this code runs from (dirty: tracked files changed since the
    commit); ``None`` when it is not a git work tree or git is missing."""
    root = Path(__file__).resolve().parent.parent

    def git(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30)

    try:
        commit = git("rev-parse", "HEAD")
        status = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    if commit.returncode or status.returncode:
        return None
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}
