"""What a benchmark measured: the git commit, and the runtime files that differ from it (results JSON)."""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import Any

RUNTIME_PACKAGES = ("cell", "logs", "behaviors", "devices", "perception")


def source_state() -> dict[str, Any]:
    """The git commit measured, and the files of the runtime packages that differ from it."""
    root = Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=False)
        return done.stdout if done.returncode == 0 else ""

    changed = git("status", "--porcelain", "--", *RUNTIME_PACKAGES)
    return {"commit": git("rev-parse", "HEAD").strip(), "uncommitted": [line[3:] for line in changed.splitlines()]}
