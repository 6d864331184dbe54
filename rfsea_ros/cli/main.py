"""``rfsea``: offline tools (no ROS graph needed).

    rfsea replay INPUT_BAG -o OUTPUT_BAG [--observer kalman] [--params FILE]
    rfsea simulate [SCENARIO ...] -o DIR       thesis Sec. 4.3 scenarios and more, as bags
    rfsea analyze -o DIR                       Bode plots (Figs. 6-8), pole-zero map (Fig. 9)
    rfsea identify BAG -o PARAMS.yaml          fit Table 1 to a calibration bag
    rfsea tune BAG [--params FILE]             the observer's force bandwidth from a load cell
    rfsea report BAG -o DIR                    figures and summary.md of a (replayed) bag
    rfsea batch replay|report|identify BAG... -o DIR   many bags in parallel, one summary
    rfsea demo -o DIR                          simulate, replay, print the comparison, plot

Errors a user can cause end with a one-line reason and exit status 1 (2 for
bad command-line syntax); no tracebacks.
"""

from __future__ import annotations

import argparse
import signal
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

import numpy as np

import rfsea_core
from rfsea_core.errors import InputError, RfseaError
from rfsea_core.evaluation import COMPARED, LABELS, SETTLE_S, compare, rms_table
from rfsea_core.scenarios import SCENARIOS, scenario

from ..contract import Topics
from ..ros.executable import HELP_WIDTH
from .batch import add_batch_parser, check_bag_argument
from .progress import STOP, progress_bar

REPLAY_OBSERVERS = tuple(rfsea_core.OBSERVER_KINDS)


