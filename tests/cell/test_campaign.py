"""Campaigns: trial seeds, sweeps, the summary, both engines (local pool, Dask) and the CLI contract.

Real assemblies are few (two trials, run once for the module); the engine's error handling is tested with
fast fake trials.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cell.campaign import run_campaign
from cell.campaign_plan import CampaignError, TrialSpec, parse_sweep, plan_campaign, sweep_points, trial_seeds
from cell.campaign_stats import campaign_summary, summarise
from cell.cli import main
from cell.config import CellConfig, ConfigError

SUMMARY_KEYS = {"trials", "successes", "failures_by_reason", "truth_p95", "truth_max", "cycle_time_s_mean",
                "success_rate", "measured", "stages_s", "wall_time_per_trial_s", "points", "trial_seeds"}
ERRORS = ("center_um", "depth_um", "attitude_deg")


# --- seeds and sweeps --------------------------------------------------------------------------


def test_trial_seeds_are_deterministic_distinct_and_extend() -> None:
    seeds = trial_seeds(7, 50)
    assert seeds == trial_seeds(7, 50)
    assert len(set(seeds)) == 50
    assert all(0 <= s < 2**32 for s in seeds)
    assert trial_seeds(7, 5) == seeds[:5]  # a longer campaign extends a shorter one
    assert trial_seeds(8, 5) != seeds[:5]
    with pytest.raises(CampaignError):
        trial_seeds(-1, 3)


@pytest.mark.parametrize(
    ("text", "key", "values"),
    [
        ("control.centre.kp=0.04,0.05", "control.centre.kp", [0.04, 0.05]),
        ("run.profile=paper,optimised", "run.profile", ["paper", "optimised"]),
        ('run.calibration_file="a,b.json", "c.json"', "run.calibration_file", ["a,b.json", "c.json"]),
        ("sim.stains.count=[1, 2],[2, 3]", "sim.stains.count", [[1, 2], [2, 3]]),
        ("run.preview_every_n_frames=1,3", "run.preview_every_n_frames", [1, 3]),
        ("process.flag=true,false", "process.flag", [True, False]),
    ],
)
def test_sweep_values_are_toml_scalars(text: str, key: str, values: list[Any]) -> None:
    parsed_key, parsed = parse_sweep(text)
    assert parsed_key == key
    assert parsed == values
    assert [type(v) for v in parsed] == [type(v) for v in values]


@pytest.mark.parametrize("text", ["foo", "k=", "=1", "k=1,,2", "k=1.2.3", 'k="open'])
def test_malformed_sweeps_are_refused(text: str) -> None:
    with pytest.raises(CampaignError):
        parse_sweep(text)


def test_plan_runs_the_same_seeds_at_every_point_of_the_grid(tmp_path: Path) -> None:
    sweeps = [("control.centre.kp", [0.04, 0.05]), ("run.profile", ["paper", "optimised"])]
    specs = plan_campaign(CellConfig(), 3, 2, tmp_path, sweeps=sweeps)
    assert len(specs) == 8
    assert [s.overrides for s in specs if s.trial == 0] == sweep_points(sweeps)
    assert {s.point: s.config["control"]["centre"]["kp"] for s in specs} == {0: 0.04, 1: 0.04, 2: 0.05, 3: 0.05}
    assert {s.point: s.config["run"]["profile"] for s in specs}[1] == "optimised"
    for point in range(4):
        assert [s.seed for s in specs if s.point == point] == trial_seeds(3, 2)
    assert len({s.out for s in specs}) == 8
    assert all(Path(s.out).parent.name.startswith("point-") for s in specs)
    assert [Path(s.out).parent for s in plan_campaign(CellConfig(), 3, 2, tmp_path)] == [tmp_path, tmp_path]


def test_plan_refuses_bad_keys_values_and_counts(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="control.centre.kpp"):
        plan_campaign(CellConfig(), 1, 2, tmp_path, sweeps=[("control.centre.kpp", [1.0])])
    with pytest.raises(ConfigError, match="control.centre.kp"):
        plan_campaign(CellConfig(), 1, 2, tmp_path, sweeps=[("control.centre.kp", ["fast"])])
    with pytest.raises(CampaignError, match="more than once"):
        sweep_points([("run.tick_s", [0.1]), ("run.tick_s", [0.2])])
    with pytest.raises(CampaignError, match="trials"):
        plan_campaign(CellConfig(), 1, 0, tmp_path)


# --- the summary -------------------------------------------------------------------------------


def _result(trial: int, outcome: str = "success", reason: str = "", *, center: float = 1.0, depth: float = -0.5,
            attitude: float = 0.1, sim_s: float = 180.0, point: int = 0) -> dict[str, Any]:
    ok = outcome == "success"
    return {"point": point, "trial": trial, "seed": 100 + trial, "outcome": outcome, "reason": reason,
            "failed_leaf": None if ok else "MatchA", "log": f"/nowhere/t{trial}.mcap", "ticks": 10,
            "sim_time_s": sim_s, "wall_time_s": 2.0 + trial, "stages": {"coarse": 4.0 + trial, "fine_depth": 20.0},
            "measured": {"center_um": center / 2, "depth_um": depth / 2, "attitude_deg": attitude / 2} if ok else {},
            "truth": {"center_um": center, "depth_um": depth, "attitude_deg": attitude, "collisions": 0,
                      "released_uncured": False}}


def test_summary_of_known_trials() -> None:
    results = [_result(i, center=0.5 * (i + 1), depth=-0.5 * (i + 1), sim_s=170.0 + i) for i in range(8)]
    results += [_result(8, "aborted", "match_untrusted"), _result(9, "aborted", "match_untrusted"),
                _result(10, "error", "error:RuntimeError")]
    s = summarise(results, campaign_wall_s=30.0, workers=2)
    assert (s["trials"], s["successes"]) == (11, 8)
    assert s["success_rate"] == pytest.approx(8 / 11)
    assert s["failures_by_reason"] == {"match_untrusted": 2, "error:RuntimeError": 1}
    assert [f["trial"] for f in s["failures"]] == [8, 9, 10]
    centres = [0.5 * (i + 1) for i in range(8)]
    assert s["truth_p95"]["center_um"] == pytest.approx(float(np.percentile(centres, 95)))
    assert s["truth_max"]["depth_um"] == pytest.approx(4.0)  # absolute values
    assert s["truth"]["center_um"]["mean"] == pytest.approx(float(np.mean(centres)))
    assert s["within_paper_bounds"] == 4  # centre <= 3 um and depth <= 2 um
    assert s["cycle_time_s_mean"] == pytest.approx(173.5)
    assert s["stages_s"]["coarse"]["mean"] == pytest.approx(7.5)
    assert s["wall_time_per_trial_s"]["max"] == pytest.approx(12.0)  # over every trial
    assert s["trials_per_wall_minute"] == pytest.approx(22.0)
    empty = summarise([_result(0, "error", "error:X")])
    assert empty["truth_p95"] == {"center_um": None, "depth_um": None, "attitude_deg": None}
    assert empty["cycle_time_s_mean"] is None
    json.dumps(empty)


# --- the local engine with fake trials ---------------------------------------------------------


def fake_trial(spec: TrialSpec) -> dict[str, Any]:
    """A trial in no time; `raise` in its log name raises, `die` kills its worker process."""
    if "die" in spec.out:
        os._exit(3)
    if "raise" in spec.out:
        raise RuntimeError(f"trial {spec.trial} raised")
    return {**_result(spec.trial, point=spec.point), "seed": spec.seed, "log": spec.out}


def _fake_specs(names: list[str]) -> list[TrialSpec]:
    return [TrialSpec(0, i, 10 + i, {}, f"/nowhere/{name}.mcap") for i, name in enumerate(names)]


def test_a_raising_trial_and_a_dying_worker_are_errors_not_a_crash() -> None:
    specs = _fake_specs(["ok0", "raise1", "ok2", "die3", "ok4"])
    seen: list[int] = []
    run = run_campaign(specs, workers=2, trial_fn=fake_trial, on_result=lambda r: seen.append(r["trial"]))
    assert [r["trial"] for r in run.results] == list(range(5))
    assert sorted(seen) == list(range(5))
    outcomes = {r["trial"]: r["outcome"] for r in run.results}
    assert outcomes == {0: "success", 1: "error", 2: "success", 3: "error", 4: "success"}
    assert "trial 1 raised" in run.results[1]["error"]
    assert "died" in run.results[3]["error"]
    assert not run.interrupted


def test_workers_must_be_positive() -> None:
    with pytest.raises(CampaignError, match="workers"):
        run_campaign(_fake_specs(["ok"]), workers=0, trial_fn=fake_trial)


# --- real trials through the CLI ---------------------------------------------------------------


@pytest.fixture(scope="module")
def local_campaign(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("campaign")
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        code = main(["campaign", "--trials", "2", "--seed", "3", "--workers", "2", "--out", str(out), "--json"])
    assert code == 0
    return out, json.loads(stdout.getvalue())


def test_campaign_json_contract_and_files(local_campaign: tuple[Path, dict[str, Any]]) -> None:
    out, summary = local_campaign
    assert set(summary) >= SUMMARY_KEYS
    assert summary["trials"] == 2
    assert summary["successes"] == 2  # the default cell assembles these seeds
    assert summary["trial_seeds"] == trial_seeds(3, 2)
    for key in ("truth_p95", "truth_max"):
        assert set(summary[key]) == set(ERRORS)
        assert summary["truth_max"]["center_um"] < 3.0
    assert 0.0 < summary["cycle_time_s_mean"] < CellConfig().run.max_sim_time_s
    assert json.loads((out / "summary.json").read_text())["trials"] == 2
    assert "| success rate | 2/2 (100 %)" in (out / "summary.md").read_text()
    assert sorted(p.name for p in (out / "plots").iterdir()) == sorted(
        ["error_center_um.png", "error_depth_um.png", "error_attitude_deg.png", "failures_by_cause.png",
         "cycle_time.png"])
    assert all((out / "plots" / name).read_bytes()[:4] == b"\x89PNG" for name in os.listdir(out / "plots"))
    logs = sorted(out.glob("trial-*.mcap"))
    assert [p.name for p in logs] == [f"trial-{i:03d}-seed{s}.mcap" for i, s in enumerate(summary["trial_seeds"])]
    lines = [json.loads(line) for line in (out / "trials.jsonl").read_text().splitlines()]
    assert sorted(r["seed"] for r in lines) == sorted(summary["trial_seeds"])


def test_sweep_prints_a_table_per_point(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Trials that cannot start (no such calibration file) are errors, recorded in no time.
    sweep = 'run.calibration_file="/nonexistent/a.json","/nonexistent/b.json"'
    assert main(["campaign", "--trials", "2", "--seed", "1", "--workers", "1", "--out", str(tmp_path),
                 "--sweep", sweep]) == 0
    captured = capsys.readouterr()
    for text in ("Point 0: run.calibration_file=/nonexistent/a.json", "Point 1", "Sweep", "error:CalibrationError"):
        assert text in captured.out
    assert "4/4" in captured.err  # the progress bar
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [p["failures_by_reason"] for p in summary["points"]] == [{"error:CalibrationError": 2}] * 2
    assert summary["failures_by_reason"] == {"error:CalibrationError": 4}
    assert "/nonexistent/a.json" in summary["failures"][0]["error"]
    assert (tmp_path / "plots" / "failures_by_cause.png").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--trials", "0"], "--trials"),
        (["--workers", "0"], "--workers"),
        (["--sweep", "control.centre.kpp=0.1,0.2"], "control.centre.kpp"),
        (["--sweep", "control.centre.kp=fast"], "control.centre.kp"),
        (["--sweep", "control.centre.kp"], "key=v1,v2"),
        (["--profile", "fastest"], "run.profile"),
        (["--fault", "meteor"], "meteor"),
        (["--engine", "spark"], ""),
    ],
)
def test_bad_usage_exits_2(argv: list[str], message: str, tmp_path: Path,
                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "campaign"
    assert main(["campaign", "--trials", "1", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err
    assert not out.exists()  # refused before anything ran


def test_dask_engine_missing_is_a_clear_message(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if not installed
    assert main(["campaign", "--trials", "1", "--engine", "dask", "--out", str(tmp_path / "c")]) == 2
    assert "dask[distributed]" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="dask.distributed not installed")
def test_dask_runs_the_same_trials_as_the_local_pool(local_campaign: tuple[Path, dict[str, Any]],
                                                     tmp_path: Path) -> None:
    from distributed import LocalCluster

    out, local = local_campaign
    specs = plan_campaign(CellConfig(), 3, 2, tmp_path)[1:]  # the local campaign's second trial
    specs.append(TrialSpec(0, 2, 5, {"run": {"calibration_file": "/nonexistent/c.json"}}, str(tmp_path / "x.mcap")))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        run = run_campaign(specs, engine="dask", workers=2, scheduler=cluster.scheduler_address)
    assert [r["outcome"] for r in run.results] == ["success", "error"]
    assert "CalibrationError" in run.results[1]["error"]
    local_trials = {r["seed"]: r for r in map(json.loads, (out / "trials.jsonl").read_text().splitlines())}
    for result in run.results[:1]:
        same = local_trials[result["seed"]]
        assert (result["ticks"], result["sim_time_s"], result["truth"]) == (same["ticks"], same["sim_time_s"],
                                                                         same["truth"])
        assert Path(result["log"]).exists()
    summary = campaign_summary(run, seed=3, out=tmp_path)
    assert summary["engine"] == "dask"
    assert summary["failures_by_reason"] == {"error:CalibrationError": 1}
