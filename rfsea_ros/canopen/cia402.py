"""The CiA 402 drive profile: the power state machine, its statusword and controlword, error codes.

Pure functions and tables, no bus: the backend uses them to drive a drive
to OPERATION ENABLED and to name what went wrong; the simulated drive uses
the same tables to behave as one.  References: CiA 402-2 (the state machine,
statusword 0x6041 and controlword 0x6040 bit patterns) and CiA 301 (the
emergency error codes, 0x603F and EMCY).
"""

from __future__ import annotations

import enum

#: Profile number in the low 16 bits of the device type (0x1000) of a CiA 402 drive.
DRIVE_PROFILE = 402

#: Mode of operation (0x6060) "cyclic synchronous torque".
CYCLIC_SYNCHRONOUS_TORQUE = 10

#: Statusword bits.
STATUS_FAULT = 0x0008
STATUS_VOLTAGE_ENABLED = 0x0010
STATUS_QUICK_STOP = 0x0020  # 1: quick stop NOT active
STATUS_WARNING = 0x0080
STATUS_REMOTE = 0x0200

#: Controlword commands (bits 0-3 and 7).
DISABLE_VOLTAGE = 0x0000
QUICK_STOP = 0x0002
SHUTDOWN = 0x0006
SWITCH_ON = 0x0007
DISABLE_OPERATION = 0x0007
ENABLE_OPERATION = 0x000F
FAULT_RESET = 0x0080


class State(enum.Enum):
    """The power states of a CiA 402 drive, with their statusword mask and pattern."""

    NOT_READY_TO_SWITCH_ON = (0x4F, 0x00)
    SWITCH_ON_DISABLED = (0x4F, 0x40)
    READY_TO_SWITCH_ON = (0x6F, 0x21)
    SWITCHED_ON = (0x6F, 0x23)
    OPERATION_ENABLED = (0x6F, 0x27)
    QUICK_STOP_ACTIVE = (0x6F, 0x07)
    FAULT_REACTION_ACTIVE = (0x4F, 0x0F)
    FAULT = (0x4F, 0x08)

    @property
    def label(self) -> str:
        """The state as the profile writes it ("SWITCH ON DISABLED")."""
        return self.name.replace("_", " ")


class UnknownState(ValueError):
    """A statusword whose low bits match no CiA 402 state."""


def state_of(statusword: int) -> State:
    """The power state a statusword (0x6041) reports; UnknownState if none matches."""
    for state in State:
        mask, pattern = state.value
        if statusword & mask == pattern:
            return state
    raise UnknownState(f"statusword 0x{statusword:04X} matches no CiA 402 state")


def statusword_of(state: State, *, voltage: bool = True, warning: bool = False) -> int:
    """The statusword a drive in ``state`` reports (remote bit set, as under CANopen control)."""
    word = state.value[1] | STATUS_REMOTE
    if voltage and state is not State.NOT_READY_TO_SWITCH_ON:
        word |= STATUS_VOLTAGE_ENABLED
    if warning:
        word |= STATUS_WARNING
    return word


class Target(enum.Enum):
    """Where the master wants the drive: powered off, ready, or enabled."""

    DISABLED = State.SWITCH_ON_DISABLED
    READY = State.READY_TO_SWITCH_ON
    ENABLED = State.OPERATION_ENABLED


