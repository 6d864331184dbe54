"""``rfsea batch replay|report|identify BAG... -o DIR``: many bags in parallel, one summary.

Each bag's output goes to ``DIR/<bag name>/`` and is built in a hidden
temporary beside it (``DIR/.<name>.rfsea-partial-<pid>/``), moved into place
only when complete (the helpers of :mod:`rfsea_ros.bag.writer`), so an error
or Ctrl-C leaves complete outputs only:

- ``replay``: ``DIR/<name>/<name>_estimated/`` (the bag ``rfsea replay`` writes) and ``replay.txt``
  (its table);
- ``report``: ``DIR/<name>/`` holds what ``rfsea report`` writes (figures, ``summary.md``);
- ``identify``: ``DIR/<name>/params.yaml`` (+ ``params_<a>_frf.png``) and ``identify.txt``.

Each also holds ``result.json``: the figures the command computed (errors,
lags, identified parameters per axis), from which ``DIR/summary.csv`` and
``DIR/summary.md`` are written across the bags: nothing is computed twice,
and a bag whose output is already there is skipped (and still summed up).

The bags run in a process pool on this machine (``--workers``, default the
cores), or with ``--scheduler tcp://HOST:PORT`` on an existing Dask
distributed cluster (``pip install rfsea_ros[dask]``; the workers need
rfsea_ros without ROS, and the bags and DIR at the same paths).  A bag that
fails is reported with its one-line reason while the others finish; the exit
status is then 1.
"""

from __future__ import annotations

import argparse
import csv
import importlib
import io
import json
import math
import multiprocessing
import os
import shutil
import signal
import sys
import threading
import time
import uuid
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from rfsea_core.errors import InputError, RfseaError

from ..bag.writer import move_into_place, start_partial
from .progress import STOP, Progress

#: The commands a batch runs.
COMMANDS = ("replay", "report", "identify")
#: The file in each bag's output that holds its figures for the summary (written last).
RESULT = "result.json"
#: The summary's columns that every command has.
KEY_COLUMNS = ("bag", "axis", "status")


