"""zero_force_controller: zero-force (zero-impedance) control of the axes it is given.

Reads ``/stage/<a>/joint_states`` and publishes ``/stage/<a>/torque_command`` (N m)
for each axis, with ``mode:=spring`` (the thesis: DOB + PD on Ks x_s) or
``mode:=estimate`` (the spring also takes over part of the load's own inertia
and damping, from the estimated reaction; see ``rfsea_core.control``).  It
starts disabled: ``/stage/zero_force/enable`` (std_srvs/SetBool) enables and
disables it (``start_enabled:=true`` enables it from the start, as the
``stage`` and the launch file do when asked for a controller).  While
disabled nothing is published (another torque source may run) and the
controllers listen, tracking the torque the drivers report, so that enabling
is bumpless.

A sample the controller refuses (stamps not increasing, a non-finite or
impossible reading, a spring step no spring makes) gets no command: the
driver's command watchdog then sees the commands stop.  When an enabled
axis has had no accepted sample for ``stale_timeout_s`` (steady clock),
whether its joint states stopped or keep coming refused, it publishes one
zero torque command and its diagnostics go ERROR ("samples refused: <why>"
or "joint states stale"); once samples are accepted again it engages again,
bumplessly.

It follows each driver's safety state on ``/stage/<a>/safety``
(``inactive``, ``active`` or ``stopped``, transient local): whenever an
axis's state changes it engages again, ramping in from the torque the
driver reports, and while an axis is ``stopped`` or ``inactive`` it
publishes no commands for it (the diagnostics say so).  An axis whose
driver publishes no safety state is commanded as before, with a warning in
the diagnostics.

Gains are checked by building the controllers and their nominal closed loops
with every hand grip first: an unstable design is refused with the reason.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import fields
from typing import Any

from rclpy.node import Node

from rfsea_core.control import (
    MODE_DEFAULTS,
    SETTING_DOCS,
    ControllerSettings,
    ZeroForceController,
    controller_settings,
    make_controller,
)
from rfsea_core.errors import InputError, ParameterError, SampleRejected
from rfsea_core.interaction import HAND_COUPLINGS, closed_loop, is_stable
from rfsea_core.observers import check_sample

from ..contract import joint_states_topic, torque_command_topic
from ..ros.cdr import JointStateDecoder, encode_float64
from ..ros.dataloop import DataLoop
from ..ros.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher, diagnostic_status
from ..ros.executable import node_main
from ..ros.parameters import (
    Setting,
    axis_help_rows,
    axis_list,
    axis_params,
    current_values,
    declare_axis_parameters,
    declare_settings,
    drive_limits,
    help_rows,
    number,
    reject_unknown_overrides,
)
from ..ros.safety_status import ACTIVE, STOPPED, safety_qos, safety_topic, state_of
from ..ros.transport import command_qos, sensor_qos
from . import parameter_names

SUMMARY = __doc__.split("\n\n", 1)[1]

#: Controller settings the node takes as parameters (the torque limit comes from the drive's).
GAIN_NAMES = tuple(f.name for f in fields(ControllerSettings) if f.name not in ("torque_limit",))


def _gain_settings() -> tuple[Setting, ...]:
    """One parameter per controller setting; the default shown is the spring mode's."""
    spring = controller_settings("spring")
    settings = []
    for name in GAIN_NAMES:
        text = SETTING_DOCS[name]
        estimate_default = MODE_DEFAULTS["estimate"].get(name)
        if estimate_default is not None:
            text += f"; estimate mode's default {estimate_default:g}"
        settings.append(Setting(name, float(getattr(spring, name)), text))
    return tuple(settings)


#: The node's own parameters.
NODE_SETTINGS = (
    Setting("axes", ["x", "y"], "axes to control", dynamic_typing=True),
    Setting("mode", "spring", "spring (thesis) or estimate", choices=("spring", "estimate")),
    Setting("sample_interval_s", 1e-3, "nominal interval of the joint states, s"),
    Setting("start_enabled", False, "publish torque commands from the start"),
    Setting(
        "stale_timeout_s",
        0.05,
        "no accepted sample for this long (steady clock; joint states stopped or refused): "
        "one zero torque command, ERROR, s",
    ),
    Setting("diagnostics_period_s", 1.0, "diagnostics period, s"),
)

#: The controller's gains and settings, declared with the chosen mode's defaults.
GAIN_SETTINGS = _gain_settings()

