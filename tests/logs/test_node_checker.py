"""The logs pass Foxglove's TypeScript reader and ajv (tools/mcap_check), when that is installed.

Needs node and `npm install` done in MCAP_CHECK_DIR (default /tmp/mcap_check, see
tools/mcap_check/README.md); skipped otherwise.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from logs.recorder import Recorder
from logs.testing import EXAMPLE_PAYLOADS, write_synthetic_run

CHECKER = Path(__file__).resolve().parents[2] / "tools" / "mcap_check" / "check.mjs"
MODULES = Path(os.environ.get("MCAP_CHECK_DIR", "/tmp/mcap_check")) / "node_modules"

pytestmark = pytest.mark.skipif(
    shutil.which("node") is None or not (MODULES / "@mcap" / "core").is_dir(),
    reason=f"node or the checker's npm packages (in {MODULES}) are not installed",
)


def _check(tmp_path: Path, log: Path) -> tuple[int, dict]:
    # ESM resolves packages next to the script: run a copy that sits beside the installed modules
    work = tmp_path / "checker"
    work.mkdir(exist_ok=True)
    shutil.copy(CHECKER, work / "check.mjs")
    if not (work / "node_modules").exists():
        (work / "node_modules").symlink_to(MODULES, target_is_directory=True)
    node = shutil.which("node")
    assert node is not None
    done = subprocess.run(
        [node, str(work / "check.mjs"), str(log)], capture_output=True, text=True, timeout=60
    )
    return done.returncode, json.loads(done.stdout)


def test_a_synthetic_run_is_indexed_and_valid(tmp_path: Path) -> None:
    path = tmp_path / "failed.mcap"
    write_synthetic_run(path, final_failure=True)
    returncode, summary = _check(tmp_path, path)
    assert summary["indexed"] is True
    assert summary["invalid"] == 0, summary["errors"]
    assert summary["messages"] == summary["statistics_message_count"]
    assert summary["per_topic"]["/camera/top/full"] == 3
    assert summary["metadata"] == 3
    assert returncode == 0


def test_every_example_payload_and_frames_pass(tmp_path: Path) -> None:
    path = tmp_path / "examples.mcap"
    with Recorder(path) as recorder:
        for i, (topic, payload) in enumerate(EXAMPLE_PAYLOADS.items()):
            recorder.write(topic, payload, i)
        recorder.write(
            "/controller", {**EXAMPLE_PAYLOADS["/controller"], "error": np.array([np.nan, 1.0])}, 50
        )
        recorder.frame("top", np.full((48, 64), 90, np.uint8), 60, full=True, reason="before_failure")
    returncode, summary = _check(tmp_path, path)
    assert summary["invalid"] == 0, summary["errors"]
    assert returncode == 0


def test_an_invalid_payload_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "bad.mcap"
    with Recorder(path) as recorder:
        recorder.write("/device", {**EXAMPLE_PAYLOADS["/device"], "tick": -1}, 0)
    returncode, summary = _check(tmp_path, path)
    assert summary["invalid"] == 1
    assert returncode == 1


def test_a_crashed_run_is_reported_unindexed(tmp_path: Path) -> None:
    path = tmp_path / "crashed.mcap"
    write_synthetic_run(path, crash_after_stage="coarse")
    returncode, summary = _check(tmp_path, path)
    assert summary["indexed"] is False
    assert summary["invalid"] == 0
    assert summary["messages"] > 0
    assert returncode == 1
