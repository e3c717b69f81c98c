"""`cell`: the command line (SPEC.md section 5). The CLI alone talks to the terminal.

Exit codes: 0 success, 1 an assembly that failed or was aborted safely, 2 bad usage or bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from cell.errors import ConfigError

if TYPE_CHECKING:
    from logs.reader import LogContents

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def load_config(path: str | None) -> Any:
    """cell.config.load_config, imported on first use: `cell replay` must not pay for the simulator."""
    from cell.config import load_config as load

    return load(path)


class UsageError(Exception):
    """Bad input from the user: printed as one clear line, exit code 2."""


def _print_json(obj: Any) -> None:
    """One strict JSON object on stdout: NaN and +-inf (JSON has no literal for them) are printed as null."""
    try:
        text = json.dumps(obj, indent=2, default=str, allow_nan=False)
    except ValueError:
        text = json.dumps(_finite(obj), indent=2, default=str, allow_nan=False)
    sys.stdout.write(text + "\n")


def _finite(obj: Any) -> Any:
    """A copy of `obj` with every non-finite float replaced by None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {key: _finite(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(value) for value in obj]
    return obj


MAX_SEED = 2**32 - 1  # numpy's SeedSequence of one 32-bit word; a negative seed is refused by numpy
MAX_RUN_TIME_S = 7200.0  # as cell.config's: the longest run time limit (an assembly takes about 300 s)
MAX_TRIALS, MAX_WORKERS, MAX_BUDGET_TRIALS = 100_000, 256, 10_000
MAX_TICK = 10**40 - 1  # --at-tick names a tick of a log, whatever the log holds (a foreign log's numbers
# too: Python's ints do not overflow); only its 40 digits are bounded


def _shown_arg(text: str) -> str:
    """An argument for a one-line message: repr (control characters escaped), cut to 40 characters."""
    return repr(text if len(text) <= 40 else text[:40] + "...")


def _bounded_int(text: str, lo: int, hi: int) -> int:
    try:
        value = int(text) if len(text) <= 40 else None  # int() of a 5000-digit string is a ValueError anyway
    except ValueError:
        value = None
    if value is None or not lo <= value <= hi:
        raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {_shown_arg(text)}")
    return value


def _seed(text: str) -> int:
    """A trial, campaign or calibration seed: an integer in [0, 2**32 - 1] (numpy seeds)."""
    return _bounded_int(text, 0, MAX_SEED)


def _trials(text: str) -> int:
    """`--trials`: 1 to 100,000 trials per sweep point."""
    return _bounded_int(text, 1, MAX_TRIALS)


def _workers(text: str) -> int:
    """`--workers`: 1 to 256 worker processes."""
    return _bounded_int(text, 1, MAX_WORKERS)


MAX_SEVERITY = 5.0  # as devices.sim.error_budget's: five times the paper's error budget


def _severity(text: str) -> float:
    """`--severity K`: every error source of the paper world times K, a finite number in [0, 5]."""
    try:
        value = float(text) if len(text) <= 40 else math.nan
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= MAX_SEVERITY):
        raise argparse.ArgumentTypeError(f"expected a severity in [0, {MAX_SEVERITY:g}], got {_shown_arg(text)}")
    return value


def _budget_trials(text: str) -> int:
    """`cell budget --trials`: 1 to 10,000 trials per row (the budget runs 9 rows and the sensors)."""
    return _bounded_int(text, 1, MAX_BUDGET_TRIALS)


def _with_run_options(config: Any, profile: str | None, severity: float | None) -> Any:
    """`config` with `--profile` and `--severity` applied (the logged config holds them, so replay and rerun
    see what ran)."""
    from cell.config import with_overrides

    overrides: dict[str, Any] = {}
    if profile:
        overrides["run.profile"] = profile
    if severity is not None:
        overrides["sim.severity"] = severity
    return with_overrides(config, overrides) if overrides else config


def _tick(text: str) -> int:
    """`--at-tick`: a tick number, >= 0."""
    return _bounded_int(text, 0, MAX_TICK)


def _time_s(text: str) -> float:
    """`--at-time`: a finite sim time in s, >= 0."""
    try:
        value = float(text) if len(text) <= 40 else math.nan
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"expected a finite time in s, >= 0, got {_shown_arg(text)}")
    return value


