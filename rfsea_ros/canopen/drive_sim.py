"""A simulated CiA 402 drive on a CAN bus, with a plant behind it.

:class:`SimulatedDrive` is a python-canopen ``LocalNode`` built from the
package's EDS (``config/cia402_drive.eds``) that behaves as a servo drive in
cyclic synchronous torque: the CiA 402 state machine driven by the
controlword of its RPDO, on every SYNC one plant step with the torque it
applied and the TPDOs with the mapping the master wrote over SDO, EMCY on
faults, a heartbeat producer (0x1017) and a heartbeat consumer (0x1016) that
faults and removes the torque when its master goes quiet.

Timing follows a CST drive: a target torque received between two SYNCs is
applied from the next SYNC on, and the TPDO of a SYNC carries the positions
latched at that SYNC and the torque applied from it on.
"""

from __future__ import annotations

import struct
import threading
import time
from typing import Any, Callable, Protocol

from rfsea_core.encoders import EncoderGeometry
from rfsea_core.plant import AxisPlant

from . import cia402
from .pdo import (
    PDO_INVALID,
    RPDO_COMMUNICATION,
    RPDO_MAPPING,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    MappedObject,
    ObjectAddress,
    PdoLayout,
    entry_address,
)
from .settings import default_eds_path

SYNC_COB_ID = 0x80
HEARTBEAT_COB_BASE = 0x700

_SIGNED = {0x2, 0x3, 0x4}  # INTEGER8/16/32

STATUSWORD = ObjectAddress(0x6041)
CONTROLWORD = ObjectAddress(0x6040)
TARGET_TORQUE = ObjectAddress(0x6071)
TORQUE_ACTUAL = ObjectAddress(0x6077)
POSITION_ACTUAL = ObjectAddress(0x6064)
SPRING_POSITION = ObjectAddress(0x60E4, 1)
ERROR_CODE = ObjectAddress(0x603F)
ERROR_REGISTER = ObjectAddress(0x1001)
MODE = ObjectAddress(0x6060)
MODE_DISPLAY = ObjectAddress(0x6061)
MAX_TORQUE = ObjectAddress(0x6072)
RATED_TORQUE = ObjectAddress(0x6076)

#: Objects whose value lives in the simulation (read and written through the OD callbacks).
LIVE_OBJECTS = (
    STATUSWORD,
    CONTROLWORD,
    TARGET_TORQUE,
    TORQUE_ACTUAL,
    POSITION_ACTUAL,
    SPRING_POSITION,
    ERROR_CODE,
    ERROR_REGISTER,
    MODE,
    MODE_DISPLAY,
)


class DrivePlant(Protocol):
    """What is behind the drive: one step per SYNC."""

    def step(self, torque_nm: float) -> tuple[int, int]:
        """Advance one SYNC period under ``torque_nm``; the motor and spring encoders, counts."""


class AxisPlantBehind:
    """An RFSEA axis (:class:`rfsea_core.AxisPlant`) behind a drive, its encoders in counts.

    ``external_force`` gives the force on the load at each step, N.
    """

    def __init__(
        self,
        plant: AxisPlant,
        geometry: EncoderGeometry,
        external_force: Callable[[], float] = lambda: 0.0,
    ) -> None:
        self.plant = plant
        self.geometry = geometry
        self.external_force = external_force
        self.steps = 0

    def step(self, torque_nm: float) -> tuple[int, int]:
        """One plant step; the encoders' counts after it."""
        sample = self.plant.step(torque_nm, self.external_force())
        self.steps += 1
        return self.geometry.to_counts(sample.motor_angle, sample.spring_deformation)


class HeldPlant:
    """Nothing behind the drive: encoders held at zero (the drive's own cost alone)."""

    def step(self, torque_nm: float) -> tuple[int, int]:
        """The encoders, always (0, 0)."""
        return 0, 0