@dataclass(frozen=True)
class BagTask:
    """One bag to run: plain values only (it travels to a process or a Dask worker)."""

    command: str
    bag: str
    output_dir: str
    options: Mapping[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The bag's name, that of its output directory."""
        return Path(self.bag).name


@dataclass(frozen=True)
class BagResult:
    """What came of one bag: ``status`` done, skipped, failed or interrupted; its summary rows."""

    bag: str
    status: str
    reason: str = ""
    rows: tuple[dict[str, Any], ...] = ()


# -- one bag, in a worker ----------------------------------------------------------------------


def run_bag(task: BagTask) -> BagResult:
    """Run ``task.command`` on one bag into ``DIR/<name>/`` (whole or not at all); never raises.

    A user's error (a bad bag, a failed fit) and any other exception become a
    failed result with a one-line reason; an interrupt (STOP set) an
    interrupted one.  Runs in a pool process, a Dask worker, or in-process.
    """
    from .progress import progress_bar

    final = Path(task.output_dir) / task.name
    partial = final.parent / f".{task.name}.rfsea-partial-{os.getpid()}-{threading.get_ident()}"
    staged = partial / task.name
    try:
        start_partial(partial, final)
        rows = _RUNNERS[task.command](Path(task.bag), staged, task.options, progress_bar(True))
        (staged / RESULT).write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
        move_into_place(staged, final)
        return BagResult(task.bag, "done", rows=tuple(rows))
    except KeyboardInterrupt:
        return BagResult(task.bag, "interrupted", "interrupted; nothing of it was written")
    except RfseaError as err:
        return BagResult(task.bag, "failed", one_line(str(err)))
    except OSError as err:
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        return BagResult(task.bag, "failed", one_line(f"{where}{err.strerror or err}"))
    except Exception as err:  # a bug: still one line, with its type, and the others go on
        return BagResult(task.bag, "failed", one_line(f"{type(err).__name__}: {err}"))
    finally:
        shutil.rmtree(partial, ignore_errors=True)


def one_line(text: str) -> str:
    """``text`` on one line (a reason in the summary)."""
    return " ".join(text.split())


def _replay_bag(
    bag: Path, out: Path, options: Mapping[str, Any], progress: Any
) -> list[dict[str, Any]]:
    from ..bag.replayer import replay

    out.mkdir()
    report = replay(
        bag,
        out / f"{bag.name}_estimated",
        observer=options.get("observer", "kalman"),
        params_file=options.get("params"),
        settings=options.get("settings") or {},
        progress=progress,
    )
    (out / "replay.txt").write_text(report.table() + "\n", encoding="utf-8")
    rows = []
    for axis, est in report.axes.items():
        row: dict[str, Any] = {
            "samples": est.samples,
            "rejected": sum(est.rejected.values()),
            "no_output": est.samples - est.written,
            "dt_ms": round(est.dt * 1e3, 6),
            "observer": report.observer,
        }
        errors = report.errors_against.get(axis, {})
        reference = "load cell" if "load cell" in errors else next(iter(sorted(errors)), "")
        row["reference"] = reference
        spring, estimate, count = errors.get(reference, (math.nan, math.nan, 0))
        row.update(spring_rms_n=spring, estimate_rms_n=estimate, error_samples=count)
        rows.append({"axis": axis, **row})
    return rows


def _report_bag(
    bag: Path, out: Path, options: Mapping[str, Any], progress: Any
) -> list[dict[str, Any]]:
    from .report import report

    result = report(bag, out, params_file=options.get("params"), progress=progress)
    rows = []
    for axis, axis_report in result.axes.items():
        row: dict[str, Any] = {"axis": axis, "reference": axis_report.reference_name or ""}
        lags = axis_report.lags()
        dt = axis_report.dt or math.nan
        for kind in ("spring", "estimate", "smoothed"):
            errors = result.error(axis, kind)
            present = kind in axis_report.present
            row[f"{kind}_rms_n"] = errors.rms if present else math.nan
            row[f"{kind}_peak_n"] = errors.peak if present else math.nan
            lag = lags.get(kind)
            row[f"{kind}_lag_ms"] = lag.lag_samples * dt * 1e3 if lag is not None else math.nan
        rows.append(row)
    return rows


def _identify_bag(
    bag: Path, out: Path, options: Mapping[str, Any], progress: Any
) -> list[dict[str, Any]]:
    from rfsea_core.identification import IDENTIFIED

    from .identify import identify_bag

    out.mkdir()
    lines: list[str] = []
    found = identify_bag(
        bag,
        out / "params.yaml",
        params_file=options.get("params"),
        plot=not options.get("no_plot", False),
        echo=lines.append,
    )
    (out / "identify.txt").write_text("\n".join(lines) + "\n", encoding="utf-8")
    rows = []
    for axis, result in found.items():
        row: dict[str, Any] = {"axis": axis}
        for name in IDENTIFIED:
            row[name] = getattr(result.result.params, name)
            row[f"{name}_std"] = result.result.std.get(name, math.nan)
        row["motor_angle_fit_pct"] = result.check.motor_angle_fit
        row["spring_deformation_fit_pct"] = result.check.spring_deformation_fit
        rows.append(row)
    return rows


_RUNNERS: dict[str, Callable[[Path, Path, Mapping[str, Any], Any], list[dict[str, Any]]]] = {
    "replay": _replay_bag,
    "report": _report_bag,
    "identify": _identify_bag,
}


# -- many bags ---------------------------------------------------------------------------------


def plan(command: str, bags: Sequence[Path], output_dir: Path, *, overwrite: bool) -> list[Any]:
    """Each bag as a :class:`BagTask` to run or a skipped :class:`BagResult` (output there).

    Refuses (InputError) what no bag can survive: a path that is no bag, two
    bags of one name (their outputs would collide), an output directory that
    is a bag or lies inside one.
    """
    from ..bag.writer import is_bag_directory

    seen: dict[str, Path] = {}
    for bag in bags:
        check_bag_argument(bag, f"batch {command}")
        if bag.name in seen:
            raise InputError(
                f"two bags named {bag.name} ({seen[bag.name]}, {bag}): their outputs would "
                "both be DIR/" + bag.name + "; give them distinct names"
            )
        seen[bag.name] = bag
        resolved = output_dir.expanduser().resolve()
        if resolved == bag.resolve() or bag.resolve() in resolved.parents:
            raise InputError(f"output {output_dir} is or lies inside the input bag {bag}")
    if output_dir.exists() and not output_dir.is_dir():
        raise InputError(f"output directory {output_dir} exists and is not a directory")
    if is_bag_directory(output_dir):
        raise InputError(f"output directory {output_dir} is a bag; choose a directory for outputs")
    planned: list[Any] = []
    for bag in bags:
        done = output_dir / bag.name / RESULT
        if done.is_file() and not overwrite:
            try:
                rows = json.loads(done.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                rows = None  # not ours or damaged: run it again
            if isinstance(rows, list):
                planned.append(BagResult(str(bag), "skipped", "already done", tuple(rows)))
                continue
        elif (output_dir / bag.name).exists() and not done.is_file():
            raise InputError(  # --overwrite replaces only a batch's own output
                f"{output_dir / bag.name} exists and is no output of 'rfsea batch'; "
                "move it away or choose another DIR"
            )
        planned.append(BagTask(command, str(bag), str(output_dir)))
    return planned


def check_bag_argument(path: Path, command: str) -> None:
    """Refuse (InputError) a path that is no bag in one line: a folder of bags says so.

    A rosbag2 bag is a directory with ``metadata.yaml``; a folder holding bags
    is what ``rfsea batch`` takes (``rfsea batch COMMAND FOLDER/*``).
    """
    if not path.exists():
        raise InputError(f"input bag not found: {path}")
    if not path.is_dir():
        raise InputError(
            f"cannot read bag {path}: it is not a bag (a rosbag2 bag is a directory with "
            "metadata.yaml)"
        )
    if (path / "metadata.yaml").is_file():
        return
    inside = sorted(p.name for p in path.iterdir() if (p / "metadata.yaml").is_file())
    if inside:
        verb = command.split()[-1]
        shown = ", ".join(inside[:3]) + (", ..." if len(inside) > 3 else "")
        raise InputError(
            f"cannot read bag {path}: it is a folder of {len(inside)} "
            f"bag{'s' if len(inside) > 1 else ''} ({shown}), not a bag; "
            f"'rfsea batch {verb} {path}/* -o DIR' runs {verb} on each"
        )
    raise InputError(f"cannot read bag {path}: it is not a bag, it has no metadata.yaml")


@dataclass
class BatchOutcome:
    """A batch's results in the bags' order, and whether it was interrupted."""

    results: list[BagResult]
    interrupted: bool = False


def run_batch(
    command: str,
    bags: Sequence[Path],
    output_dir: Path,
    *,
    options: Mapping[str, Any] | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    overwrite: bool = False,
    quiet: bool = True,
    echo: Callable[[str], None] | None = None,
) -> BatchOutcome:
    """Run ``command`` on every bag (skipping those done), then write the summary.

    ``workers`` processes on this machine (default the cores; 1 runs in this
    process), or the Dask cluster at ``scheduler``.  ``echo`` gets a line per
    bag that fails (on stderr in the command line).  Stops early, leaving
    complete outputs only, once :data:`~rfsea_ros.cli.progress.STOP` is set.
    """
    if command not in COMMANDS:
        raise InputError(f"unknown batch command {command!r}; choose one of {', '.join(COMMANDS)}")
    planned = plan(command, [Path(b).expanduser() for b in bags], output_dir, overwrite=overwrite)
    planned = [
        BagTask(p.command, p.bag, p.output_dir, dict(options or {}))
        if isinstance(p, BagTask)
        else p
        for p in planned
    ]
    try:
        output_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"cannot create output directory {output_dir}: {err.strerror}") from None
    tasks = [p for p in planned if isinstance(p, BagTask)]
    bar = Progress(f"batch {command}", max(len(planned), 1), quiet=quiet)
    finished: dict[str, BagResult] = {p.bag: p for p in planned if isinstance(p, BagResult)}
    say = echo or (lambda line: None)

    def done(result: BagResult) -> None:
        finished[result.bag] = result
        if result.status == "failed":
            if bar._drawn:
                sys.stderr.write("\r\033[K")
            say(f"{Path(result.bag).name}: failed: {result.reason}")
        bar.label = f"batch {command}: {len(finished)} of {len(planned)} bags"
        if not STOP.is_set():  # (update raises once it is: the loops stop on their own)
            bar.update(len(finished))

    interrupted = False
    try:
        if tasks:
            if scheduler is not None:
                interrupted = _on_dask(scheduler, tasks, done)
            elif (workers or _cores()) <= 1 or len(tasks) == 1:
                interrupted = _in_process(tasks, done)
            else:
                interrupted = _in_pool(min(workers or _cores(), len(tasks)), tasks, done)
    finally:
        bar.close()
    results = [finished.get(p.bag, BagResult(p.bag, "interrupted", "not run")) for p in planned]
    write_summary(command, results, output_dir)
    return BatchOutcome(results, interrupted or STOP.is_set())


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _in_process(tasks: Iterable[BagTask], done: Callable[[BagResult], None]) -> bool:
    for task in tasks:
        if STOP.is_set():
            return True
        done(run_bag(task))
    return STOP.is_set()


def _start_worker(stop: Any) -> None:
    """A pool process: Ctrl-C is the parent's to handle; it tells the workers through ``stop``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    STOP.clear()

    def watch() -> None:
        stop.wait()
        STOP.set()  # the running tool stops at its next progress update, its temporary goes

    threading.Thread(target=watch, daemon=True).start()


def _in_pool(workers: int, tasks: Sequence[BagTask], done: Callable[[BagResult], None]) -> bool:
    # fork: the workers start with the package imported (forkserver or spawn would import it
    # again in each, seconds on a busy machine); only while this process has no other thread
    methods = multiprocessing.get_all_start_methods()
    fork = "fork" in methods and threading.active_count() == 1
    context = multiprocessing.get_context("fork" if fork else "spawn")
    stop = context.Event()
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_start_worker, initargs=(stop,)
    ) as pool:
        pending: set[Future[BagResult]] = {pool.submit(run_bag, task) for task in tasks}
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for future in finished:
                if not future.cancelled():
                    done(future.result())
            if STOP.is_set() and not stop.is_set():
                stop.set()
                for future in pending:
                    future.cancel()
        return stop.is_set()


def _on_dask(scheduler: str, tasks: Sequence[BagTask], done: Callable[[BagResult], None]) -> bool:
    try:
        distributed: Any = importlib.import_module("distributed")  # untyped; optional
    except ImportError:
        raise InputError(
            "--scheduler needs Dask distributed: pip install 'rfsea_ros[dask]'"
        ) from None
    try:
        client = distributed.Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as err:
        raise InputError(f"cannot reach the Dask scheduler at {scheduler}: {one_line(str(err))}")
    try:
        run_id = uuid.uuid4().hex[:12]  # a key the cluster has not seen: never an old result
        keys = [f"rfsea-batch-{run_id}-{t.name}" for t in tasks]
        futures = client.map(run_bag, tasks, pure=False, key=keys)
        by_key = dict(zip(keys, tasks))
        pending = list(futures)
        while pending:
            finished = [future for future in pending if future.done()]
            for future, task in [(f, by_key[str(f.key)]) for f in finished]:
                if future.status == "finished":
                    done(future.result())
                else:  # lost on the cluster (a worker died, the task was cancelled there)
                    why = future.exception() if future.status == "error" else future.status
                    reason = one_line(f"on the cluster: {why}")
                    done(BagResult(task.bag, "failed", reason))
            handled = {id(future) for future in finished}  # (not done(): one may end meanwhile)
            pending = [future for future in pending if id(future) not in handled]
            if not finished:
                time.sleep(0.1)  # polled: a Ctrl-C is seen within that
            if STOP.is_set():
                client.cancel(list(pending))  # a bag running on a worker still ends whole
                return True
        return False
    finally:
        client.close()


# -- the summary -------------------------------------------------------------------------------


def summary_rows(results: Iterable[BagResult]) -> tuple[list[str], list[dict[str, Any]]]:
    """The summary's columns and rows: one per bag and axis (one per bag that failed)."""
    rows: list[dict[str, Any]] = []
    for result in results:
        name = Path(result.bag).name
        if result.rows:
            for row in result.rows:
                rows.append({"bag": name, "status": result.status, **row})
        else:
            rows.append({"bag": name, "axis": "", "status": result.status, "reason": result.reason})
    columns = list(KEY_COLUMNS)
    for row in rows:
        columns += [key for key in row if key not in columns]
    if "reason" in columns:
        columns.remove("reason")
        columns.append("reason")
    return columns, rows


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.6g}"
    return "" if value is None else str(value)