def controlword_toward(
    state: State, target: Target, *, fault_reset: bool = False, previous: int = 0
) -> int:
    """The controlword that moves a drive in ``state`` one step toward ``target``.

    A drive in FAULT leaves it only on a rising edge of bit 7 (fault reset),
    sent only when ``fault_reset`` is asked: the bit is set if it was clear in
    ``previous`` and held while the drive stays in FAULT, so that one edge
    reaches it.  A fault is never reset by this function otherwise.
    """
    if state is State.FAULT:
        return FAULT_RESET if fault_reset else DISABLE_VOLTAGE
    if state in (State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
        return DISABLE_VOLTAGE  # the drive moves on by itself
    if target is Target.DISABLED or state is State.QUICK_STOP_ACTIVE:
        return DISABLE_VOLTAGE
    if target is Target.READY:
        return SHUTDOWN
    # toward OPERATION ENABLED: shutdown, switch on, enable operation
    if state is State.SWITCH_ON_DISABLED:
        return SHUTDOWN
    if state is State.READY_TO_SWITCH_ON:
        return SWITCH_ON
    return ENABLE_OPERATION


class Command(enum.Enum):
    """What a controlword asks of the state machine (CiA 402-2, table of device control)."""

    SHUTDOWN = enum.auto()
    SWITCH_ON = enum.auto()
    ENABLE_OPERATION = enum.auto()
    DISABLE_VOLTAGE = enum.auto()
    QUICK_STOP = enum.auto()


def command_of(controlword: int) -> Command:
    """The device-control command in a controlword's bits 0-3 (bit 7 aside)."""
    if controlword & 0x02 == 0:
        return Command.DISABLE_VOLTAGE
    if controlword & 0x06 == 0x02:
        return Command.QUICK_STOP
    if controlword & 0x07 == 0x06:
        return Command.SHUTDOWN
    if controlword & 0x0F == 0x07:
        return Command.SWITCH_ON
    return Command.ENABLE_OPERATION


def next_state(state: State, controlword: int, previous_controlword: int, *, fault: bool) -> State:
    """The drive's state after it receives ``controlword`` (the drive side of the machine).

    ``fault`` is whether a fault cause is present: it sends any state to
    FAULT (through FAULT REACTION ACTIVE), and a fault reset edge leaves
    FAULT only once the cause is gone.
    """
    if state is State.FAULT_REACTION_ACTIVE:
        return State.FAULT
    if fault and state is not State.FAULT:
        return State.FAULT_REACTION_ACTIVE
    if state is State.FAULT:
        edge = bool(controlword & FAULT_RESET) and not previous_controlword & FAULT_RESET
        return State.SWITCH_ON_DISABLED if edge and not fault else State.FAULT
    if state is State.NOT_READY_TO_SWITCH_ON:
        return State.SWITCH_ON_DISABLED
    command = command_of(controlword)
    if command is Command.DISABLE_VOLTAGE:
        return State.SWITCH_ON_DISABLED
    if command is Command.QUICK_STOP:
        if state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            return State.QUICK_STOP_ACTIVE
        return State.SWITCH_ON_DISABLED
    if state is State.QUICK_STOP_ACTIVE:
        return state  # left only through disable voltage
    if command is Command.SHUTDOWN:
        return State.READY_TO_SWITCH_ON
    if command is Command.SWITCH_ON:
        if state is State.SWITCH_ON_DISABLED:
            return state
        return State.SWITCHED_ON
    # enable operation
    if state in (State.SWITCHED_ON, State.OPERATION_ENABLED, State.READY_TO_SWITCH_ON):
        return State.OPERATION_ENABLED
    return state


#: The emergency error codes (0x603F, EMCY) a CiA 402 drive commonly reports (CiA 301, 402).
ERROR_CODES: dict[int, str] = {
    0x0000: "no error",
    0x1000: "generic error",
    0x2310: "continuous over current",
    0x2320: "short circuit at the motor side",
    0x2330: "earth leakage",
    0x3110: "mains over voltage",
    0x3210: "DC link over voltage",
    0x3220: "DC link under voltage",
    0x4210: "excess temperature of the device",
    0x4310: "excess temperature of the drive",
    0x5113: "internal supply voltage too low",
    0x5530: "data storage (EEPROM) error",
    0x6010: "software reset (watchdog)",
    0x6320: "parameter error",
    0x7121: "motor blocked",
    0x7305: "incremental sensor 1 fault",
    0x7306: "incremental sensor 2 fault",
    0x7500: "communication error",
    0x8110: "CAN overrun (objects lost)",
    0x8120: "CAN in error passive mode",
    0x8130: "life guard or heartbeat error",
    0x8140: "recovered from bus off",
    0x8210: "PDO not processed due to length error",
    0x8250: "RPDO timeout",
    0x8611: "following error",
    0x8612: "reference limit",
    0xFF00: "device specific",
}

#: The classes of error codes by their high bits, for codes not in :data:`ERROR_CODES`.
ERROR_CLASSES: tuple[tuple[int, int, str], ...] = (
    (0x2000, 0xF000, "current"),
    (0x3000, 0xF000, "voltage"),
    (0x4000, 0xF000, "temperature"),
    (0x5000, 0xFF00, "device hardware"),
    (0x6000, 0xF000, "device software"),
    (0x7000, 0xFF00, "additional modules"),
    (0x8000, 0xF000, "monitoring"),
    (0x9000, 0xFF00, "external error"),
    (0xF000, 0xFF00, "additional functions"),
    (0xFF00, 0xFF00, "device specific"),
)


def describe_error(code: int) -> str:
    """An error code with its meaning: ``"0x7500 communication error"``."""
    text = ERROR_CODES.get(code)
    if text is None:
        text = next(
            (
                f"{name} (class 0x{cls:04X})"
                for cls, mask, name in ERROR_CLASSES
                if code & mask == cls
            ),
            "unknown error code",
        )
    return f"0x{code:04X} {text}"
