"""Shared fixtures: synthetic runs written once per session as real MCAP bytes."""

from __future__ import annotations

import io

import pytest

from logs.testing import SyntheticRun, write_synthetic_run


def _run_bytes(**kwargs: object) -> tuple[bytes, SyntheticRun]:
    buf = io.BytesIO()
    run = write_synthetic_run(buf, **kwargs)  # type: ignore[arg-type]
    return buf.getvalue(), run


@pytest.fixture(scope="session")
def success_log() -> tuple[bytes, SyntheticRun]:
    """A finished synthetic run whose fine-centre match failed once and was retried."""
    return _run_bytes()


@pytest.fixture(scope="session")
def failed_log() -> tuple[bytes, SyntheticRun]:
    """A finished synthetic run that failed at FineCentre after its retries ran out."""
    return _run_bytes(final_failure=True)


@pytest.fixture(scope="session")
def crashed_log() -> tuple[bytes, SyntheticRun]:
    """A synthetic run that crashed after the coarse stage: no summary, no footer."""
    return _run_bytes(crash_after_stage="coarse")