class SimulatedDrive:
    """A CiA 402 drive (node ``node_id``) on ``network`` (a connected ``canopen.Network``).

    It boots into NMT PRE-OPERATIONAL and SWITCH ON DISABLED.  Tests reach
    into it through :meth:`value`, :meth:`inject_fault`, :meth:`clear_fault`
    and the counters; everything else goes over the bus.
    """

    #: How often the heartbeat consumer is checked, s.
    CONSUMER_CHECK_S = 0.01

    def __init__(
        self,
        network: Any,
        node_id: int,
        plant: DrivePlant,
        *,
        eds_file: str | None = None,
        rated_torque_mnm: int | None = None,
    ) -> None:
        import canopen

        self.network = network
        self.plant = plant
        self.node = canopen.LocalNode(node_id, eds_file or str(default_eds_path()))
        self.node_id = node_id
        self._lock = threading.RLock()
        od = self.node.object_dictionary
        self._values: dict[ObjectAddress, int] = {
            address: int(self._od_entry(address).default or 0) for address in LIVE_OBJECTS
        }
        if rated_torque_mnm is not None:
            self.node.sdo[RATED_TORQUE.index].raw = int(rated_torque_mnm)
        self._od = od
        self.state = cia402.State.SWITCH_ON_DISABLED
        self._previous_controlword = 0
        self._fault_present = False  # a cause that a fault reset cannot clear yet
        self._applied_per_mille = 0
        self._rpdo_layouts: dict[int, tuple[PdoLayout, tuple[ObjectAddress, ...]]] = {}
        self._tpdos: list[tuple[int, int, PdoLayout, tuple[ObjectAddress, ...]]] = []
        self._config_dirty = True
        self._rated_nm = 0.0
        self._max_per_mille = 0
        self._consumer: tuple[int, float] | None = None  # (producer id, timeout s)
        self._consumer_subscribed: int | None = None
        self._last_heartbeat: float | None = None
        self.syncs = 0
        self.tpdos_sent = 0
        self.rpdos_received = 0
        self.emcy_sent: list[int] = []
        self.transitions: list[cia402.State] = [self.state]
        self._update_statusword()
        self._refresh_config()
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        network.add_node(self.node)
        network.subscribe(SYNC_COB_ID, self._on_sync)
        for n in range(4):
            network.subscribe(0x200 + 0x100 * n + node_id, self._on_rpdo)
        self.node.nmt.send_command(0x80)  # boot: INITIALISING -> PRE-OPERATIONAL, heartbeat on
        network.send_message(HEARTBEAT_COB_BASE + node_id, bytes([0]))  # boot-up
        self._stopping = threading.Event()
        self._watchdog = threading.Thread(
            target=self._watch_consumer, name=f"drive{node_id}-consumer", daemon=True
        )
        self._watchdog.start()

    def stop(self) -> None:
        """Stop the consumer thread and the heartbeat; leave the bus."""
        self._stopping.set()
        self._watchdog.join(timeout=1.0)
        self.node.nmt.stop_heartbeat()

    # -- what tests look at -------------------------------------------------------------
    def value(self, index: int, subindex: int = 0) -> int:
        """An object's current value as the drive holds it (live objects or the stored OD)."""
        address = ObjectAddress(index, subindex)
        with self._lock:
            if address in self._values:
                return self._values[address]
        entry = self.node.sdo[index]
        return int(entry.raw if hasattr(entry, "raw") else entry[subindex].raw)

    @property
    def nmt_state(self) -> str:
        """The drive's NMT state ("OPERATIONAL", ...)."""
        return str(self.node.nmt.state)

    @property
    def applied_torque_nm(self) -> float:
        """The torque the drive applies now, N m."""
        return self._applied_per_mille * self._rated_nm / 1000.0

    def inject_fault(self, code: int, *, emcy: bool = True) -> None:
        """A fault with this error code: FAULT, zero torque, until :meth:`clear_fault`.

        ``emcy=False`` leaves out the EMCY (a drive whose EMCY was lost): then
        only the statusword's fault bit and 0x603F tell.
        """
        with self._lock:
            self._fault_present = True
            self._raise_fault(code, emcy=emcy)

    def clear_fault(self) -> None:
        """The cause of an injected fault is gone: a fault reset may now leave FAULT."""
        with self._lock:
            self._fault_present = False

    # -- object dictionary --------------------------------------------------------------
    def _od_entry(self, address: ObjectAddress) -> Any:
        entry = self.node.object_dictionary[address.index]
        if hasattr(entry, "subindices") and not hasattr(entry, "data_type"):
            entry = entry[address.subindex]
        return entry

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        with self._lock:
            return self._values.get(ObjectAddress(index, subindex))

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        address = ObjectAddress(index, subindex)
        with self._lock:
            if address in self._values:
                value = od.decode_raw(data)
                if address == MODE:
                    self._values[MODE_DISPLAY] = value  # this drive accepts any mode it is given
                if address == CONTROLWORD:
                    self._apply_controlword(value)
                else:
                    self._values[address] = value
            if (index, subindex) == (0x1016, 1):
                self._set_consumer(struct.unpack("<I", data)[0])  # now: its first heartbeat counts
            if index in (MAX_TORQUE.index, RATED_TORQUE.index) or 0x1400 <= index <= 0x1BFF:
                self._config_dirty = True  # read back once the write is stored

    def _raw(self, index: int, subindex: int) -> int:
        value = self.node.sdo[index][subindex].raw
        return int(value)

    def _refresh_config(self) -> None:
        """The PDO mappings and the heartbeat consumer from the OD, after an SDO write."""
        if not self._config_dirty:
            return
        self._config_dirty = False
        self._rpdo_layouts = {}
        for n in range(2):
            cob_id = self._raw(RPDO_COMMUNICATION + n, 1)
            if cob_id & PDO_INVALID:
                continue
            layout, addresses = self._layout(RPDO_MAPPING + n)
            self._rpdo_layouts[cob_id & 0x7FF] = (layout, addresses)
        self._tpdos = []
        for n in range(2):
            cob_id = self._raw(TPDO_COMMUNICATION + n, 1)
            transmission = self._raw(TPDO_COMMUNICATION + n, 2)
            if cob_id & PDO_INVALID or not 1 <= transmission <= 240:
                continue
            layout, addresses = self._layout(TPDO_MAPPING + n)
            self._tpdos.append((cob_id & 0x7FF, transmission, layout, addresses))
        self._rated_nm = float(self.node.sdo[RATED_TORQUE.index].raw) / 1000.0
        self._max_per_mille = int(self.node.sdo[MAX_TORQUE.index].raw)
        self._set_consumer(self._raw(0x1016, 1))

    def _set_consumer(self, entry: int) -> None:
        """The heartbeat consumer from its 0x1016 entry: producer id << 16 | timeout ms."""
        producer, timeout_ms = (entry >> 16) & 0x7F, entry & 0xFFFF
        self._consumer = (producer, timeout_ms / 1000.0) if producer and timeout_ms else None
        wanted = producer if self._consumer else None
        if wanted != self._consumer_subscribed:
            if self._consumer_subscribed is not None:
                self.network.unsubscribe(
                    HEARTBEAT_COB_BASE + self._consumer_subscribed, self._on_heartbeat
                )
            if wanted is not None:
                self.network.subscribe(HEARTBEAT_COB_BASE + wanted, self._on_heartbeat)
            self._consumer_subscribed = wanted
            self._last_heartbeat = None  # the consumer starts with the first heartbeat

    def _layout(self, mapping_index: int) -> tuple[PdoLayout, tuple[ObjectAddress, ...]]:
        count = self._raw(mapping_index, 0)
        objects = []
        for sub in range(1, count + 1):
            address, bits = entry_address(self._raw(mapping_index, sub))
            entry = self._od_entry(address)
            objects.append(MappedObject(address, bits, entry.data_type in _SIGNED))
        return PdoLayout(objects), tuple(o.address for o in objects)

    # -- the bus ----------------------------------------------------------------------
    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._refresh_config()
            if self.node.nmt.state != "OPERATIONAL" or can_id not in self._rpdo_layouts:
                return
            layout, addresses = self._rpdo_layouts[can_id]
            try:
                values = layout.unpack(data)
            except ValueError:
                self._raise_fault(0x8210)  # PDO not processed due to length error
                return
            self.rpdos_received += 1
            for address, value in zip(addresses, values):
                if address == CONTROLWORD:
                    self._apply_controlword(value)
                elif address in self._values:
                    self._values[address] = value

    def _apply_controlword(self, controlword: int) -> None:
        self._values[CONTROLWORD] = controlword
        state = cia402.next_state(
            self.state, controlword, self._previous_controlword, fault=self._fault_present
        )
        self._previous_controlword = controlword
        if state is cia402.State.FAULT_REACTION_ACTIVE:
            state = cia402.State.FAULT
        if self.state is cia402.State.FAULT and state is not cia402.State.FAULT:
            self._values[ERROR_CODE] = 0
            self._values[ERROR_REGISTER] = 0
            self._send_emcy(0)  # error reset
        self._set_state(state)

    def _set_state(self, state: cia402.State) -> None:
        if state is not self.state:
            self.state = state
            self.transitions.append(state)
            if state is not cia402.State.OPERATION_ENABLED:
                self._applied_per_mille = 0
        self._update_statusword()

    def _update_statusword(self) -> None:
        self._values[STATUSWORD] = cia402.statusword_of(self.state)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._lock:
            self._refresh_config()
            self.syncs += 1
            motor, spring = self.plant.step(self.applied_torque_nm)
            self._values[POSITION_ACTUAL] = motor
            self._values[SPRING_POSITION] = spring
            enabled = self.state is cia402.State.OPERATION_ENABLED
            if enabled and self._values[MODE_DISPLAY] == cia402.CYCLIC_SYNCHRONOUS_TORQUE:
                limit = self._max_per_mille
                self._applied_per_mille = max(-limit, min(limit, self._values[TARGET_TORQUE]))
            else:
                self._applied_per_mille = 0
            self._values[TORQUE_ACTUAL] = self._applied_per_mille
            if self.node.nmt.state != "OPERATIONAL":
                return
            frames = [
                (cob_id, layout.pack([self._values.get(a, 0) for a in addresses]))
                for cob_id, transmission, layout, addresses in self._tpdos
                if self.syncs % transmission == 0
            ]
        for cob_id, payload in frames:
            self.network.send_message(cob_id, payload)
            self.tpdos_sent += 1

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._last_heartbeat = time.monotonic()

    def _watch_consumer(self) -> None:
        while not self._stopping.wait(self.CONSUMER_CHECK_S):
            with self._lock:
                self._refresh_config()
                consumer, last = self._consumer, self._last_heartbeat
                if consumer is None or last is None:
                    continue
                if time.monotonic() - last > consumer[1]:
                    self._last_heartbeat = None  # re-armed by the next heartbeat
                    self._raise_fault(0x8130)  # life guard or heartbeat error

    def _raise_fault(self, code: int, *, emcy: bool = True) -> None:
        self._values[ERROR_CODE] = code
        self._values[ERROR_REGISTER] = 0x11 if code & 0xF000 == 0x8000 else 0x01
        self._applied_per_mille = 0
        self._set_state(cia402.State.FAULT)
        if emcy:
            self._send_emcy(code)

    def _send_emcy(self, code: int) -> None:
        self.emcy_sent.append(code)
        payload = struct.pack("<HB5s", code, self._values[ERROR_REGISTER], b"")
        try:
            self.network.send_message(0x80 + self.node_id, payload)
        except Exception:  # the bus is gone (shutting down): nobody is listening anyway
            pass


