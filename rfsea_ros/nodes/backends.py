"""The hardware side of one actuator axis, as the driver sees it.

A backend reads the two encoders and the actual motor current, and takes a
motor-current command.  Units: encoder **counts** (integers), motor current in
**amperes**, stamps in **nanoseconds** of the node's clock.  The driver turns
these into SI through :class:`rfsea_core.hardware.EncoderGeometry` and the
torque constant; a backend does no physics.

To add your stage's bus (EtherCAT, CAN, serial), subclass
:class:`ActuatorBackend` and select it with the driver's ``backend``
parameter as ``"your_package.module:YourBackend"``; nothing else changes.
A backend gets the driver's :class:`rfsea_ros.ros.dataloop.DataLoop`: poll the
bus from it (``loop.every(period_s, poll)``) or subscribe through it, and
call ``on_reading`` once per hardware sample from there (or from a thread
of the bus library's: the driver's data path is thread-safe).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from typing import Any, Callable, Mapping, NamedTuple

from rfsea_core.errors import ParameterError

HW_NAMESPACE = "/stage/{axis}/hw"


def encoders_topic(axis: str) -> str:
    """sensor_msgs/JointState: the encoder counts and motor current of one axis.

    Name [a_motor_encoder, a_spring_encoder], position = counts, effort[0] = actual motor
    current [A] applied from this stamp on.
    """
    return HW_NAMESPACE.format(axis=axis) + "/encoders"


def current_command_topic(axis: str) -> str:
    """std_msgs/Float64: motor current command, A."""
    return HW_NAMESPACE.format(axis=axis) + "/current_command"


def encoder_names(axis: str) -> list[str]:
    """``[a_motor_encoder, a_spring_encoder]``: the joints of one axis's encoder JointState."""
    return [f"{axis}_motor_encoder", f"{axis}_spring_encoder"]


class EncoderReading(NamedTuple):
    """One hardware sample of one axis."""

    stamp_ns: int  # when the encoders were latched
    motor_counts: float  # motor encoder, counts (whole numbers from a real encoder)
    spring_counts: float  # spring encoder, counts
    motor_current: float  # actual motor current applied from this stamp on, A


class ActuatorBackend(ABC):
    """Hardware access of one axis, driven from the driver's data loop."""

    #: How the driver's log names this backend.
    description = "custom"

    @abstractmethod
    def open(self, loop: Any, axis: str, on_reading: Callable[[EncoderReading], None]) -> None:
        """Start delivering readings to ``on_reading`` (one call per hardware sample).

        ``loop`` is the driver's :class:`rfsea_ros.ros.dataloop.DataLoop` (not yet
        started): add periodic polls or subscriptions to it here.
        """

    @abstractmethod
    def write_current(self, amperes: float) -> None:
        """Command the motor current, A (already limited by the driver)."""

    @abstractmethod
    def close(self) -> None:
        """Stop readings; leave the motor unpowered."""

    def enable(self) -> None:
        """Power the motor for torque commands (the driver's activate); RfseaError if it cannot."""

    def disable(self) -> None:
        """Unpower the motor (the driver's deactivate); readings go on."""

    def fault(self) -> str | None:
        """None while healthy; otherwise the latched fault, naming its cause.

        The driver polls it on every sample and on its watchdog timer and writes
        zero current while it is not None.
        """
        return None

    def reset_fault(self) -> bool:
        """Start a non-blocking fault reset; True once the motor is enabled again."""
        return self.fault() is None