def main(argv: Sequence[str] | None = None) -> int:
    """The ``rfsea`` command: run the chosen subcommand and return the exit status.

    Errors a user can cause print one line and give 1; SIGINT and SIGTERM give 130 and 143.
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return 2
    received: list[str] = []

    def interrupt(signum: int, frame: Any) -> None:
        # Commands that write bags poll the flag (Progress.update) and stop in ordinary code: an
        # exception raised here could land in a __del__ and be lost, or escape after main() has
        # returned.  The others (plots, tables) stop at once, as Python programs do.
        received.append(signal.Signals(signum).name)
        STOP.set()
        if not getattr(args, "polls_stop", False):
            raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return args.run(args)
    except RfseaError as err:
        print(f"rfsea {args.command}: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # a full disk, a file that vanished: the system's words, in one line
        where = f"{err.filename}: " if getattr(err, "filename", None) else ""
        print(f"rfsea {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        name = received[0] if received else "SIGINT"
        print(
            f"rfsea {args.command}: interrupted ({name}); nothing was written, "
            "an existing output is as it was",
            file=sys.stderr,
        )
        return 143 if name == "SIGTERM" else 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        STOP.clear()


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser, with the replay, simulate, analyze and demo subcommands."""
    parser = argparse.ArgumentParser(
        prog="rfsea",
        description="RFSEA external-force estimation, offline tools (no ROS graph needed).",
        epilog="'rfsea COMMAND --help' tells more about each command.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    paragraphs = argparse.RawDescriptionHelpFormatter

    p = sub.add_parser(
        "replay",
        help="estimate the external force over a bag, write a new bag",
        formatter_class=paragraphs,
        description=_wrapped(
            "Read NS/<a>/joint_states of each axis in INPUT_BAG (mcap or sqlite3), estimate "
            "the external force and write OUTPUT_BAG: every input message plus "
            "NS/<a>/external_force, NS/<a>/spring_force and NS/external_force, one message "
            "per joint state with its stamp (NS is /stage unless --namespace says otherwise).",
            "With a load cell or a simulated true force in the bag it prints the RMS errors "
            f"of the spring force and of the estimate after the first {SETTLE_S:g} s.",
            "The input is never changed; an existing OUTPUT_BAG is replaced only with "
            "--overwrite; an error or Ctrl-C leaves nothing behind.",
        ),
    )
    p.add_argument("input", type=Path, metavar="INPUT_BAG", help="the recorded bag (a directory)")
    p.add_argument(
        "-o", "--output", type=Path, required=True, metavar="OUTPUT_BAG", help="the bag to write"
    )
    p.add_argument(
        "--observer",
        choices=REPLAY_OBSERVERS,
        default="kalman",
        help="estimator (default: kalman); 'smoother' is offline-only and has no lag",
    )
    _add_params(p)
    _add_observer_settings(p)
    _add_storage(p)
    _add_topics(p, "of the bag's topics and of the outputs")
    _add_overwrite(p, "OUTPUT_BAG")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=_replay, polls_stop=True)

    p = sub.add_parser(
        "simulate",
        help="simulate scenarios and write them as bags",
        formatter_class=paragraphs,
        description=_wrapped(
            "Simulate the stage and write one bag per scenario, DIR/<scenario> (with _exact "
            "after the name for --exact): NS/<a>/joint_states and NS/<a>/load_cell per axis, "
            "and the true external force on NS/applied_force (NS is /stage unless "
            "--namespace says otherwise)."
        )
        + "\n\nscenarios:\n"
        + "\n".join(
            textwrap.fill(
                f"{name}: {sc.description}", 100, initial_indent="  ", subsequent_indent="    "
            )
            for name, sc in SCENARIOS.items()
        ),
    )
    p.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        default=["thesis_no_drive", "thesis_drive"],
        help="one or more of the scenarios below (default: thesis_no_drive thesis_drive)",
    )
    _add_output_dir(p, "the directory the bags are written to (made if missing)")
    _add_params(p)
    p.add_argument(
        "--axes", nargs="+", choices=("x", "y"), default=["x", "y"], help="axes to simulate"
    )
    p.add_argument("--exact", action="store_true", help="no encoder quantization")
    p.add_argument(
        "--load-cell-noise",
        type=float,
        default=0.0,
        metavar="N",
        help="load cell noise standard deviation, N (default 0)",
    )
    p.add_argument("--dt", type=float, default=1e-3, help="sample interval, s (default 0.001)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="run every scenario for S seconds instead of its own duration",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the noise (default 0); the same seed gives the same bag",
    )
    _add_storage(p)
    _add_topics(p, "of the topics written")
    _add_overwrite(p, "a bag of the same name")
    p.set_defaults(run=_simulate, polls_stop=True)

    p = sub.add_parser(
        "analyze",
        help="plot the model: Bode (Figs. 6-8), pole-zero map (Fig. 9)",
        description="Draw the RFSEA and FSEA models' Bode plots from the motor torque to the "
        "motor velocity, spring deformation and load position (the thesis's Figs. 6-8) and "
        "the pole-zero map of load position per motor torque (Fig. 9), as PNG; print the "
        "poles, zeros and resonances.",
    )
    _add_output_dir(p, "the directory bode.png and pole_zero.png are written to")
    _add_params(p)
    p.add_argument("--axis", choices=("x", "y"), default="x", help="which axis's parameters")
    p.add_argument(
        "--bag",
        type=Path,
        metavar="BAG",
        help="a load-free calibration bag (bags/calibration, rfsea simulate calibration): its "
        "measured frequency responses are drawn over the model's (as the thesis's Figs. 6-8)",
    )
    _add_excitation_timing(p, "with --bag: ")
    p.set_defaults(run=_analyze)

    p = sub.add_parser(
        "report",
        help="figures and a one-page summary of a (replayed) bag",
        formatter_class=paragraphs,
        description=_wrapped(
            "Read BAG once (bounded memory, any length) and write into DIR: forces_<a>.png "
            "(reference, spring force and estimates, and their errors, as the thesis's Figs. "
            "11-18), gap_<a>.png (load velocity and acceleration, and the gap between reference "
            "and spring force against Bl v + Ml a), lag.png (each estimate's cross-correlation "
            "with the reference) and summary.md (RMS, mean and peak errors, lags, the gap).",
            "BAG is the output of 'rfsea replay' or any bag with the contract's topics: "
            "NS/<a>/joint_states, and NS/<a>/external_force, NS/<a>/external_force_smoothed, "
            "NS/<a>/spring_force where present.  The reference is NS/<a>/load_cell, else the "
            "simulated NS/applied_force; without one, the errors are left out.",
            "DIR is made if missing; an existing report is replaced only with --overwrite; an "
            "error or Ctrl-C leaves nothing behind.",
        ),
    )
    p.add_argument("input", type=Path, metavar="BAG", help="the bag to report on (a directory)")
    _add_output_dir(p, "the directory the figures and summary.md go to")
    _add_params(p)
    _add_topics(p, "of the bag's topics")
    p.add_argument(
        "--overwrite", action="store_true", help="replace DIR if it exists (only a report)"
    )
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=_report, polls_stop=True)

    p = sub.add_parser(
        "design",
        help="the zero-force designs: felt impedance, passivity, poles, margins, +-30 %%",
        description="For the motor off and the spring and estimate zero-force controllers "
        "(their defaults, on the given parameters): the mass and damping a hand feels, where "
        "the loop stops being passive, the least damped pole with a stiff grip, the "
        "torque-constant and delay margins, every hand grip / plant error / delay case that is "
        "unstable, and the felt impedance with Ml, Bl, Ks each off by 30 %; impedance.png.",
    )
    _add_output_dir(p, "the directory impedance.png is written to")
    _add_params(p)
    p.add_argument("--axis", choices=("x", "y"), default="x", help="which axis's parameters")
    p.add_argument(
        "--delay",
        type=int,
        default=2,
        metavar="SAMPLES",
        help="command delay in samples (default 2, the live graph's; see measure_loop_delay.py)",
    )
    p.set_defaults(run=_design)

    p = sub.add_parser(
        "identify",
        help="fit the axis parameters (Jm ... Ks) to a calibration bag, write a parameter file",
        formatter_class=paragraphs,
        description=_wrapped(
            "Estimate the frequency responses from the motor torque to the motor angle and the "
            "spring deformation in a bag with the drive moving, load free (the 'calibration' "
            "excitation: rfsea simulate calibration, or torque_profile -p "
            "excitation:=calibration on the stage; or a multisine of any period, a chirp, "
            "PRBS: a torque that is not periodic gives windowed estimates, refined by a "
            "time-domain fit of both encoders), fit Jm, Bm, Ml, Bl, Ms, Bs and Ks with an "
            "uncertainty each (Nm and the torque scale given), check the fit by simulating the "
            "bag's torque, and write "
            "PARAMS.yaml in the ROS 2 parameter-file layout that every node, rfsea replay "
            "--params and load_params read.  Prints the table, draws the measured responses "
            "with the model's (PARAMS_<axis>_frf.png beside PARAMS.yaml).",
            "A bag with clipped torque, the load at the end of its travel, too short a record "
            "or too little excitation is refused with what to change in the run (which band, "
            "which response lacks it).  Axes not "
            "identified are copied from --params (default Table 1) into PARAMS.yaml.",
        ),
    )
    p.add_argument("bag", type=Path, metavar="BAG", help="the calibration bag (a directory)")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        required=True,
        metavar="PARAMS.yaml",
        help="the parameter file to write",
    )
    p.add_argument(
        "--axis",
        choices=("x", "y"),
        action="append",
        help="identify this axis only (repeat for both; default: every axis in the bag)",
    )
    p.add_argument(
        "--fix",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="hold a parameter at a known value, e.g. load_mass=27 or Ml=27 (repeat)",
    )
    _add_params(p)
    _add_excitation_timing(p)
    p.add_argument(
        "--travel",
        type=float,
        metavar="M",
        help="load travel to either end from the start, m (default: limits.travel_limit, 0.1)",
    )
    p.add_argument("--no-plot", action="store_true", help="no figure")
    _add_topics(p, "of the bag's topics")
    p.add_argument("--overwrite", action="store_true", help="replace PARAMS.yaml if it exists")
    p.set_defaults(run=_identify)

    p = sub.add_parser(
        "tune",
        help="the default observer's force_bandwidth_hz with the least error against a load cell",
        description="Run the default observer (kalman) over a bag with a load cell and an "
        "external force, for force bandwidths from 2 to 150 Hz, and print the RMS error "
        "against the load cell for each and the best one.",
    )
    p.add_argument("bag", type=Path, metavar="BAG", help="a bag with joint states and a load cell")
    p.add_argument(
        "--axis", choices=("x", "y"), action="append", help="tune this axis only (repeat)"
    )
    _add_params(p)
    _add_topics(p, "of the bag's topics")
    p.set_defaults(run=_tune)

    p = sub.add_parser(
        "demo",
        help="simulate the thesis scenarios, replay them, print the comparison, plot",
        description="The thesis's Sec. 4.3 simulation (1 Hz, 50 N external force, with and "
        "without the 2 A, 8 Hz motor drive, exact and quantized encoders): every estimator's "
        "RMS error against the true force, a replay through a bag, and the plots.",
    )
    p.add_argument(
        "-o",
        "--output-dir",
        type=Path,
        default=Path("out/demo"),
        metavar="DIR",
        help="where the bags and plots go (default out/demo; its previous demo is replaced)",
    )
    _add_params(p)
    p.add_argument("--overwrite", action="store_true", default=True, help=argparse.SUPPRESS)
    p.set_defaults(run=_demo)
    add_batch_parser(sub, HelpFormatter)
    for command in (parser, *sub.choices.values()):  # every --help as wide as the nodes'
        raw = command.formatter_class is argparse.RawDescriptionHelpFormatter
        command.formatter_class = ParagraphHelpFormatter if raw else HelpFormatter
    return parser