def _pause_spec(text: str) -> tuple[float, float]:
    """`T:D`: pause at the first safe point after sim time T s, for D s; both finite, in [0, 7200] s."""
    at, sep, hold = text.partition(":")
    try:
        value = (float(at), float(hold)) if len(text) <= 80 else (math.nan, math.nan)
    except ValueError:
        value = (math.nan, math.nan)
    if not sep or not all(math.isfinite(v) and 0.0 <= v <= MAX_RUN_TIME_S for v in value):
        raise argparse.ArgumentTypeError(
            f"expected T:D (seconds, both finite, in [0, {MAX_RUN_TIME_S:g}]), got {_shown_arg(text)}")
    return value


def _cmd_run(args: argparse.Namespace) -> int:
    from cell.runner import Run
    from devices.sim.faults import parse_fault
    from perception.calibration import CalibrationError

    config = _with_run_options(load_config(args.config), args.profile, args.severity)
    try:
        faults = [spec for spec in args.fault if parse_fault(spec)]
    except ValueError as error:
        raise UsageError(str(error)) from None
    out = Path(args.out) if args.out is not None else Path("runs") / f"run-seed{args.seed}.mcap"
    _check_output(str(out), "--out" if args.out is not None else "the log", inputs=[args.config])
    text = Path(args.config).read_text(encoding="utf-8") if args.config else ""
    try:
        run = Run(config, args.seed, out, faults=faults, realtime=args.realtime, config_text=text,
                  pauses=args.pause_at)
    except CalibrationError as error:
        raise UsageError(str(error)) from None
    # Ctrl-C, SIGTERM and SIGHUP are an operator abort: Run.execute() answers them with the safe stop.
    result = run.execute()
    if args.json:
        _print_json(result.to_json())
    else:
        from cell.report import print_run

        print_run(result)
    return EXIT_OK if result.outcome == "success" else EXIT_FAILED


