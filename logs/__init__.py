"""microcell logs package: the MCAP event log of a run.

Writing: `logs.recorder.Recorder` (one per run, a context manager). Reading: `logs.reader.read_log` ->
`LogContents`. Analysis: `logs.replay` (`analyse`, `state_at_tick`, `format_summary`); salvage:
`logs.recover.recover`. Plots and the HTML report live in `logs.plots` and `logs.report`. Test helpers:
`logs.testing`. Nothing is imported here, so that reading a log does not pay for numpy and OpenCV.
"""