class HelpFormatter(argparse.HelpFormatter):
    """``--help`` within the nodes' 100 columns whatever the terminal, option texts at column 32."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32, width=HELP_WIDTH)


class ParagraphHelpFormatter(argparse.RawDescriptionHelpFormatter, HelpFormatter):
    """:class:`HelpFormatter` keeping a description's own paragraphs (filled by _wrapped)."""


def _wrapped(*paragraphs: str) -> str:
    """Paragraphs filled to 100 columns, for a raw-description help."""
    return "\n\n".join(textwrap.fill(paragraph, 100) for paragraph in paragraphs)


def _add_output_dir(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("-o", "--output-dir", type=Path, required=True, metavar="DIR", help=text)


def _add_storage(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--storage",
        choices=("mcap", "sqlite3"),
        default="mcap",
        help="storage of the bag written (default mcap)",
    )


def _add_overwrite(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--overwrite", action="store_true", help=f"replace {what} if it exists (only a bag)"
    )


def _add_topics(p: argparse.ArgumentParser, of_what: str) -> None:
    p.add_argument(
        "--namespace",
        metavar="NS",
        default="/stage",
        help=f"the namespace {of_what} (default /stage)",
    )
    p.add_argument(
        "--joint-states",
        action="append",
        default=[],
        metavar="AXIS=TOPIC",
        help="an axis's joint-state topic, if not NS/AXIS/joint_states (repeat per axis)",
    )
    p.add_argument(
        "--load-cell",
        action="append",
        default=[],
        metavar="AXIS=TOPIC",
        help="an axis's load-cell topic, if not NS/AXIS/load_cell (repeat per axis)",
    )


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        metavar="FILE",
        help="ROS 2 parameter file with x:/y: axis blocks (default: Table 1 of the thesis)",
    )


