"""The benchmark scripts run end to end (tiny settings; what they print is measured, never asserted)."""

from __future__ import annotations

import importlib.util
import pathlib

import pytest

BENCH_ENV = pathlib.Path(__file__).resolve().parent.parent / "benchmarks" / "bench_env.py"


def _load():
    spec = importlib.util.spec_from_file_location("bench_env", BENCH_ENV)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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
