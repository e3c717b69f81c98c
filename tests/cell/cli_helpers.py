"""Helpers of the command-line tests: run `cell` in-process and check its one-line errors."""

from __future__ import annotations

import pytest

from cell.cli import main


def run_cell(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """`cell ARGV` in this process: (exit code, stdout, stderr)."""
    code = main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_error_line(err: str, *names: str) -> None:
    """stderr is one `cell: error: ...` line naming each of `names`."""
    assert err.startswith("cell: error: "), err
    assert err.count("\n") == 1, err
    for name in names:
        assert name in err, err