def _shown_path(path: Path) -> str:
    """A path for a one-line message: control characters escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(path))


def _cmd_replay(args: argparse.Namespace) -> int:
    from logs.replay import analyse, format_summary, state_at_tick

    contents = _read(args.file)
    # the outputs are checked before the analysis, which can take a while on a long log
    plots = _check_output(args.plots, "--plots", folder=True, inputs=[args.file]) if args.plots is not None else None
    report = _check_output(args.report, "--report", inputs=[args.file]) if args.report is not None else None
    analysis = analyse(contents)
    at_tick = args.at_tick
    if args.at_time is not None:
        # the last tick at or before that sim time
        at_tick = 0
        for payload in contents.payloads("/tree/tick"):  # read_log kept only ticks with these fields
            if payload["sim_time_ns"] > args.at_time * 1e9:
                break
            at_tick = int(payload["tick"])
    if at_tick is not None:
        analysis["at_tick"] = state_at_tick(contents, at_tick)
    if plots is not None:
        from logs.plots import write_plots

        analysis["plots"] = [str(p) for p in write_plots(contents, plots)]
    if report is not None:
        from logs.report import write_report

        analysis["report"] = str(write_report(contents, report))
    if args.json:
        _print_json(analysis)
    else:
        sys.stdout.write(_terminal_safe(format_summary(analysis)) + "\n")
        if at_tick is not None:
            sys.stdout.write(_terminal_safe(str(analysis["at_tick"].get("text", ""))) + "\n")
    return EXIT_OK


# Control characters (C0 but newline and tab, DEL, C1): a log's strings reach the terminal through the
# plain summary, and an escape sequence in a leaf name or reason must not drive the terminal.
_CONTROL = {c: f"\\x{c:02x}" for c in (*range(0x00, 0x09), *range(0x0B, 0x20), *range(0x7F, 0xA0))}


def _terminal_safe(text: str) -> str:
    """`text` with its control characters (but newlines and tabs) shown escaped, e.g. ESC as \\x1b."""
    return text.translate(_CONTROL)


def _read(path: str) -> LogContents:
    from logs.reader import LogError, read_log

    try:
        return read_log(path)
    except LogError as error:
        raise UsageError(str(error)) from None


def _check_output(path: str, what: str, *, folder: bool = False, inputs: Sequence[str | None] = ()) -> Path:
    """`path`, the output of option `what`, checked before any work (UsageError naming it otherwise): not
    empty, none of `inputs` (by any path, a symlink or a hard link too), and a file (with `folder`, a
    folder) that can be written there. Nothing is left behind: the folders made to try are removed."""
    import errno
    import tempfile

    from logs.recover import same_file

    kind = "folder" if folder else "file"
    if not path:
        raise UsageError(f"{what}: the path is empty; expected the {kind} to write")
    out = Path(path)
    shown = _shown_path(out)
    for source in inputs:
        if source and same_file(source, out):
            raise UsageError(f"{what} {shown}: is the input file {_shown_path(Path(source))}; writing there "
                             f"would destroy it (choose another path)")
    created: list[Path] = []
    try:
        if folder and out.exists() and not out.is_dir():
            raise UsageError(f"{what} {shown}: is a file, not a directory; expected a folder to write into")
        if not folder and out.is_dir():
            raise UsageError(f"{what} {shown}: is a directory; expected the path of the file to write")
        existing = out.parent
        while not existing.exists() and existing != existing.parent:
            existing = existing.parent
        if existing.exists() and not existing.is_dir():
            raise UsageError(f"{what} {shown}: {_shown_path(existing)} is not a directory")
        for item in reversed([*([out] if folder else []), out.parent, *out.parent.parents]):
            if not item.exists():
                item.mkdir()
                created.append(item)
        if folder:
            with tempfile.TemporaryFile(dir=out):
                pass
        elif out.exists():  # writable (not a FIFO nobody reads), and left as it is
            os.close(os.open(out, os.O_WRONLY | os.O_APPEND | os.O_NONBLOCK))
        else:
            with open(out, "xb"):
                pass
            out.unlink()
    except (OSError, ValueError) as error:  # ValueError: a NUL in the path
        why = error.strerror if isinstance(error, OSError) and error.strerror else str(error)
        if isinstance(error, OSError) and error.errno == errno.ENXIO:
            why = "a FIFO that nobody reads"
        raise UsageError(f"{what} {shown}: cannot write the {kind} there: {why}") from None
    finally:
        for item in reversed(created):
            with contextlib.suppress(OSError):
                item.rmdir()
    return out


def _cmd_reperceive(args: argparse.Namespace) -> int:
    from cell.reperceive import LogMetadataError, reperceive, summarise

    contents = _read(args.file)
    config = load_config(args.config) if args.config else None
    try:
        decisions = reperceive(contents, config)
    except LogMetadataError as error:  # raised before any frame is judged
        raise UsageError(str(error)) from None
    summary = summarise(decisions)
    if args.json:
        _print_json(summary)
        return EXIT_OK
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    def cell(value: str) -> Text:  # Text, not markup: a "[" in a path or a log's string is shown as it is
        return Text(_terminal_safe(value))

    table = Table("tick", "leaf", "camera", "logged", "now", "shift px",
                  title=cell(f"Re-perceived {_shown_path(Path(args.file))}"))
    for d in decisions:
        style = "bold red" if d.differs else ""
        table.add_row(str(d.tick), cell(d.leaf), cell(d.camera), cell(d.was_reason or ("ok" if d.was_ok else "-")),
                      cell(d.now_reason or "ok"), f"{d.shift_px:.3f}" if d.shift_px is not None else "", style=style)
    console = Console()
    console.print(table)
    console.print(f"{summary['frames']} decision frames, {summary['differing']} decisions would now differ")
    return EXIT_OK


def _cmd_rerun(args: argparse.Namespace) -> int:
    import tempfile

    from cell.reperceive import LogMetadataError
    from cell.rerun import rerun

    contents = _read(args.file)
    # --out must not be the log read (nor the config): the re-simulation would overwrite it
    kept = _check_output(args.out, "--out", inputs=[args.file, args.config]) if args.out is not None else None
    config = load_config(args.config) if args.config else None
    with tempfile.TemporaryDirectory() as folder:
        out = kept or Path(folder) / "rerun.mcap"
        try:
            report = rerun(contents, out, config)
        except LogMetadataError as error:  # raised before anything runs
            raise UsageError(str(error)) from None
    if args.json:
        _print_json(report.to_json())
    elif report.identical:
        sys.stdout.write(f"identical: {report.logged_ticks} ticks re-simulated, outcome {report.result.outcome}\n")
    else:
        sys.stdout.write(_terminal_safe(
            f"diverges at tick {report.first_difference_tick} "
            f"(logged {report.logged_ticks} ticks, rerun {report.rerun_ticks});\n"
            f"  logged: {report.to_json()['logged_at_difference']}\n"
            f"  rerun:  {report.to_json()['rerun_at_difference']}\n"
            f"new outcome: {report.result.outcome} {report.result.failed_leaf or ''} "
            f"{report.result.reason}") + "\n")
    return EXIT_OK if report.identical else EXIT_FAILED


def _cmd_tree(args: argparse.Namespace) -> int:
    from behaviors.context import Preparation
    from cell.calibration_store import default_calibration
    from cell.tree import assembly_tree, render_dot, render_text

    config = load_config(args.config)
    prep = Preparation((3.0, 2.0), 1.53, (0.0, 0.0), 0.0)
    root = assembly_tree(prep, config.process, config.control, default_calibration())
    sys.stdout.write((render_dot(root) if args.format == "dot" else render_text(root)) + "\n")
    return EXIT_OK


def _cmd_logs_recover(args: argparse.Namespace) -> int:
    from logs.reader import LogError
    from logs.recover import recover

    out = _check_output(args.output, "-o", inputs=[args.input])  # never over the log it salvages
    try:
        report = recover(args.input, out)
    except LogError as error:
        raise UsageError(str(error)) from None
    except OSError as error:  # e.g. a full disk; what was at -o is left as it was
        why = error.strerror or str(error)
        raise UsageError(f"-o {_shown_path(out)}: cannot write the recovered log there: {why}") from None
    sys.stdout.write(f"recovered {report.messages} messages into {_shown_path(out)}\n")
    return EXIT_OK


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from cell.calibrate_sim import calibrate_simulated_cell

    config = load_config(args.config)
    out = _check_output(args.out, "--out", inputs=[args.config])  # before the calibration's seconds of work
    calibration = calibrate_simulated_cell(config, args.seed, progress=None if args.json else sys.stderr.write)
    out.parent.mkdir(parents=True, exist_ok=True)
    calibration.save(out)
    if args.json:
        _print_json({"file": str(out), **calibration.to_dict()})
    else:
        sys.stdout.write(f"calibration written to {out}\n{calibration.to_json()}\n")
    return EXIT_OK


def _cmd_campaign(args: argparse.Namespace) -> int:
    from cell.campaign import CampaignRun, run_campaign
    from cell.campaign_engines import import_distributed
    from cell.campaign_plan import CampaignError, parse_sweep, plan_campaign
    from cell.campaign_report import TrialLog, open_folder, plan_record, print_summary, progress_bar, write_outputs
    from cell.campaign_stats import campaign_summary
    from cell.campaign_stop import StopRequest, is_complete
    from devices.sim.faults import parse_fault

    # SIGINT, SIGTERM, SIGHUP from here on: no trial starts, those in flight end in their safe stop, then the
    # summary (interrupted) and exit 1
    stop = StopRequest()
    with stop.installed():
        try:
            if args.trials < 1:
                raise CampaignError(f"--trials must be at least 1, got {args.trials}")
            if args.workers is not None and args.workers < 1:
                raise CampaignError(f"--workers must be at least 1, got {args.workers}")
            faults = [spec for spec in args.fault if parse_fault(spec)]
            sweeps = [parse_sweep(text) for text in args.sweep]
            config = _with_run_options(load_config(args.config), args.profile, args.severity)
            out = Path(args.out) if args.out else Path("runs") / f"campaign-{args.seed}"
            specs = plan_campaign(config, args.seed, args.trials, out, sweeps=sweeps, faults=faults)
            if args.engine == "dask":
                import_distributed()
            record = plan_record(seed=args.seed, trials=args.trials, sweeps=sweeps, faults=faults,
                                 profile=config.run.profile, config=config.model_dump(mode="json"))
            folder = open_folder(out, record, specs, resume=args.resume, force=args.force)
        except ConfigError:
            raise
        except (CampaignError, ValueError) as error:  # a bad fault spec is a ValueError
            raise UsageError(str(error)) from None
        try:
            done = {(r["point"], r["trial"]) for r in folder.done}
            todo = [spec for spec in specs if (spec.point, spec.trial) not in done]
            trial_log = TrialLog(out / "trials.jsonl")
            try:
                if not todo:
                    run = CampaignRun([], [], args.engine, args.workers or 1, 0.0)
                elif args.json:
                    run = run_campaign(todo, engine=args.engine, workers=args.workers, on_result=trial_log,
                                       scheduler=args.scheduler, stop=stop)
                else:
                    with progress_bar(len(specs), completed=len(done)) as advance:
                        def on_result(result: dict[str, Any]) -> None:
                            trial_log(result)
                            advance(result)

                        run = run_campaign(todo, engine=args.engine, workers=args.workers, on_result=on_result,
                                           scheduler=args.scheduler, stop=stop)
            finally:
                trial_log.close()
            run.results = sorted([*folder.done, *run.results], key=lambda r: (r["point"], r["trial"]))
            run.specs, run.resumed = list(specs), len(folder.done)
            # a signal after the last trial (while the summary is written) interrupts nothing
            run.interrupted = stop.requested and (len(run.results) < len(specs)
                                                  or not all(is_complete(r) for r in run.results))
            run.stop_reason = stop.reason
            summary = campaign_summary(run, seed=args.seed, out=out, sweeps=sweeps, profile=config.run.profile)
            summary = {**summary, "world": config.sim.world, "severity": config.sim.severity}
            summary = write_outputs(summary, run.results, out)
            folder.close()
            if args.json:
                _print_json(summary)
            else:
                from rich.console import Console

                console = Console()
                print_summary(summary, console)
                console.print(f"written to {out}/summary.json, summary.md, trials.jsonl and plots/")
        finally:
            folder.close()
        if run.interrupted:
            sys.stderr.write(f"cell: campaign interrupted ({stop.reason}); the summary covers the trials that finished"
                             f" ({len(run.results)} of {len(specs)}); --resume runs the others\n")
            return EXIT_FAILED
        return EXIT_OK


def _cmd_budget(args: argparse.Namespace) -> int:
    import tempfile

    from cell.budget import budget_summary, plan_budget, run_budget
    from cell.campaign_plan import CampaignError
    from cell.campaign_stop import StopRequest
    from devices.drivers.compose import parse_devices_config

    # SIGINT, SIGTERM, SIGHUP from here on: no trial starts, those in flight end in their safe stop
    stop = StopRequest()
    with stop.installed():
        try:
            config = _with_run_options(load_config(args.config), args.profile, args.severity)
            driver = parse_devices_config(config.devices).driver
            if driver != "sim":
                raise UsageError(f"the budget runs on the simulated cell only; the config drives {driver!r}")
            out = None
            if args.out is not None:
                out = _check_output(args.out, "--out", folder=True, inputs=[args.config])
                if out.is_dir() and any(out.iterdir()):  # the logs of another budget, or anything else
                    raise UsageError(f"--out {_shown_path(out)}: is not empty; choose a new or empty folder")
                out.mkdir(parents=True, exist_ok=True)
        except (ConfigError, UsageError, CampaignError) as error:
            raise UsageError(f"budget: {error}") from None
        with tempfile.TemporaryDirectory(prefix="cell-budget-") as scratch:
            folder = out if out is not None else Path(scratch)
            specs = plan_budget(config, args.seed, args.trials, folder)
            if args.json:
                results, wall_s, interrupted = run_budget(specs, workers=args.workers, stop=stop)
            else:
                from cell.campaign_report import progress_bar

                with progress_bar(len(specs), label="budget") as advance:
                    results, wall_s, interrupted = run_budget(specs, workers=args.workers, on_result=advance,
                                                              stop=stop)
        summary = budget_summary(results, seed=args.seed, trials=args.trials, severity=config.sim.severity,
                                 wall_time_s=wall_s, interrupted=interrupted)
        if out is not None:
            summary["out"] = str(out)
            (out / "budget.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
        if args.json:
            _print_json(summary)
        else:
            from cell.budget_report import print_budget

            print_budget(summary)
        if interrupted:
            sys.stderr.write(f"cell: budget interrupted ({stop.reason}); the figures cover the trials that finished\n")
            return EXIT_FAILED
        return EXIT_OK


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one `cell: error:` line (naming the command) and exit 2, like every
    other bad input; `--help` still prints the usage."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.removeprefix("cell").strip()
        where = f"{command}: " if command else ""
        self.exit(EXIT_USAGE, f"cell: error: {where}{_one_line(message)} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="cell", description="microcell: micro-assembly cell controller")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress to stderr")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one assembly (simulated cell by default)")
    run.add_argument("--config", help="TOML config file")
    run.add_argument("--seed", type=_seed, default=1,
                     help="trial seed (initial poses, stains, noise), 0 to 2**32-1")
    run.add_argument("--out", help="MCAP log to write (default runs/run-seed<N>.mcap)")
    run.add_argument("--profile", choices=("optimised", "paper"),
                     help="the assembly sequence, instead of the config's [run] profile")
    run.add_argument("--fault", action="append", default=[], metavar="SPEC",
                     help="inject a fault: name[@time_s][:device], e.g. stain, ltmi-dropout@40")
    run.add_argument("--realtime", action="store_true", help="pace the run at wall-clock speed")
    run.add_argument("--pause-at", action="append", default=[], type=_pause_spec, metavar="T:D",
                     help="pause at the first safe point after sim time T s, for D s (each <= 7200; repeatable)")
    run.add_argument("--severity", type=_severity, metavar="K",
                     help="every error source of the paper world times K, 0 to 5 (default: [sim] severity)")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.set_defaults(func=_cmd_run)

    replay = sub.add_parser("replay", help="failure analysis of a log")
    replay.add_argument("file")
    replay.add_argument("--json", action="store_true")
    replay.add_argument("--at-tick", type=_tick, help="the tree and blackboard at this tick")
    replay.add_argument("--at-time", type=_time_s, metavar="T", help="the same at sim time T (s)")
    replay.add_argument("--plots", help="write PNG plots into this folder")
    replay.add_argument("--report", help="write a self-contained HTML report")
    replay.set_defaults(func=_cmd_replay)

    reperceive = sub.add_parser("reperceive", help="re-run perception on a log's frames with changed parameters")
    reperceive.add_argument("file")
    reperceive.add_argument("--config", help="TOML config with the changed parameters (default: the run's)")
    reperceive.add_argument("--json", action="store_true")
    reperceive.set_defaults(func=_cmd_reperceive)

    rerun = sub.add_parser("rerun", help="re-simulate a logged run and compare its tick trace")
    rerun.add_argument("file")
    rerun.add_argument("--config", help="TOML config to re-simulate with (default: the run's)")
    rerun.add_argument("--out", help="keep the re-simulated log here")
    rerun.add_argument("--json", action="store_true")
    rerun.set_defaults(func=_cmd_rerun)

    campaign = sub.add_parser("campaign", help="many trials: success rate, accuracy and cycle time")
    campaign.add_argument("--trials", type=_trials, default=60,
                          help="trials per sweep point, 1 to 100000 (default 60, as the paper)")
    campaign.add_argument("--seed", type=_seed, default=1,
                          help="campaign seed, 0 to 2**32-1; the trial seeds derive from it")
    campaign.add_argument("--workers", type=_workers, help="worker processes, 1 to 256 (default: min(cores, trials))")
    campaign.add_argument("--profile", help="run.profile of every trial (paper | optimised)")
    campaign.add_argument("--config", help="TOML config file")
    campaign.add_argument("--out", help="folder for the logs and the summary (default runs/campaign-<S>/)")
    campaign.add_argument("--fault", action="append", default=[], metavar="SPEC",
                          help="inject a fault in every trial (as cell run --fault)")
    campaign.add_argument("--sweep", action="append", default=[], metavar="KEY=V1,V2,...",
                          help="sweep a config value (dotted key, TOML values); several --sweep make a grid")
    campaign.add_argument("--engine", choices=("local", "dask"), default="local",
                          help="local process pool (default) or Dask (needs dask[distributed])")
    campaign.add_argument("--scheduler", metavar="ADDRESS",
                          help="with --engine dask: an existing scheduler (default: a local cluster)")
    campaign.add_argument("--severity", type=_severity, metavar="K",
                          help="every error source of the paper world times K, 0 to 5 (default: [sim] severity)")
    campaign.add_argument("--json", action="store_true", help="print the summary as one JSON object, no progress")
    campaign.add_argument("--resume", action="store_true",
                          help="continue the campaign in --out (same plan): run the trials not complete there")
    campaign.add_argument("--force", action="store_true",
                          help="delete the campaign outputs in --out first (refused if it holds other files)")
    campaign.set_defaults(func=_cmd_campaign)

    budget = sub.add_parser("budget", help="the error budget: each error source alone, all together, the sensors")
    budget.add_argument("--trials", type=_budget_trials, default=20, help="trials per row, 1 to 10000 (default 20)")
    budget.add_argument("--seed", type=_seed, default=2026,
                        help="budget seed, 0 to 2**32-1; the trial seeds derive from it (as a campaign's)")
    budget.add_argument("--workers", type=_workers, help="worker processes, 1 to 256 (default: the cores)")
    budget.add_argument("--config", help="TOML config file")
    budget.add_argument("--profile", choices=("optimised", "paper"), help="run.profile of every trial")
    budget.add_argument("--severity", type=_severity, metavar="K",
                        help="every error source times K, 0 to 5 (default: [sim] severity)")
    budget.add_argument("--out", help="an empty or new folder for the trials' logs and budget.json (default: no logs)")
    budget.add_argument("--json", action="store_true", help="print the budget as one JSON object, no progress")
    budget.set_defaults(func=_cmd_budget)

    tree = sub.add_parser("tree", help="print the assembly tree")
    tree.add_argument("--format", choices=("text", "dot"), default="text")
    tree.add_argument("--config")
    tree.set_defaults(func=_cmd_tree)

    calibrate = sub.add_parser("calibrate", help="calibrate the cell and write the calibration file")
    calibrate.add_argument("--config")
    calibrate.add_argument("--seed", type=_seed, default=0, help="seed of the calibration session, 0 to 2**32-1")
    calibrate.add_argument("--out", default="calibration.json")
    calibrate.add_argument("--json", action="store_true")
    calibrate.set_defaults(func=_cmd_calibrate)

    logs = sub.add_parser("logs", help="log utilities")
    logs_sub = logs.add_subparsers(dest="logs_command", required=True)
    recover = logs_sub.add_parser("recover", help="salvage a truncated log into a valid indexed file")
    recover.add_argument("input")
    recover.add_argument("-o", "--output", required=True)
    recover.set_defaults(func=_cmd_logs_recover)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    if argv is None:  # the program itself (not a caller's in-process call): keep a signal that comes early
        from cell.stop_signals import catch_early

        catch_early()
    for stream in (sys.stdout, sys.stderr):
        # A path or a log's string the terminal's encoding cannot show (PYTHONIOENCODING=ascii, a C locale)
        # is printed escaped (\xe9) instead of raising UnicodeEncodeError half-way through the output.
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None and getattr(stream, "errors", None) == "strict":
            with contextlib.suppress(Exception):
                reconfigure(errors="backslashreplace")
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return EXIT_USAGE if exit_.code not in (0, None) else EXIT_OK
    if argv is None and args.command not in ("run", "campaign", "budget"):  # nothing there to stop safely
        from cell.stop_signals import release_early

        release_early()
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        code: int = args.func(args)
        return code
    except (ConfigError, UsageError) as error:
        sys.stderr.write(f"cell: error: {_one_line(str(error))}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write("cell: interrupted\n")
        return EXIT_FAILED
    except BrokenPipeError:  # stdout's reader went away (`cell replay x | head`): nobody is left to tell
        with contextlib.suppress(OSError, ValueError):
            import os

            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return EXIT_FAILED
    except OSError as error:  # the machine's, not the input's: a full disk, a file removed meanwhile
        if args.verbose:
            import traceback

            traceback.print_exc()
        where = f"{_shown_path(Path(error.filename))}: " if isinstance(error.filename, str) else ""
        sys.stderr.write(f"cell: error: {where}{_one_line(error.strerror or str(error))}\n")
        return EXIT_FAILED
    except Exception as error:  # the last line of defence: a bug, told in one line (the traceback with -v)
        if args.verbose:
            import traceback

            traceback.print_exc()
        sys.stderr.write(f"cell: error: internal error: {type(error).__name__}: {_one_line(str(error))} "
                         f"(please report; details with -v)\n")
        return EXIT_FAILED


def _one_line(text: str) -> str:
    """`text` for a one-line message: newlines and control characters shown escaped."""
    return _terminal_safe(text.replace("\r", "\\r").replace("\n", "\\n").replace("\t", " "))


if __name__ == "__main__":
    raise SystemExit(main())