def _add_excitation_timing(p: argparse.ArgumentParser, when: str = "") -> None:
    """--period and --fade-in of a calibration excitation (checked by _check_excitation_timing)."""
    p.add_argument(
        "--period",
        type=float,
        default=2.0,
        metavar="S",
        help=f"{when}period of the excitation, s (default 2, that of the calibration profile)",
    )
    p.add_argument(
        "--fade-in",
        type=float,
        default=1.0,
        metavar="S",
        help=f"{when}fade-in of the excitation, s (default 1); it and one period are left out",
    )


def _check_excitation_timing(args: argparse.Namespace) -> None:
    """Refuse (InputError) a --period or --fade-in that is no sensible number of seconds."""
    if not 0.0 < args.period < 1e6:
        raise InputError(f"--period must be a positive number of seconds, got {args.period!r}")
    if not 0.0 <= args.fade_in < 1e6:
        raise InputError(f"--fade-in must be 0 or more seconds, got {args.fade_in!r}")


def _add_observer_settings(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cutoff-hz", type=float, help="Q-filter cut-off of lfo/lfo_thesis, Hz (default 50)"
    )
    p.add_argument(
        "--force-bandwidth-hz",
        type=float,
        help="force bandwidth of kalman/smoother/fixed_lag, Hz (default 20)",
    )
    p.add_argument(
        "--lag-s",
        type=float,
        help="lag of the fixed_lag smoother, s (default 0.1): each estimate uses the samples "
        "that far after it",
    )