class SimulatedBackend(ActuatorBackend):
    """The simulated plant (node ``sim_plant``), reached over its ``/stage/<a>/hw/`` topics."""

    description = "sim (sim_plant over /stage/<a>/hw/)"

    def __init__(self) -> None:
        self._publisher: Any = None
        self._open = False

    def open(self, loop: Any, axis: str, on_reading: Callable[[EncoderReading], None]) -> None:
        """Subscribe to the plant's encoders and publish current commands, through ``loop``.

        A malformed encoder message is dropped with a (throttled) warning.
        """
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64

        from rfsea_core.errors import SampleRejected

        from ..ros.cdr import decode_joint_state
        from ..ros.transport import command_qos, sensor_qos

        logger = loop.owner.get_logger()

        def receive(data: bytes) -> None:
            try:
                stamp, _, position, effort = decode_joint_state(data)
                reading = EncoderReading(
                    stamp, position[0], position[1], effort[0] if effort else 0.0
                )
            except (SampleRejected, IndexError, ValueError, OverflowError):
                logger.warning(
                    f"axis {axis}: malformed encoder message dropped", throttle_duration_sec=1.0
                )
                return
            on_reading(reading)

        self._publisher = loop.publisher(Float64, current_command_topic(axis), command_qos())
        loop.subscribe(JointState, encoders_topic(axis), receive, sensor_qos())
        self._open = True

    def write_current(self, amperes: float) -> None:
        """Publish the current command, A (while open)."""
        if self._open:
            from ..ros.cdr import encode_float64

            self._publisher.publish(encode_float64(float(amperes)))

    def close(self) -> None:
        """Zero current; the subscription and the publisher go with the driver's data loop."""
        if self._open:
            self.write_current(0.0)
            self._open = False


class InProcessPlantBackend(ActuatorBackend):
    """A ``SimPlant`` node in the same process: readings and currents by direct call.

    What the one-process ``stage`` gives its drivers: the plant steps, hands
    each reading to the driver, and takes the driver's current command, with
    no DDS hop in between (as a fieldbus master and its drives).
    """

    description = "sim (sim_plant in this process)"

    def __init__(self, plant: Any) -> None:
        self._plant = plant
        self._axis: str | None = None

    def clock_s(self) -> float:
        """The plant's simulated time, s: the clock of the driver's stall and burst checks.

        A stall of this process stalls the physics too (no sample is late then),
        while readings held back as the plant steps on are late by this clock.
        """
        return float(self._plant.simulated_s)

    def open(self, loop: Any, axis: str, on_reading: Callable[[EncoderReading], None]) -> None:
        """Connect to the plant's axis, which then hands each reading to ``on_reading``."""
        self._plant.connect(axis, on_reading)
        self._axis = axis

    def write_current(self, amperes: float) -> None:
        """Hand the current command to the plant, A (while connected)."""
        if self._axis is not None:
            self._plant.command_current(self._axis, float(amperes))

    def close(self) -> None:
        """Zero current and disconnect from the plant."""
        if self._axis is not None:
            self._plant.command_current(self._axis, 0.0)
            self._plant.disconnect(self._axis)
            self._axis = None


#: Registered backends: a class, or ``"package.module:ClassName"`` imported only when selected
#: (the CANopen backend needs python-canopen and python-can, which the simulation does not).
BACKENDS: dict[str, type[ActuatorBackend] | str] = {
    "sim": SimulatedBackend,
    "canopen": "rfsea_ros.canopen.backend:CanopenBackend",
}


def make_backend(name: str, values: Mapping[str, Any] | None = None) -> ActuatorBackend:
    """A backend by registered name or ``"package.module:ClassName"``.

    ``values`` are the driver's parameter values: a backend whose constructor
    takes an argument gets them (the CANopen backend reads its ``canopen.*``
    settings there); one without (the simulated backend) ignores them.
    """
    cls = backend_class(name)
    if _takes_values(cls):
        return cls(dict(values or {}))  # type: ignore[call-arg]
    return cls()


def _takes_values(cls: type[ActuatorBackend]) -> bool:
    import inspect

    parameters = list(inspect.signature(cls.__init__).parameters.values())[1:]
    return any(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) for p in parameters)


def backend_class(name: str) -> type[ActuatorBackend]:
    """The backend class of a registered name or ``"package.module:ClassName"``.

    ParameterError (naming the ``backend`` parameter) if there is none such.
    """
    registered = BACKENDS.get(name)
    if isinstance(registered, type):
        return registered
    module_name, _, class_name = (registered or name).partition(":")
    if not class_name:
        raise ParameterError(
            f"parameter 'backend': unknown backend {name!r}; use one of "
            f"{', '.join(BACKENDS)} or 'package.module:ClassName'"
        )
    try:
        cls = getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError) as err:
        raise ParameterError(f"parameter 'backend': cannot load {name!r}: {err}") from None
    if not (isinstance(cls, type) and issubclass(cls, ActuatorBackend)):
        raise ParameterError(f"parameter 'backend': {name!r} is not an ActuatorBackend")
    return cls