def write_summary(command: str, results: Sequence[BagResult], output_dir: Path) -> list[Path]:
    """``summary.csv`` and ``summary.md`` in ``output_dir``, each replaced whole."""
    columns, rows = summary_rows(results)
    text = io.StringIO()
    writer = csv.DictWriter(text, columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    counts = {s: sum(r.status == s for r in results) for s in ("done", "skipped", "failed")}
    lines = [
        f"# rfsea batch {command}: {len(results)} bags",
        "",
        f"{counts['done']} done, {counts['skipped']} skipped (done before), "
        f"{counts['failed']} failed"
        + (
            f", {len(results) - sum(counts.values())} not run (interrupted)"
            if sum(counts.values()) < len(results)
            else ""
        )
        + ". Per bag and axis; errors and peaks in N, lags in ms; each bag's own output is "
        "in its directory.",
        "",
        "| " + " | ".join(columns) + " |",
        "|" + "|".join("---" for _ in columns) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(_cell(row.get(k)).replace("|", "/") for k in columns) + " |")
    written = []
    for name, content in (
        ("summary.csv", text.getvalue()),
        ("summary.md", "\n".join(lines) + "\n"),
    ):
        path = output_dir / name
        temporary = output_dir / f".{name}.{os.getpid()}"
        temporary.write_text(content, encoding="utf-8")
        os.replace(temporary, path)
        written.append(path)
    return written


# -- the command line --------------------------------------------------------------------------


def add_batch_parser(sub: Any, formatter_class: type[argparse.HelpFormatter]) -> None:
    """``rfsea batch {replay,report,identify}`` in the ``rfsea`` parser's subcommands."""
    batch = sub.add_parser(
        "batch",
        help="run replay, report or identify on many bags in parallel, one summary",
        description="Run 'rfsea replay', 'rfsea report' or 'rfsea identify' on many bags at "
        "once: a process pool on this machine, or an existing Dask distributed cluster. Each "
        "bag's output goes to DIR/<bag name>/, whole or not at all; DIR/summary.csv and "
        "DIR/summary.md sum up every bag and axis (errors, lags, identified parameters). Bags "
        "already done are skipped; a bag that fails is reported with its reason while the "
        "others finish (exit status 1).",
    )
    verbs = batch.add_subparsers(dest="batch_command", metavar="COMMAND", required=True)
    texts = {
        "replay": "estimate the external force over each bag (DIR/<name>/<name>_estimated)",
        "report": "figures and summary.md of each (replayed) bag (DIR/<name>/)",
        "identify": "fit the axis parameters to each calibration bag (DIR/<name>/params.yaml)",
    }
    for verb, text in texts.items():
        p = verbs.add_parser(
            verb,
            help=text,
            description=f"rfsea batch {verb}: {text}.",
            formatter_class=formatter_class,
        )
        p.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="the bags (directories)")
        p.add_argument(
            "-o",
            "--output-dir",
            type=Path,
            required=True,
            metavar="DIR",
            help="where the outputs and the summary go (made if missing)",
        )
        p.add_argument(
            "--workers",
            type=int,
            metavar="N",
            help="processes on this machine (default: the cores; 1: one after the other)",
        )
        p.add_argument(
            "--scheduler",
            metavar="tcp://HOST:PORT",
            help="run on this Dask distributed scheduler instead (pip install 'rfsea_ros[dask]'; "
            "the workers need rfsea_ros, not ROS, and the bags and DIR at the same paths)",
        )
        p.add_argument(
            "--params",
            type=Path,
            metavar="FILE",
            help="ROS 2 parameter file with x:/y: axis blocks (default: Table 1 of the thesis)",
        )
        if verb == "replay":
            import rfsea_core

            p.add_argument(
                "--observer",
                choices=tuple(rfsea_core.OBSERVER_KINDS),
                default="kalman",
                help="estimator (default: kalman)",
            )
        if verb == "identify":
            p.add_argument("--no-plot", action="store_true", help="no figures")
        p.add_argument(
            "--overwrite", action="store_true", help="run bags already done again, replacing them"
        )
        p.add_argument("-q", "--quiet", action="store_true", help="no progress line")
        p.set_defaults(run=batch_main, polls_stop=True)