def _observer_settings(args: argparse.Namespace) -> dict[str, Any]:
    settings: dict[str, Any] = {}
    if args.cutoff_hz is not None:
        if not args.observer.startswith("lfo"):
            raise rfsea_core.ParameterError("--cutoff-hz applies to the lfo observers only")
        settings["cutoff_hz"] = args.cutoff_hz
    if args.force_bandwidth_hz is not None:
        if args.observer not in ("kalman", "smoother", "fixed_lag"):
            raise rfsea_core.ParameterError(
                "--force-bandwidth-hz applies to kalman and smoother only (fixed_lag is one)"
            )
        settings["force_bandwidth_hz"] = args.force_bandwidth_hz
    if getattr(args, "lag_s", None) is not None:
        if args.observer != "fixed_lag":
            raise rfsea_core.ParameterError("--lag-s applies to the fixed_lag observer only")
        settings["lag_s"] = args.lag_s
    return settings


def _topics(args: argparse.Namespace) -> Topics:
    """The bag's topic names from --namespace, --joint-states and --load-cell."""

    def mapping(option: str, values: list[str]) -> dict[str, str]:
        pairs = {}
        for value in values:
            axis, equals, topic = value.partition("=")
            if not equals:
                raise rfsea_core.ParameterError(
                    f"{option} takes AXIS=TOPIC (x=/robot/x/joint_states), got {value!r}"
                )
            pairs[axis.strip()] = topic.strip()
        return pairs

    return Topics(
        args.namespace,
        joint_states=mapping("--joint-states", args.joint_states),
        load_cell=mapping("--load-cell", args.load_cell),
    )


def _replay(args: argparse.Namespace) -> int:
    from ..bag.replayer import replay

    check_bag_argument(args.input, "replay")
    report = replay(
        args.input,
        args.output,
        observer=args.observer,
        params_file=args.params,
        settings=_observer_settings(args),
        overwrite=args.overwrite,
        storage=args.storage,
        topics=_topics(args),
        progress=progress_bar(quiet=args.quiet),
    )
    print(report.table())
    return 0


