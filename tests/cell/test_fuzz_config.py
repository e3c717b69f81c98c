"""Fuzzed configs: `load_config` returns a CellConfig or raises ConfigError, `cell tree --config F` exits 0 or 2
with one clear line and never a traceback. A few hundred cases here; `benchmarks/fuzz.py config` runs 10,000+.

Each bug the fuzzer found has a test of its own below: a regression test once fixed, a strict xfail while open.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from benchmarks.fuzz import Case, ConfigLimits, config_case, execute, toml_documents
from cell.config import ConfigError, load_config

LIMITS = ConfigLimits()  # every family at full strength: deep nesting, 6,000-digit integers, long strings
CASES = 250


def _problems(case: Case, folder: Path) -> list[tuple[str, str]]:
    verdict, _ = execute(case, folder)
    return verdict.problems


def test_seeded_config_fuzz_ends_in_a_config_or_a_clean_error(tmp_path: Path) -> None:
    """Every family of the benchmark's generator (wrong types, NaN/inf, unknown keys, broken syntax,
    binary garbage, mutations of a valid config...), through load_config and `cell tree --config`."""
    kinds: dict[str, int] = {}
    bugs = []
    for index in range(CASES):
        case = config_case(seed=11, index=index, limits=LIMITS)
        verdict, _ = execute(case, tmp_path)
        kinds[verdict.kind] = kinds.get(verdict.kind, 0) + 1
        bugs.extend((index, case.family, signature, detail) for signature, detail in verdict.problems)
    assert not bugs, bugs[:5]
    # the generator reaches both sides: configs accepted and configs refused
    assert kinds.get("ok", 0) >= 10, kinds
    assert kinds.get("error", 0) >= 100, kinds


@settings(max_examples=120, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=toml_documents())
def test_hypothesis_documents_end_in_a_config_or_a_clean_error(tmp_path: Path, text: str) -> None:
    case = Case("config", 0, "hypothesis", text.encode("utf-8", "surrogatepass"))
    assert _problems(case, tmp_path) == []


@pytest.mark.parametrize("path_kind", ["missing", "directory", "long_name"])
def test_unusable_paths_are_clean_errors(tmp_path: Path, path_kind: str) -> None:
    verdict, _ = execute(Case("config", 0, "path", None, path_kind), tmp_path)
    assert verdict.kind == "error"
    assert verdict.problems == []


# --- the bugs the fuzzer found ------------------------------------------------------------------------
# Fixed in 5d79f4d (config errors), by the driver seam and then the loader (a bad [run] fault), and by the
# bounds of camera shapes: regression tests now (more in tests/cell/test_bad_input_config.py).


def _config_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "cell.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_an_integer_of_5000_digits_is_a_config_error(tmp_path: Path) -> None:
    path = _config_file(tmp_path, "[process]\nservo_retries = " + "9" * 5000 + "\n")
    with pytest.raises(ConfigError, match="TOML"):
        load_config(path)


def test_deeply_nested_arrays_are_a_config_error(tmp_path: Path) -> None:
    path = _config_file(tmp_path, "[process]\ncure_time_s = " + "[" * 1000 + "]" * 1000 + "\n")
    with pytest.raises(ConfigError, match="nested"):
        load_config(path)


def test_the_error_for_a_key_with_control_characters_is_one_line(tmp_path: Path) -> None:
    path = _config_file(tmp_path, '[process]\n"bad\\nkey\\u001b[2J" = 1\n')
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert "\n" not in str(caught.value)
    assert "\x1b" not in str(caught.value)


@pytest.mark.parametrize("value", ['"' + "a" * 10_000 + '"', "[" + "1, " * 10_000 + "]"])
def test_the_error_for_a_long_bad_value_stays_short(tmp_path: Path, value: str) -> None:
    path = _config_file(tmp_path, f"[process]\ncure_time_s = {value}\n")
    with pytest.raises(ConfigError, match="cure_time_s") as caught:
        load_config(path)
    assert len(str(caught.value)) < 500


def test_cell_run_with_a_bad_fault_in_the_config_exits_2_and_leaves_no_log(tmp_path: Path) -> None:
    path = _config_file(tmp_path, '[run]\nmax_sim_time_s = 1.0\nfaults = ["nonsense"]\n')
    verdict, _ = execute(Case("run", 0, "run_faults", path.read_bytes()), tmp_path)
    assert verdict.problems == []
    assert verdict.kind == "error"
    assert not (tmp_path / "run.mcap").exists()


# Was a strict xfail: camera shapes had no upper bound and `cell run` ended in numpy's ValueError or
# MemoryError traceback (devices/sim/render.py illumination_field); each dimension is 16..8192 px now.
@pytest.mark.parametrize("shape", ["[1000000000000000000000, 20]", "[100000, 100000]"])
def test_an_absurd_camera_shape_is_refused_by_the_loader(tmp_path: Path, shape: str) -> None:
    path = _config_file(tmp_path, f"[run]\nmax_sim_time_s = 1.0\n[sim.c1]\nshape = {shape}\n")
    with pytest.raises(ConfigError, match="shape"):
        load_config(path)