def batch_main(args: argparse.Namespace) -> int:
    """``rfsea batch``: run, print where the summary is and the bags that failed; status."""
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be 1 or more, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers is for this machine's pool; a Dask cluster has its own")
    if args.params is not None and not args.params.is_file():
        raise InputError(f"parameter file not found: {args.params}")
    options: dict[str, Any] = {"params": str(args.params) if args.params else None}
    if args.batch_command == "replay":
        options["observer"] = args.observer
    if args.batch_command == "identify":
        options["no_plot"] = args.no_plot
    started = time.monotonic()
    outcome = run_batch(
        args.batch_command,
        args.bags,
        args.output_dir,
        options=options,
        workers=args.workers,
        scheduler=args.scheduler,
        overwrite=args.overwrite,
        quiet=args.quiet,
        echo=lambda line: print(f"rfsea batch {args.batch_command}: {line}", file=sys.stderr),
    )
    counts = {s: sum(r.status == s for r in outcome.results) for s in ("done", "skipped")}
    failed = [r for r in outcome.results if r.status == "failed"]
    skipped = [Path(r.bag).name for r in outcome.results if r.status == "skipped"]
    if skipped and not args.quiet:
        print(f"skipped (done before; --overwrite runs them again): {', '.join(skipped)}")
    if outcome.interrupted:
        print(
            f"rfsea batch {args.batch_command}: interrupted; {counts['done'] + counts['skipped']} "
            f"bags complete in {args.output_dir} (in its summary), the others left nothing",
            file=sys.stderr,
        )
        return 130
    if not args.quiet:
        print(
            f"{counts['done']} done, {counts['skipped']} skipped, {len(failed)} failed in "
            f"{time.monotonic() - started:.1f} s: {args.output_dir / 'summary.md'}, "
            f"{args.output_dir / 'summary.csv'}"
        )
    return 1 if failed else 0