def _simulate(args: argparse.Namespace) -> int:
    from ..bag.simulated import write_simulation_bag

    chosen = [scenario(name) for name in args.scenarios]
    if args.duration is not None:
        chosen = [sc.with_duration(args.duration) for sc in chosen]
    topics = _topics(args)
    params = {axis: rfsea_core.load_params(args.params, axis) for axis in args.axes}
    output_directory(args.output_dir)
    sensors = rfsea_core.SensorModel(
        quantize=not args.exact, load_cell_noise_std=args.load_cell_noise
    )
    for number, sc in enumerate(chosen):
        results = {
            axis: sc.run(params[axis], args.dt, sensors=sensors, seed=args.seed + 17 * i)
            for i, axis in enumerate(args.axes)
        }
        name = sc.name + ("_exact" if args.exact else "")
        path = write_simulation_bag(
            args.output_dir / name,
            results,
            params,
            storage=args.storage,
            overwrite=args.overwrite,
            topics=topics,
            progress=progress_bar(quiet=True),
        )
        print(
            f"[{number + 1}/{len(chosen)}] {path}: {results[args.axes[0]].stamps_ns.size} "
            f"samples per axis, {'exact' if args.exact else 'quantized'} encoders\n"
            + textwrap.fill(sc.description, 100, initial_indent="    ", subsequent_indent="    ")
        )
    return 0


