"""stage: the whole simulated stage in one process, with a live view.

Runs sim_plant, one actuator_driver per axis (configured and activated, each
estimating the external force in its sampling loop), force_estimator
(combining the two, and the tare services) and a torque_profile (the
thesis's 2 A, 8 Hz drive) in one executor, with the scripted external force
``profile``.  With ``controller:=spring`` or ``estimate`` each driver runs
that zero-force controller in its sampling loop, enabled, instead of the
profile, a simulated hand holds the load (``hand``), and the end of the run
tells the mass and damping the hand felt.  Plant and drivers are connected in-process, as
drives on a
fieldbus are, so no sample is lost between them; every topic of the contract
is published for the rest of the graph.  While it runs it prints a compact
live view (true force = the simulated load cell, spring force, estimate, per
axis); at the end the RMS error of the spring force and of the estimate
against the true force, and how many of the plant's samples were estimated.

Each node can equally be started on its own with ``ros2 run rfsea_ros
<node>`` (see launch/stage.launch.py for the same graph as processes).
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from typing import Any, NamedTuple

from rclpy.node import Node
from rclpy.parameter import Parameter

from rfsea_core.interaction import HAND_MOTIONS

from ..ros.estimation import OFFLINE_ONLY, STREAMING_OBSERVERS
from ..ros.executable import print_help, spin, wants_help
from ..ros.parameters import (
    Setting,
    axis_list,
    declare_settings,
    help_rows,
    number,
    reject_unknown_overrides,
)
from . import parameter_names
from .actuator_driver import ActuatorDriver
from .backends import InProcessPlantBackend
from .force_estimator import ForceEstimator
from .sim_plant import PLANT_SETTINGS, PROFILES, SimPlant
from .sim_plant import SETTINGS as SIM_PLANT_SETTINGS
from .torque_profile import TorqueProfile

SUMMARY = __doc__.split("\n\n", 1)[1]


class LiveView(Node):
    """Pairs true force, spring force and estimate by stamp; prints lines and the final RMS.

    Fed in-process (:meth:`on_truth`, :meth:`on_estimate`).  Memory stays
    bounded however long the stage runs: incomplete stamps are kept for a
    while, complete ones feed a short window (live line) and running sums
    (final table).
    """

    SETTLE_S = 0.5  # left out of the final RMS: start-up
    WINDOW_S = 1.0  # live RMS window
    MAX_PENDING = 5000  # incomplete stamps kept per axis

    def __init__(self, axes: list[str], print_period_s: float, **kwargs: Any) -> None:
        super().__init__("stage_live_view", **kwargs)
        self.axes = axes
        self._pending: dict[str, dict[int, dict[str, float]]] = {a: {} for a in axes}
        self._recent: dict[str, deque[tuple[int, float, float, float]]] = {
            a: deque(maxlen=20000) for a in axes
        }
        self._totals = {
            a: [0, 0.0, 0.0] for a in axes
        }  # samples, sum spring err^2, sum estimate err^2
        self._first: dict[str, int | None] = {a: None for a in axes}
        self._start = time.monotonic()
        self._printed_header = False
        self._lock = threading.Lock()
        self.create_timer(print_period_s, self._print_line)

    def on_truth(self, axis: str, stamp_ns: int, force: float) -> None:
        """Take the true force (the plant's load cell) of one axis at a stamp."""
        self._store(axis, stamp_ns, {"true": force})

    def on_estimate(
        self, axis: str, stamp_ns: int, force: float, spring: float, std: float
    ) -> None:
        """Take one axis's estimate and spring force at a stamp (``std`` is not used)."""
        self._store(axis, stamp_ns, {"estimate": force, "spring": spring})

    def _store(self, axis: str, stamp: int, values: dict[str, float]) -> None:
        with self._lock:  # fed by the plant's data loop, read by the executor's timer
            pending = self._pending[axis]
            row = pending.setdefault(stamp, {})
            row.update(values)
            if len(row) < 3:
                if len(pending) > self.MAX_PENDING:
                    del pending[next(iter(pending))]
                return
            del pending[stamp]
            true, spring, estimate = row["true"], row["spring"], row["estimate"]
            self._recent[axis].append((stamp, true, spring, estimate))
            if self._first[axis] is None:
                self._first[axis] = stamp
            if stamp >= self._first[axis] + int(self.SETTLE_S * 1e9):
                totals = self._totals[axis]
                totals[0] += 1
                totals[1] += (spring - true) ** 2
                totals[2] += (estimate - true) ** 2

    def header(self) -> str:
        """The live view's column titles (printed once, before the first line)."""
        groups = "".join(
            f" | {axis}: {'true':>6}{'spring':>8}{'est':>8}{'RMS err':>13}" for axis in self.axes
        )
        return (
            f"forces in N; RMS err: spring force / estimate against the true "
            f"force, over the last {self.WINDOW_S:g} s\n{'t [s]':>6}{groups}"
        )

    def _print_line(self) -> None:
        if not self._printed_header:
            print(self.header(), flush=True)
            self._printed_header = True
        line = f"{time.monotonic() - self._start:6.1f}"
        for axis in self.axes:
            with self._lock:
                recent = list(self._recent[axis])
            if not recent:
                line += f" | {axis}: {'waiting for data':>35}"
                continue
            last, true, spring, estimate = recent[-1]
            window = [r for r in recent if r[0] >= last - int(self.WINDOW_S * 1e9)]
            spring_rms = math.sqrt(sum((r[2] - r[1]) ** 2 for r in window) / len(window))
            estimate_rms = math.sqrt(sum((r[3] - r[1]) ** 2 for r in window) / len(window))
            errors = f"{spring_rms:.1f} / {estimate_rms:.2f}"
            line += f" | {axis}: {true:+6.1f}{spring:+8.1f}{estimate:+8.1f}{errors:>13}"
        print(line, flush=True)

    def summary(self, estimated: dict[str, int], simulated: int) -> str:
        """RMS errors against the true force, and how many samples each axis estimated.

        The errors leave out the first ``SETTLE_S`` of stamps; the counts are of the plant's
        samples.
        """
        lines = [
            "",
            f"{'axis':<5}{'estimated samples':>22}"
            f"{'spring RMS error':>19}{'estimate RMS error':>21}",
        ]
        with self._lock:
            totals = {axis: list(values) for axis, values in self._totals.items()}
        for axis in self.axes:
            count, spring, estimate = totals[axis]
            share = (
                f"{estimated.get(axis, 0)} of {simulated} "
                f"({100 * estimated.get(axis, 0) / max(simulated, 1):.0f} %)"
            )
            if not count:
                lines.append(f"{axis:<5}{share:>22}   (no complete samples)")
                continue
            lines.append(
                f"{axis:<5}{share:>22}{math.sqrt(spring / count):>17.3f} N"
                f"{math.sqrt(estimate / count):>19.3f} N"
            )
        return "\n".join(lines)


class Stage(NamedTuple):
    """The stage's nodes, wired in-process (see the module docstring)."""

    plant: SimPlant
    drivers: list[ActuatorDriver]
    estimator: ForceEstimator
    torque: TorqueProfile | None
    controller: str = "none"  # the zero-force controller the drivers run (none, spring, estimate)

    @property
    def nodes(self) -> list[Node]:
        """Every node of the stage: plant, drivers, estimator and torque profile."""
        optional = [self.torque] if self.torque is not None else []
        return [self.plant, *self.drivers, self.estimator, *optional]


#: The drivers' force limit when no hand holds the simulated load, N: the thesis's 50 N
#: with its 2 A drive puts about +-100 N on the spring, and no person is there to protect.
UNHELD_FORCE_LIMIT_N = 200.0

#: The motion the simulated hand makes when a controller runs and ``hand`` is ``auto``.
AUTO_HAND = "slow_oscillation"


def resolved(values: dict[str, Any]) -> dict[str, Any]:
    """``values`` (defaults for missing ones) with ``auto`` made concrete for the controller.

    Without a controller: no hand, and the thesis's force profile unless a
    hand is asked for.  With one: the hand :data:`AUTO_HAND` and no scripted
    force (a force the loop does not resist would carry the load to its end
    stop).
    """
    values = {**{setting.name: setting.default for setting in SETTINGS}, **values}
    controlled = values["controller"] != "none"
    if values["hand"] == "auto":
        values["hand"] = AUTO_HAND if controlled else "none"
    if values["profile"] == "auto":
        values["profile"] = "none" if controlled or values["hand"] != "none" else "thesis"
    return values


def build_stage(values: dict[str, Any]) -> Stage:
    """The stage's nodes, with ``values`` as parameter overrides, the plant started.

    A ``--params-file`` given to the process applies to all of them as usual.
    """
    values = resolved(values)
    axes = list(values["axes"])
    rate = float(values["rate_hz"])
    plant = SimPlant(
        start=False,
        parameter_overrides=[
            Parameter("axes", value=axes),
            Parameter("rate_hz", value=rate),
            Parameter("profile", value=values["profile"]),
            Parameter("profile_period_s", value=float(values["profile_period_s"])),
            Parameter("hand", value=values["hand"]),
            Parameter("hand_stiffness", value=float(values["hand_stiffness"])),
            Parameter("hand_damping", value=float(values["hand_damping"])),
            *(
                Parameter(setting.name, value=float(values[setting.name]))
                for setting in PLANT_SETTINGS
            ),
            Parameter("fault", value=values["fault"]),
            Parameter("fault_axis", value=values["fault_axis"]),
            Parameter("fault_at_s", value=float(values["fault_at_s"])),
        ],
    )
    drivers = [
        ActuatorDriver(
            axis=a,
            node_name=f"actuator_driver_{a}",
            backend=InProcessPlantBackend(plant),
            parameter_overrides=[
                Parameter("autostart", value=True),
                Parameter("observer", value=values["observer"]),
                Parameter("sample_interval_s", value=1.0 / rate),
                Parameter("controller", value=values["controller"]),
                Parameter("start_enabled", value=values["controller"] != "none"),
                *(
                    [Parameter("safety.max_force_n", value=UNHELD_FORCE_LIMIT_N)]
                    if values["hand"] == "none"
                    else []
                ),
            ],
        )
        for a in axes
    ]
    estimator = ForceEstimator(
        subscribe=False,
        parameter_overrides=[
            Parameter("axes", value=axes),
            Parameter("source", value="drivers"),
            Parameter("sample_interval_s", value=1.0 / rate),
        ],
    )
    for driver in drivers:
        if driver.estimation is not None:
            driver.estimation.listeners.append(
                lambda axis, stamp, force, spring, std: estimator.on_axis_estimate(
                    axis, stamp, force
                )
            )
    torque = None
    if values["controller"] == "none" and values["drive"]:
        torque = TorqueProfile(
            parameter_overrides=[Parameter("axes", value=axes), Parameter("rate_hz", value=rate)]
        )
    plant.start()
    return Stage(plant, drivers, estimator, torque, str(values["controller"]))


def felt_summary(stage: Stage) -> str:
    """The impedance the simulated hand felt per axis ("" without a hand)."""
    plant = stage.plant
    if plant.hand is None:
        return ""
    mode = stage.controller if stage.controller != "none" else "no controller"
    lines = [
        f"felt by the hand ({plant.hand.motion.name}, grip {plant.hand.coupling.label}; {mode}):",
        f"{'axis':<5}{'mass':>10}{'damping':>15}{'misfit':>8}{'peak force':>13}{'peak torque':>14}",
    ]
    for axis in plant.axes:
        fit = plant.felt_impedance(axis)
        if fit is None:
            lines.append(f"{axis:<5}   (too little motion to fit)")
            continue
        misfit = 100 * fit.fit_residual / max(fit.rms_force, 1e-12)
        lines.append(
            f"{axis:<5}{fit.mass:>7.1f} kg{fit.damping:>9.0f} N s/m{misfit:>6.0f} %"
            f"{fit.peak_force:>11.1f} N{fit.peak_torque:>10.3f} N m"
        )
    lines.append(
        "misfit: RMS of the hand force the mass-damper fit leaves unexplained, % of its RMS "
        "(the loop is no pure mass and damper: the spring, saturation, quantization)"
    )
    return "\n".join(lines)


#: The stage's own parameters (a parameter file given to the process reaches every node).
SETTINGS = (
    Setting("axes", ["x", "y"], "axes", dynamic_typing=True),
    Setting("rate_hz", 1000.0, "sample rate of the whole stage, Hz"),
    Setting("duration_s", 10.0, "run time, s (0: until Ctrl-C)"),
    Setting(
        "controller",
        "none",
        "zero-force control of the motors (instead of the drive)",
        choices=("none", "spring", "estimate"),
    ),
    Setting(
        "profile",
        "auto",
        "scripted external force (auto: thesis, none with a controller or a hand)",
        choices=("auto", *PROFILES),
    ),
    Setting("profile_period_s", 0.0, "repeat the profile with this period, s (0: once)"),
    Setting(
        "observer",
        "kalman",
        "observer the drivers estimate with",
        choices=STREAMING_OBSERVERS,
        note=OFFLINE_ONLY,
    ),
    Setting(
        "hand",
        "auto",
        f"simulated hand's motion (auto: none, {AUTO_HAND} with a controller)",
        choices=("auto", "none", *(m.name for m in HAND_MOTIONS)),
    ),
    Setting("hand_stiffness", 2000.0, "the hand's grip stiffness, N/m"),
    Setting("hand_damping", 50.0, "the hand's grip damping, N s/m"),
    Setting("drive", True, "drive the motors (the thesis's 2 A at 8 Hz; off with a controller)"),
    Setting("print_period_s", 0.75, "live view period, s"),
    *PLANT_SETTINGS,
    *(s for s in SIM_PLANT_SETTINGS if s.name in ("fault", "fault_axis", "fault_at_s")),
)


class StageSettings(Node):
    """Holds the stage executable's own parameters (so --ros-args -p works for them)."""

    def __init__(self) -> None:
        super().__init__("stage")
        declare_settings(self, SETTINGS)
        reject_unknown_overrides(self, parameter_names())

    def values(self) -> dict[str, Any]:
        """The parameter values, checked (axes, rate, print period and durations)."""
        values = {name: p.value for name, p in self.get_parameters_by_prefix("").items()}
        values["axes"] = axis_list(values["axes"])
        for name in ("rate_hz", "print_period_s"):
            values[name] = number(values[name], name, positive=True)
        values["duration_s"] = number(values["duration_s"], "duration_s", minimum=0.0)
        values["profile_period_s"] = number(
            values["profile_period_s"], "profile_period_s", minimum=0.0
        )
        return values


def main(argv: list[str] | None = None) -> int:
    """The ``stage`` executable: ``--help``, or the stage run (live view, then the summary).

    Returns the exit status.
    """
    argv = list(sys.argv if argv is None else argv)
    if wants_help(argv):
        print_help("stage", SUMMARY, help_rows(SETTINGS))
        return 0
    parts: dict[str, Any] = {}

    def build(nodes: list[Node]) -> None:
        settings = StageSettings()
        nodes.append(settings)
        values = settings.values()
        stage = build_stage(values)
        # drivers first: at the end they are destroyed first, and their last act is zero current
        nodes[:0] = stage.drivers
        nodes.extend(n for n in stage.nodes if n not in stage.drivers)
        view = LiveView(list(values["axes"]), float(values["print_period_s"]))
        nodes.append(view)
        stage.plant.listeners.append(view.on_truth)
        for driver in stage.drivers:
            if driver.estimation is not None:
                driver.estimation.listeners.append(view.on_estimate)
        duration = float(values["duration_s"])
        parts.update(
            stage=stage, view=view, end=time.monotonic() + duration if duration > 0 else math.inf
        )
        shown = resolved(values)
        motors = (
            f"{shown['controller']} zero-force control, hand '{shown['hand']}'"
            if shown["controller"] != "none"
            else f"motor drive {'on' if shown['drive'] else 'off'}"
        )
        print(
            f"stage: axes {', '.join(shown['axes'])} at {shown['rate_hz']:g} Hz, external force "
            f"'{shown['profile']}', {motors}, observer {shown['observer']}; "
            f"{'Ctrl-C to stop' if duration <= 0 else f'{duration:g} s'}",
            flush=True,
        )

    def finish() -> None:
        stage, view = parts.get("stage"), parts.get("view")
        if stage is None or view is None:
            return
        estimated = {d.axis: d.estimation.stats.accepted for d in stage.drivers if d.estimation}
        print(view.summary(estimated, stage.plant.samples), flush=True)
        felt = felt_summary(stage)
        if felt:
            print(felt, flush=True)
        simulated, wall = stage.plant.simulated_s, stage.plant.wall_s
        print(
            f"simulated {simulated:.2f} s in {wall:.2f} s of wall time "
            f"({100 * simulated / max(wall, 1e-9):.0f} % of real time)",
            flush=True,
        )

    return spin(
        build, argv, until=lambda: time.monotonic() > parts.get("end", math.inf), finish=finish
    )


if __name__ == "__main__":
    sys.exit(main())