#: Every parameter of the node (with the per-axis Table 1 and drive-limit blocks on top).
SETTINGS = NODE_SETTINGS + GAIN_SETTINGS

#: Command delays (samples) the design check covers: the separate-process graph's loop
#: delay is 2 samples (94 %) to 3 (``scripts/measure_loop_delay.py``).
CHECKED_DELAYS = (2, 3)


def checked_controller(
    mode: str, values: dict[str, Any], axis: str, dt: float, overrides: dict[str, float]
) -> ZeroForceController:
    """The axis's controller, refused (ParameterError) if a nominal loop is unstable."""
    params = axis_params(values, axis)
    limit = drive_limits(values, axis).max_torque(params.torque_constant)
    controller = make_controller(mode, params, dt, torque_limit=limit, **overrides)
    for coupling in HAND_COUPLINGS:
        for delay in CHECKED_DELAYS:
            if not is_stable(closed_loop(controller, params, coupling, delay), coupled=True):
                raise ParameterError(
                    f"the {mode} design of axis {axis} is unstable with a hand of "
                    f"{coupling.label} and {delay} ms of command delay: lower the gains "
                    "(rfsea design shows the figures)"
                )
    return controller


def refusal_reason(sample: Any, last_accepted_stamp_ns: int | None) -> str:
    """Why the controller refused ``sample`` (a JointSample), in the order it checks.

    The controller says only that it refused (``status.rejected``); its checks
    are a reading it cannot use, a stamp not after the last accepted one, and
    the spring-step gate, in this order.
    """
    try:
        check_sample(sample.motor_angle, sample.spring_deformation, sample.motor_torque)
    except SampleRejected as err:
        return str(err)
    if last_accepted_stamp_ns is not None and sample.stamp_ns <= last_accepted_stamp_ns:
        return (
            "stamps not increasing (stamp "
            f"{(sample.stamp_ns - last_accepted_stamp_ns) * 1e-9:+.6f} s from the last accepted)"
        )
    return "gated: the spring force stepped further than any spring moves in one sample"