def output_directory(path: Path) -> Path:
    """``path`` as a directory to write into, made if missing; one clear error otherwise."""
    if path.exists() and not path.is_dir():
        raise RfseaError(f"output directory {path} exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RfseaError(f"cannot create output directory {path}: {err.strerror or err}") from None
    return path


def _analyze(args: argparse.Namespace) -> int:
    from .plots import bode_figure, pole_zero_figure

    params = rfsea_core.load_params(args.params, args.axis)
    measured = None
    if args.bag is not None:
        measured = _measured_response(args)
    output_directory(args.output_dir)
    print(bode_figure(params, args.output_dir / "bode.png", measured=measured))
    if measured is not None:
        coherent = np.minimum(measured.motor_angle_coherence, measured.spring_deformation_coherence)
        print(
            f"measured: {measured.frequencies_hz.size} lines "
            f"{measured.frequencies_hz[0]:g}-{measured.frequencies_hz[-1]:g} Hz from "
            f"{args.bag.name} ({measured.segments} periods), "
            f"{int(np.sum(coherent >= 0.9))} with coherence >= 0.9"
        )
    print(pole_zero_figure(params, args.output_dir / "pole_zero.png"))
    rfsea = rfsea_core.load_position_per_torque(params)
    fsea = rfsea_core.load_position_per_torque(params.as_fsea())
    print(
        f"x_l/tau_m RFSEA: {rfsea.poles.size} poles, {rfsea.zeros.size} zeros; "
        f"FSEA: {fsea.poles.size} poles, {fsea.zeros.size} zeros"
    )
    for label, pz in (("RFSEA", rfsea), ("FSEA", fsea)):
        for pole in pz.poles:
            if pole.imag > 0:
                wn = abs(pole)
                print(
                    f"  {label} mode: {wn / (2 * 3.141592653589793):.2f} Hz, "
                    f"damping ratio {-pole.real / wn:.3f}"
                )
    return 0


def _measured_response(args: argparse.Namespace) -> Any:
    """The frequency responses of ``args.axis`` measured from ``args.bag`` (a calibration run)."""
    from . import identify as cli

    _check_excitation_timing(args)
    bag, _ = cli.read_axes(args.bag, [args.axis], Topics())
    record = cli.uniform_record(bag, args.axis)
    try:
        return cli.measured_response(record, period_s=args.period, fade_in_s=args.fade_in)
    except InputError as err:
        raise InputError(f"{args.bag}: {err}") from None


def _report(args: argparse.Namespace) -> int:
    from .report import report

    check_bag_argument(args.input, "report")
    result = report(
        args.input,
        args.output_dir,
        params_file=args.params,
        topics=_topics(args),
        overwrite=args.overwrite,
        progress=progress_bar(quiet=args.quiet),
    )
    print(f"wrote {result.output}: {', '.join(result.files)}")
    return 0


def _design(args: argparse.Namespace) -> int:
    from .design import design_report, impedance_figure

    if args.delay < 0 or args.delay > 50:
        raise InputError(f"--delay must be 0 to 50 samples, got {args.delay}")
    params = rfsea_core.load_params(args.params, args.axis)
    output_directory(args.output_dir)
    print(design_report(params, args.delay))
    print(impedance_figure(params, args.delay, args.output_dir / "impedance.png"))
    return 0


def _identify(args: argparse.Namespace) -> int:
    from . import identify as cli

    fixed = cli.parse_fixed(args.fix)
    _check_excitation_timing(args)
    if args.travel is not None and not (0.0 < args.travel < 100.0):
        raise InputError(f"--travel must be a positive length in m, got {args.travel!r}")
    check_bag_argument(args.bag, "identify")
    cli.identify_bag(
        args.bag,
        args.output,
        params_file=args.params,
        axes=args.axis,
        fixed=fixed,
        travel_m=args.travel,
        period_s=args.period,
        fade_in_s=args.fade_in,
        topics=_topics(args),
        overwrite=args.overwrite,
        plot=not args.no_plot,
        echo=print,
    )
    return 0


def _tune(args: argparse.Namespace) -> int:
    from . import identify as cli

    check_bag_argument(args.bag, "tune")
    bag, axes = cli.read_axes(args.bag, args.axis, _topics(args))
    for axis in axes:
        record = cli.uniform_record(bag, axis)
        params = rfsea_core.load_params(args.params, axis)
        print(cli.tuning_table(cli.tune_record(record, params), axis))
    return 0


def _demo(args: argparse.Namespace) -> int:
    """The offline demo: the thesis's simulation table, a replay through a bag, the plots."""
    from ..bag.replayer import replay
    from ..bag.simulated import write_simulation_bag
    from .experiments import thesis_experiments
    from .plots import bode_figure, estimation_figure, pole_zero_figure

    out = args.output_dir
    params = rfsea_core.load_params(args.params, "x")
    output_directory(out)
    dt = 1e-3
    print(
        "External force estimation on the thesis's Sec. 4.3 simulation (1 Hz, 50 N force;\n"
        f"motor drive 2 A at 8 Hz), 1 kHz: RMS error against the true force after {SETTLE_S:g} s,"
        " N\n"
    )
    for quantized in (False, True):
        encoders = "quantized" if quantized else "exact"
        rows = []
        for name in ("thesis_no_drive", "thesis_drive"):
            sc = scenario(name)
            result = sc.run(params, dt, quantize=quantized)
            comparison = compare(result, params, dt)
            rows.append((name, comparison.rms))
            estimation_figure(
                result.times,
                result.external_force,
                comparison.estimates,
                comparison.rms,
                f"{sc.description}, {encoders} encoders",
                out / "plots" / f"{name}_{encoders}.png",
            )
        print(f"{encoders} encoders:\n{rms_table('scenario', rows)}\n")
    print("columns:")
    for k in COMPARED:
        print(f"  {k:<14} {LABELS[k]}")
    print("\nReplay through a bag (simulated thesis_drive, quantized; both axes alike):")
    results = {
        axis: scenario("thesis_drive").run(params, dt, seed=i) for i, axis in enumerate("xy")
    }
    bag = write_simulation_bag(
        out / "thesis_drive", results, {"x": params, "y": params}, overwrite=True
    )
    report = replay(
        bag,
        out / "thesis_drive_estimated",
        observer="kalman",
        params_file=args.params,
        overwrite=True,
        progress=progress_bar(quiet=True),
    )
    print(report.table())
    print()
    print(thesis_experiments(params, dt, out / "plots"))
    bode_figure(params, out / "plots" / "bode.png")
    pole_zero_figure(params, out / "plots" / "pole_zero.png")
    print(
        f"\nplots: {out / 'plots'}/ (bode.png, pole_zero.png, one per simulated case; "
        "thesis_no_drive and thesis_drive are Figs. 15-16's cases 1-2, fig17_*, fig18_* are "
        "case 3)"
    )
    print(f"bags:  {bag}, {report.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