def main(argv: list[str] | None = None) -> int:
    """Simulated drives with RFSEA axes behind them, until SIGINT or SIGTERM; the exit status.

    ``python -m rfsea_ros.canopen.drive_sim --interface udp_multicast --channel ff01::7079:1
    --node-ids 1 2``: the drives of another process's drivers (one axis per node id, the
    default Table 1 parameters, the plant stepped at each SYNC with ``--period``).
    """
    import argparse
    import signal
    import sys

    import canopen

    from rfsea_core.errors import RfseaError
    from rfsea_core.params import ActuatorParams

    from .settings import bus_arguments

    parser = argparse.ArgumentParser(
        prog="python -m rfsea_ros.canopen.drive_sim",
        description="Simulated CiA 402 drives with the RFSEA plant behind them.",
    )
    parser.add_argument("--interface", default="udp_multicast")
    parser.add_argument("--channel", default="ff01::7079:1")
    parser.add_argument("--udp-port", type=int, default=43113)
    parser.add_argument("--node-ids", type=int, nargs="+", default=[1])
    parser.add_argument("--period", type=float, default=0.001, help="the SYNC period, s")
    parser.add_argument(
        "--plant",
        choices=("rfsea", "none"),
        default="rfsea",
        help="behind each drive: an RFSEA axis, or nothing (encoders held at zero)",
    )
    args = parser.parse_args(argv)
    try:
        arguments = bus_arguments(
            {
                "canopen.interface": args.interface,
                "canopen.channel": args.channel,
                "canopen.udp_port": args.udp_port,
            }
        )
    except RfseaError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    network = canopen.Network()
    network.connect(**arguments)
    params = ActuatorParams()

    def plant() -> DrivePlant:
        if args.plant == "none":
            return HeldPlant()
        return AxisPlantBehind(AxisPlant(params, args.period), EncoderGeometry())

    drives = [SimulatedDrive(network, node_id, plant()) for node_id in args.node_ids]
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    print(f"drives {' '.join(map(str, args.node_ids))} ready on {args.channel}", flush=True)
    stop.wait()
    for drive in drives:
        drive.stop()
    network.disconnect()
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