class ZeroForceControllerNode(Node):
    """The ``zero_force_controller`` node; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("zero_force_controller", **kwargs)
        declare_settings(self, NODE_SETTINGS)
        self.mode = str(self.get_parameter("mode").value)
        declare_settings(self, GAIN_SETTINGS, defaults=MODE_DEFAULTS[self.mode])
        self.axes = axis_list(self.get_parameter("axes").value)
        for axis in self.axes:
            declare_axis_parameters(self, axis, limits=True)
        reject_unknown_overrides(self, parameter_names())
        values = current_values(self)
        dt = number(values["sample_interval_s"], "sample_interval_s", positive=True)
        overrides = {name: number(values[name], name) for name in GAIN_NAMES}
        self.controllers = {
            axis: checked_controller(self.mode, values, axis, dt, overrides) for axis in self.axes
        }
        self.stale_timeout_s = number(values["stale_timeout_s"], "stale_timeout_s", positive=True)
        self._enabled = bool(values["start_enabled"])
        self._engage: set[str] = set(self.axes) if self._enabled else set()
        self._accepted_at = {a: time.monotonic() for a in self.axes}
        self._accepted_stamp: dict[str, int | None] = {a: None for a in self.axes}
        # why the latest sample was refused (None once one is accepted), and the last reason seen
        self._refused_why: dict[str, str | None] = {a: None for a in self.axes}
        self._last_refusal = {a: "" for a in self.axes}
        self._refused = {a: 0 for a in self.axes}
        self._driver_state: dict[str, tuple[str, str] | None] = {a: None for a in self.axes}
        self._stale: set[str] = set()
        self._commanding: set[str] = set()  # axes with a command out since enabled
        self._stale_events = {a: 0 for a in self.axes}
        self._lock = threading.Lock()
        self._last_torque: dict[str, float | None] = {a: None for a in self.axes}
        self._received = {a: 0 for a in self.axes}
        self._published = {a: 0 for a in self.axes}
        self._bad = {a: 0 for a in self.axes}
        self._fallbacks_seen = {a: 0 for a in self.axes}

        self.loop = loop = DataLoop(self)
        from diagnostic_msgs.msg import DiagnosticStatus
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import SetBool

        self._pubs = {
            a: loop.publisher(Float64, torque_command_topic(a), command_qos()) for a in self.axes
        }
        for axis in self.axes:
            decode = JointStateDecoder(axis).decode
            loop.subscribe(
                JointState,
                joint_states_topic(axis),
                lambda raw, a=axis, d=decode: self._on_joint_state(a, d, raw),
                sensor_qos(),
            )
        loop.every(min(self.stale_timeout_s / 4, 0.01), self._check_stale)
        for axis in self.axes:
            self.create_subscription(
                DiagnosticStatus,
                safety_topic(axis),
                lambda msg, a=axis: self._on_safety(a, msg),
                safety_qos(),
            )
        self.create_service(SetBool, "/stage/zero_force/enable", self._on_enable)
        self._diagnostics = DiagnosticsPublisher(self)
        period = number(values["diagnostics_period_s"], "diagnostics_period_s", positive=True)
        self.create_timer(period, self._publish_diagnostics)
        loop.start()  # last: its thread calls into everything set up above
        state = "enabled" if self._enabled else "disabled: call /stage/zero_force/enable"
        self.get_logger().info(
            f"{self.mode} zero-force control of axes {', '.join(self.axes)}, {state}"
        )

    @property
    def enabled(self) -> bool:
        """Whether torque commands are published."""
        return self._enabled

    def accepted_stamp_ns(self, axis: str) -> int | None:
        """The stamp of the axis's last sample the controller accepted, ns; None before any."""
        return self._accepted_stamp[axis]

    def driver_state(self, axis: str) -> tuple[str, str] | None:
        """(state, cause) of the axis's driver from ``/stage/<a>/safety``; None before any."""
        with self._lock:
            return self._driver_state[axis]

    def destroy_node(self) -> None:
        """Destroy the data loop (its thread and companion node), then the node."""
        self.loop.destroy()
        super().destroy_node()

    # -- the data path (the loop's thread) -----------------------------------------
    def _on_joint_state(self, axis: str, decode: Any, raw: bytes) -> None:
        try:
            sample = decode(raw)
        except SampleRejected as err:
            self._bad[axis] += 1
            self._note_refused(axis, str(err))
            return
        self._received[axis] += 1
        controller = self.controllers[axis]
        with self._lock:
            enabled = self._enabled
            # after a zero command, or a change of the driver's state: start from the reported
            # torque again (harmless on samples refused meanwhile: they leave the ramp alone)
            engage = axis in self._engage or axis in self._stale
            self._engage.discard(axis)
            state = self._driver_state[axis]
        if engage:
            controller.engage()
        # the torque applied since the previous sample is what the driver reported then
        applied = self._last_torque[axis]
        self._last_torque[axis] = sample.motor_torque
        rejected = controller.status.rejected
        torque = controller.update(
            sample.motor_angle,
            sample.spring_deformation,
            stamp_ns=sample.stamp_ns,
            tau_applied=applied,
        )
        if controller.status.rejected != rejected:  # refused: no command (the watchdog sees it)
            self._note_refused(axis, refusal_reason(sample, self._accepted_stamp[axis]))
            return
        self._accepted_stamp[axis] = sample.stamp_ns
        with self._lock:
            self._accepted_at[axis] = time.monotonic()
            self._refused_why[axis] = None
            if axis in self._stale:  # accepted samples are back after a zero command
                self._stale.discard(axis)
                self.get_logger().warning(f"samples of axis {axis} accepted again: engaging")
            commanding = enabled and (state is None or state[0] == ACTIVE)
            if commanding:
                self._commanding.add(axis)
            else:
                self._commanding.discard(axis)
        if commanding:
            self._pubs[axis].publish(encode_float64(torque))
            self._published[axis] += 1

    def _note_refused(self, axis: str, why: str) -> None:
        with self._lock:
            self._refused[axis] += 1
            self._refused_why[axis] = self._last_refusal[axis] = why

    def _check_stale(self) -> None:
        now = time.monotonic()
        for axis in self.axes:
            with self._lock:
                if now - self._accepted_at[axis] <= self.stale_timeout_s:
                    continue
                if axis not in self._commanding or not self._enabled:
                    continue
                self._commanding.discard(axis)
                self._stale.add(axis)
                why = self._refused_why[axis]
            self._pubs[axis].publish(encode_float64(0.0))
            self._stale_events[axis] += 1
            what = "joint states stale" if why is None else f"samples refused: {why}"
            self.get_logger().error(
                f"axis {axis}: {what}; no accepted sample for {self.stale_timeout_s:g} s: "
                "zero torque commanded"
            )

    def _on_safety(self, axis: str, msg: Any) -> None:
        """The axis's driver changed its safety state (or repeated it): engage on a change."""
        try:
            state = state_of(msg)
        except InputError as err:  # not commanded on a state it cannot read
            state = (STOPPED, f"unreadable safety status: {err}")
        with self._lock:
            previous, self._driver_state[axis] = self._driver_state[axis], state
            if previous is not None and previous[0] == state[0]:
                return
            self._engage.add(axis)
            if state[0] != ACTIVE:
                self._commanding.discard(axis)
        cause = f" ({state[1]})" if state[1] else ""
        self.get_logger().info(
            f"driver of axis {axis} {state[0]}{cause}: "
            + ("engaging from the torque it reports" if state[0] == ACTIVE else "no commands")
        )

    # -- services and diagnostics (the executor) -----------------------------------
    def _on_enable(self, request: Any, response: Any) -> Any:
        with self._lock:
            was = self._enabled
            self._enabled = bool(request.data)
            if self._enabled and not was:
                self._engage = set(self.axes)
            if not self._enabled:
                self._commanding.clear()
        state = "enabled" if request.data else "disabled"
        response.success = True
        response.message = f"zero-force control {state} ({self.mode}, axes {', '.join(self.axes)})"
        self.get_logger().info(response.message)
        return response

    def _publish_diagnostics(self) -> None:
        statuses = []
        for axis, controller in self.controllers.items():
            status = controller.status
            received, self._received[axis] = self._received[axis], 0
            published, self._published[axis] = self._published[axis], 0
            new_fallbacks = status.fallbacks - self._fallbacks_seen[axis]
            self._fallbacks_seen[axis] = status.fallbacks
            with self._lock:
                refused, self._refused[axis] = self._refused[axis], 0
                why, stale = self._refused_why[axis], axis in self._stale
                last_refusal = self._last_refusal[axis]
                driver = self._driver_state[axis]
            level, message = OK, ("enabled" if self._enabled else "disabled (listening)")
            if self._enabled and stale:
                what = "joint states stale" if why is None else f"samples refused: {why}"
                level, message = ERROR, f"{what}: zero torque commanded"
            elif self._enabled and driver is not None and driver[0] != ACTIVE:
                cause = f" ({driver[1]})" if driver[1] else ""
                level = WARN if driver[0] == STOPPED else OK
                message = f"driver {driver[0]}{cause}: no commands"
            elif self._enabled and received == 0:
                level, message = WARN, "enabled, but no joint states"
            elif self._enabled and refused:
                level = WARN
                message = f"{refused} samples refused, no command for them (last: {last_refusal})"
            elif self.mode == "estimate" and (new_fallbacks or not status.trusted):
                level, message = WARN, "estimate not trusted: the spring loop alone"
            elif self._enabled and driver is None:
                level = WARN
                message = f"no safety state from the driver on {safety_topic(axis)}: commanding"
            statuses.append(
                diagnostic_status(
                    f"rfsea zero_force {axis}",
                    f"rfsea_{axis}",
                    level,
                    message,
                    {
                        "mode": self.mode,
                        "enabled": self._enabled,
                        "driver_state": "unknown" if driver is None else driver[0],
                        "joint_states": received,
                        "refused": refused,
                        "commands": published,
                        "estimate_share": f"{status.estimate_share:.2f}",
                        "fallbacks": status.fallbacks,
                        "rejected": status.rejected + self._bad[axis],
                        "saturated": status.saturated,
                        "stale_events": self._stale_events[axis],
                        "torque_limit": controller.settings.torque_limit,
                        "passivity_energy_j": f"{status.passivity_energy:.4f}",
                        "passivity_dissipated_j": f"{status.passivity_dissipated:.4f}",
                    },
                )
            )
        self._diagnostics.publish(statuses)


def main(argv: list[str] | None = None) -> int:
    """The ``zero_force_controller`` executable: ``--help``, or the node spun until stopped.

    Returns the exit status.
    """
    return node_main(
        "zero_force_controller",
        SUMMARY,
        help_rows(SETTINGS) + axis_help_rows(limits=True),
        ZeroForceControllerNode,
        argv,
    )


if __name__ == "__main__":
    sys.exit(main())
