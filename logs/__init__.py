"""microcell logs package: the MCAP event log of a run.

Writing: `Recorder` (one per run, a context manager). Reading: `read_log` -> `LogContents`.
Analysis: `analyse`, `state_at_tick`, `format_summary`; salvage: `recover`.
Plots and the HTML report live in `logs.plots` and `logs.report` (they import matplotlib, so
they are not imported here). Test helpers: `logs.testing`.
"""

from logs.loghandler import RecorderHandler
from logs.reader import LogAttachment, LogContents, LogError, LogMessage, read_log
from logs.recorder import Recorder
from logs.recover import RecoverReport, recover
from logs.replay import PAPER_STAGES_S, analyse, format_summary, state_at_tick
from logs.schemas import schema_for

__all__ = [
    "PAPER_STAGES_S",
    "LogAttachment",
    "LogContents",
    "LogError",
    "LogMessage",
    "Recorder",
    "RecorderHandler",
    "RecoverReport",
    "analyse",
    "format_summary",
    "read_log",
    "recover",
    "schema_for",
    "state_at_tick",
]
