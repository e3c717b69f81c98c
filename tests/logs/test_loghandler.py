"""Python logging reaches the run's /log topic with the run's clock."""

from __future__ import annotations

import io
import logging

from logs.jsonenc import encode
from logs.loghandler import RecorderHandler, foxglove_level
from logs.reader import read_log
from logs.recorder import Recorder


def test_records_are_written_with_the_run_clock_and_level() -> None:
    buf = io.BytesIO()
    logger = logging.getLogger("microcell.test.handler")
    logger.propagate = False
    with Recorder(buf) as recorder:
        handler = RecorderHandler(recorder, clock_ns=lambda: 2_500_000_000)
        logger.addHandler(handler)
        try:
            logger.warning("light level dropped %d %%", 12)
            logger.debug("not at INFO level: dropped")
        finally:
            logger.removeHandler(handler)
    (payload,) = read_log(buf.getvalue()).payloads("/log")
    assert payload["message"] == "light level dropped 12 %"
    assert payload["level"] == 3
    assert payload["timestamp"] == {"sec": 2, "nsec": 500_000_000}
    assert payload["name"] == "microcell.test.handler"
    assert payload["file"].endswith("test_loghandler.py")


def test_the_recorders_own_warnings_land_in_the_log_once() -> None:
    class Odd:
        pass

    buf = io.BytesIO()
    package_logger = logging.getLogger("logs")
    with Recorder(buf) as recorder:
        handler = RecorderHandler(recorder, clock_ns=lambda: 1)
        package_logger.addHandler(handler)
        try:
            # the encoder warns through logging, from inside write(), about a type it does not know
            recorder.write("/device", {"tick": 1, "device": "W4", "command": "x", "args": {"o": Odd()}}, 1)
            encode({"o": Odd()})  # once per type
        finally:
            package_logger.removeHandler(handler)
    contents = read_log(buf.getvalue())
    assert len(contents.payloads("/device")) == 1
    (warning,) = contents.payloads("/log")
    assert "Odd values as their repr()" in warning["message"]


def test_levels_map_onto_foxglove() -> None:
    assert [foxglove_level(n) for n in (5, 10, 20, 30, 40, 50)] == [1, 1, 2, 3, 4, 5]
