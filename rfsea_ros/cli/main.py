"""``rfsea``: offline tools (no ROS graph needed).

    rfsea replay INPUT_BAG -o OUTPUT_BAG [--observer kalman] [--params FILE]
    rfsea simulate [SCENARIO ...] -o DIR       thesis Sec. 4.3 scenarios and more, as bags
    rfsea analyze -o DIR                       Bode plots (Figs. 6-8), pole-zero map (Fig. 9)
    rfsea demo -o DIR                          simulate, replay, print the comparison, plot

Errors a user can cause end with a one-line reason and exit status 1 (2 for
bad command-line syntax); no tracebacks.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any, Sequence

import rfsea_core
from rfsea_core.errors import RfseaError
from rfsea_core.evaluation import COMPARED, LABELS, compare
from rfsea_core.scenarios import SCENARIOS, scenario

from ..contract import Topics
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
        where = f" ({err.filename})" if getattr(err, "filename", None) else ""
        print(f"rfsea {args.command}: error: {err.strerror or err}{where}", file=sys.stderr)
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
        prog="rfsea", description="RFSEA external-force estimation, offline tools."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "replay",
        help="estimate the external force over a bag, write a new bag",
        description="Read /stage/<a>/joint_states of each axis in INPUT_BAG, estimate the "
        "external force, write OUTPUT_BAG with every input message plus "
        "/stage/<a>/external_force, /stage/<a>/spring_force and /stage/external_force.",
    )
    p.add_argument("input", type=Path, metavar="INPUT_BAG")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="OUTPUT_BAG")
    p.add_argument(
        "--observer",
        choices=REPLAY_OBSERVERS,
        default="kalman",
        help="estimator (default: kalman); 'smoother' is offline-only and has no lag",
    )
    _add_params(p)
    _add_observer_settings(p)
    p.add_argument(
        "--storage",
        choices=("mcap", "sqlite3"),
        default="mcap",
        help="output storage (default mcap)",
    )
    p.add_argument(
        "--namespace",
        metavar="NS",
        default="/stage",
        help="the namespace of the bag's topics and of the outputs (default /stage)",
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
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT_BAG if it exists")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")
    p.set_defaults(run=_replay, polls_stop=True)

    p = sub.add_parser(
        "simulate",
        help="simulate scenarios and write them as bags",
        description="Simulate the stage and write one bag per scenario with "
        "/stage/<a>/joint_states, /stage/<a>/load_cell and the true force "
        "on /stage/applied_force. Scenarios: "
        + "; ".join(f"{k}: {v.description}" for k, v in SCENARIOS.items()),
    )
    p.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        default=["thesis_no_drive", "thesis_drive"],
        help=f"one or more of {', '.join(SCENARIOS)} (default: the two thesis cases)",
    )
    p.add_argument("-o", "--output-dir", type=Path, required=True, metavar="DIR")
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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--overwrite", action="store_true")
    p.set_defaults(run=_simulate, polls_stop=True)

    p = sub.add_parser("analyze", help="plot the model: Bode (Figs. 6-8), pole-zero map (Fig. 9)")
    p.add_argument("-o", "--output-dir", type=Path, required=True, metavar="DIR")
    _add_params(p)
    p.add_argument("--axis", choices=("x", "y"), default="x")
    p.set_defaults(run=_analyze)

    p = sub.add_parser(
        "demo", help="simulate the thesis scenarios, replay them, print the comparison, plot"
    )
    p.add_argument("-o", "--output-dir", type=Path, default=Path("out/demo"), metavar="DIR")
    _add_params(p)
    p.add_argument("--overwrite", action="store_true", default=True, help=argparse.SUPPRESS)
    p.set_defaults(run=_demo)
    return parser


def _add_params(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--params",
        type=Path,
        metavar="FILE",
        help="ROS 2 parameter file with x:/y: axis blocks (default: Table 1 of the thesis)",
    )


def _add_observer_settings(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cutoff-hz", type=float, help="Q-filter cut-off of lfo/lfo_thesis, Hz (default 50)"
    )
    p.add_argument(
        "--force-bandwidth-hz",
        type=float,
        help="force bandwidth of kalman/smoother, Hz (default 20)",
    )


def _observer_settings(args: argparse.Namespace) -> dict[str, Any]:
    settings: dict[str, Any] = {}
    if args.cutoff_hz is not None:
        if not args.observer.startswith("lfo"):
            raise rfsea_core.ParameterError("--cutoff-hz applies to the lfo observers only")
        settings["cutoff_hz"] = args.cutoff_hz
    if args.force_bandwidth_hz is not None:
        if args.observer not in ("kalman", "smoother"):
            raise rfsea_core.ParameterError(
                "--force-bandwidth-hz applies to kalman and smoother only"
            )
        settings["force_bandwidth_hz"] = args.force_bandwidth_hz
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
    if not args.output_dir.is_dir():
        args.output_dir.mkdir(parents=True)
    params = {axis: rfsea_core.load_params(args.params, axis) for axis in args.axes}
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
            progress=progress_bar(quiet=True),
        )
        print(
            f"[{number + 1}/{len(chosen)}] {path}: {sc.description}, "
            f"{'exact encoders' if args.exact else 'quantized encoders'}, "
            f"{results[args.axes[0]].stamps_ns.size} samples per axis"
        )
    return 0


def _analyze(args: argparse.Namespace) -> int:
    from .plots import bode_figure, pole_zero_figure

    params = rfsea_core.load_params(args.params, args.axis)
    print(bode_figure(params, args.output_dir / "bode.png"))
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


def _demo(args: argparse.Namespace) -> int:
    """The offline demo: the thesis's simulation table, a replay through a bag, the plots."""
    from ..bag.replayer import replay
    from ..bag.simulated import write_simulation_bag
    from .plots import bode_figure, estimation_figure, pole_zero_figure

    out = args.output_dir
    out.mkdir(parents=True, exist_ok=True)
    params = rfsea_core.load_params(args.params, "x")
    dt = 1e-3
    print(
        "External force estimation on the thesis's Sec. 4.3 simulation (1 Hz, 50 N force; "
        "motor drive 2 A at 8 Hz), 1 kHz, RMS error against the true force [N]:\n"
    )
    header = f"{'case':<34}" + "".join(f"{k:>14}" for k in COMPARED)
    print(header)
    print("-" * len(header))
    for name in ("thesis_no_drive", "thesis_drive"):
        for quantized in (False, True):
            sc = scenario(name)
            result = sc.run(params, dt, quantize=quantized)
            comparison = compare(result, params, dt)
            label = f"{name} ({'quantized' if quantized else 'exact'})"
            print(f"{label:<34}" + "".join(f"{comparison.rms[k]:>14.3f}" for k in COMPARED))
            estimation_figure(
                result.times,
                result.external_force,
                comparison.estimates,
                comparison.rms,
                f"{sc.description}, {'quantized encoders' if quantized else 'exact encoders'}",
                out / "plots" / f"{name}_{'quantized' if quantized else 'exact'}.png",
            )
    print("\ncolumns: " + "; ".join(f"{k} = {LABELS[k]}" for k in COMPARED))
    print("\nReplay through a bag (simulated thesis_drive, quantized, both axes):")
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
    bode_figure(params, out / "plots" / "bode.png")
    pole_zero_figure(params, out / "plots" / "pole_zero.png")
    print(
        f"\nplots: {out / 'plots'} (bode.png, pole_zero.png, one per simulated case); "
        f"bags: {bag}, {report.output}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
