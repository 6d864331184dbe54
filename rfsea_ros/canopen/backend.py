"""The CANopen backend of the driver: one CiA 402 drive in cyclic synchronous torque.

Configure (:meth:`CanopenBackend.open`): NMT pre-operational, the device type
(profile 402) and the identity checked, the PDO mapping written over SDO and
read back, mode 10 (CST), the heartbeats both ways (the drive's consumer
0x1016 of the driver's heartbeat, so that the drive disables itself when the
driver dies; the driver's consumer of the drive's 0x1017), then NMT
operational and SYNC at ``canopen.sync_period_s``: the driver gets one
reading per SYNC, stamped when its TPDOs arrived, in inactive as in active.
:meth:`enable` (activate) takes the state machine to OPERATION ENABLED with
the statusword checked at each step; :meth:`disable` (deactivate) back to
READY TO SWITCH ON; :meth:`close` zero torque, disable, NMT pre-operational.

Faults latch (:meth:`fault`): an EMCY, the statusword's fault bit, the drive
leaving NMT operational, no TPDO for ``canopen.tpdo_timeout_s`` or no
heartbeat for ``canopen.heartbeat_timeout_s``.  Then the target torque is
zero and the drive is disabled, until :meth:`reset_fault` (non-blocking)
resets it and brings it back to OPERATION ENABLED.  Nothing here waits on
the bus inside the sampling path (the TPDO callback runs on python-can's
receive thread; the SDO transfers run only in configure and cleanup).
Readings are stamped when their TPDOs arrive.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable, Mapping

from rfsea_core.errors import ParameterError, RfseaError

from ..nodes.backends import ActuatorBackend, EncoderReading
from ..ros.parameters import axis_name, axis_params
from . import cia402
from .pdo import (
    ON_EVERY_SYNC,
    PDO_INVALID,
    RPDO_COB_BASE,
    RPDO_COMMUNICATION,
    RPDO_MAPPING,
    TPDO_COB_BASE,
    TPDO_COMMUNICATION,
    TPDO_MAPPING,
    MappedObject,
    ObjectAddress,
    PdoLayout,
)
from .settings import CanopenSettings, canopen_settings

HEARTBEAT_COB_BASE = 0x700
NMT_OPERATIONAL = 0x05
RATED_TORQUE = ObjectAddress(0x6076)
MODE = ObjectAddress(0x6060)
MODE_DISPLAY = ObjectAddress(0x6061)
ERROR_CODE = ObjectAddress(0x603F)
_SIGNED_TYPES = {0x2, 0x3, 0x4}


class CanopenError(RfseaError):
    """The drive or the bus did not do what configuring or enabling it needs."""


class CanopenBackend(ActuatorBackend):
    """A CiA 402 drive over CANopen (``backend:=canopen``); see the module docstring."""

    description = "canopen (CiA 402, cyclic synchronous torque)"

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.settings: CanopenSettings = canopen_settings(values)
        self.axis = axis_name(values.get("axis", "x"))
        self.torque_constant = axis_params(values, self.axis).torque_constant
        self._lock = threading.Lock()
        self._network: Any = None
        self._node: Any = None
        self._heartbeat: Any = None
        self._on_reading: Callable[[EncoderReading], None] | None = None
        self._clock: Any = None
        self._logger: Any = None
        self._target = cia402.Target.DISABLED
        self._resetting = False
        self._reset_deadline = 0.0
        self._controlword = cia402.DISABLE_VOLTAGE
        self._target_per_mille = 0
        self._statusword: int | None = None
        self._state: cia402.State | None = None
        self._fault: str | None = None
        self._pending: dict[int, tuple[int, ...]] = {}
        self._last_tpdo: float | None = None
        self._last_heartbeat: float | None = None
        self._drive_nmt_state: int | None = None  # the NMT state it left operational for
        self._drive_operational = False
        self.readings = 0
        self.rpdos_sent = 0
        self._last_stamp_ns: int | None = None
        self.rated_torque_nm = 0.0
        self.identity: tuple[int, int, int] = (0, 0, 0)

    # -- configure -----------------------------------------------------------------------
    def open(self, loop: Any, axis: str, on_reading: Callable[[EncoderReading], None]) -> None:
        """Bring the drive up to NMT operational with the PDOs mapped; CanopenError if it fails."""
        try:
            import can
            import canopen
        except ImportError as err:
            raise ParameterError(
                f"backend canopen needs python-canopen and python-can ({err}): "
                "pip install canopen python-can msgpack"
            ) from None
        settings = self.settings
        self._clock = loop.owner.get_clock() if loop is not None else None
        self._logger = loop.owner.get_logger() if loop is not None else None
        network = canopen.Network()
        try:
            network.connect(**settings.bus_arguments())
        except (can.CanError, OSError, ValueError) as err:
            raise CanopenError(
                f"cannot open CAN {settings.interface} channel {settings.channel!r}: {err}"
            ) from None
        self._network = network
        try:
            self._node = node = network.add_node(settings.node_id, settings.eds_file)
            # configure only: patient with a drive (or a simulated one) busy with a running bus
            node.sdo.RESPONSE_TIMEOUT = 1.0
            node.sdo.MAX_RETRIES = 2
            node.nmt.state = "PRE-OPERATIONAL"
            self._check_device(node)
            self.rated_torque_nm = self._upload(node, RATED_TORQUE) / 1000.0
            if self.rated_torque_nm <= 0:
                raise CanopenError(f"drive {settings.node_id}: motor rated torque 0x6076 is 0")
            self._map_pdos(node)
            self._download(node, MODE, cia402.CYCLIC_SYNCHRONOUS_TORQUE)
            if self._upload(node, MODE_DISPLAY) != cia402.CYCLIC_SYNCHRONOUS_TORQUE:
                raise CanopenError(
                    f"drive {settings.node_id} refused mode 10 (cyclic synchronous torque): "
                    f"0x6061 reads {self._upload(node, MODE_DISPLAY)}"
                )
            heartbeat_ms = int(round(settings.heartbeat_period_s * 1000))
            timeout_ms = int(round(settings.heartbeat_timeout_s * 1000))
            # the consumer first, so that the producer's first heartbeat (sent at once) arms it
            node.sdo[0x1016][1].raw = settings.heartbeat_node_id << 16 | timeout_ms
            self._heartbeat = network.send_periodic(
                HEARTBEAT_COB_BASE + settings.heartbeat_node_id,
                bytes([NMT_OPERATIONAL]),
                settings.heartbeat_period_s,
            )
            node.sdo[0x1017].raw = heartbeat_ms
            self._on_reading = on_reading
            node.emcy.add_callback(self._on_emcy)
            network.subscribe(HEARTBEAT_COB_BASE + settings.node_id, self._on_drive_heartbeat)
            for number in (1, 2):
                network.subscribe(TPDO_COB_BASE[number - 1] + settings.node_id, self._on_tpdo)
            node.nmt.state = "OPERATIONAL"
            if settings.sync_producer:
                network.sync.start(settings.sync_period_s)
            # the timeouts count from now: the first TPDO and heartbeat have their full time
            self._last_tpdo = self._last_heartbeat = time.monotonic()
        except canopen.SdoCommunicationError as err:
            self._abandon()
            raise CanopenError(
                f"drive {settings.node_id} does not answer on {settings.interface} "
                f"{settings.channel!r} ({err}): is it powered, at node id {settings.node_id}, "
                f"at {settings.bitrate} bit/s?"
            ) from None
        except canopen.SdoAbortedError as err:
            self._abandon()
            raise CanopenError(f"drive {settings.node_id} refused a setting: {err}") from None
        except Exception:
            self._abandon()
            raise

    def _check_device(self, node: Any) -> None:
        device_type = int(node.sdo[0x1000].raw)
        if device_type & 0xFFFF != cia402.DRIVE_PROFILE:
            raise CanopenError(
                f"node {self.settings.node_id} is not a CiA 402 drive: device type "
                f"0x{device_type:08X} (profile {device_type & 0xFFFF})"
            )
        identity = node.sdo[0x1018]
        self.identity = (
            int(identity[1].raw),
            int(identity[2].raw),
            int(identity[3].raw),
        )
        for name, expected, actual in (
            ("vendor_id", self.settings.vendor_id, self.identity[0]),
            ("product_code", self.settings.product_code, self.identity[1]),
        ):
            if expected and expected != actual:
                raise CanopenError(
                    f"drive {self.settings.node_id}: identity {name} 0x{actual:08X}, "
                    f"expected 0x{expected:08X} (canopen.{name})"
                )

    def _mapped(self, node: Any, address: ObjectAddress) -> MappedObject:
        entry = node.object_dictionary[address.index]
        if not hasattr(entry, "data_type"):
            entry = entry[address.subindex]
        if not entry.pdo_mappable:
            raise CanopenError(f"object {address} is not PDO-mappable in {self.settings.eds_file}")
        return MappedObject(address, len(entry), entry.data_type in _SIGNED_TYPES)

    def _map_pdos(self, node: Any) -> None:
        """Write RPDO1 and TPDO1-2 over SDO (disabled while written), then read them back."""
        s = self.settings
        rpdo = [self._mapped(node, a) for a in (s.controlword, s.target_torque)]
        tpdo1 = [self._mapped(node, a) for a in (s.statusword, s.motor_position, s.torque_actual)]
        tpdo2 = [self._mapped(node, s.spring_position)]
        self._rpdo = PdoLayout(rpdo)
        self._tpdo_layouts = {
            TPDO_COB_BASE[0] + s.node_id: PdoLayout(tpdo1),
            TPDO_COB_BASE[1] + s.node_id: PdoLayout(tpdo2),
        }
        self._rpdo_cob_id = RPDO_COB_BASE[0] + s.node_id
        plan = [
            (RPDO_COMMUNICATION, RPDO_MAPPING, self._rpdo_cob_id, 0xFF, rpdo),
            (TPDO_COMMUNICATION, TPDO_MAPPING, TPDO_COB_BASE[0] + s.node_id, ON_EVERY_SYNC, tpdo1),
            (
                TPDO_COMMUNICATION + 1,
                TPDO_MAPPING + 1,
                TPDO_COB_BASE[1] + s.node_id,
                ON_EVERY_SYNC,
                tpdo2,
            ),
        ]
        for communication, mapping, cob_id, transmission, objects in plan:
            node.sdo[communication][1].raw = cob_id | PDO_INVALID
            node.sdo[mapping][0].raw = 0
            for sub, obj in enumerate(objects, start=1):
                node.sdo[mapping][sub].raw = obj.entry
            node.sdo[mapping][0].raw = len(objects)
            node.sdo[communication][2].raw = transmission
            node.sdo[communication][1].raw = cob_id
        for communication, mapping, cob_id, transmission, objects in plan:
            read_back = [int(node.sdo[mapping][sub].raw) for sub in range(1, len(objects) + 1)]
            count = int(node.sdo[mapping][0].raw)
            cob = int(node.sdo[communication][1].raw)
            kind = int(node.sdo[communication][2].raw)
            if (
                count != len(objects)
                or read_back != [o.entry for o in objects]
                or cob != cob_id
                or kind != transmission
            ):
                raise CanopenError(
                    f"drive {s.node_id}: the PDO mapping at 0x{mapping:04X} did not apply "
                    f"(reads back {count} objects {[hex(v) for v in read_back]}, COB-ID "
                    f"0x{cob:X}, transmission {kind}): check that the drive maps these objects"
                )

    @staticmethod
    def _upload(node: Any, address: ObjectAddress) -> int:
        entry = node.sdo[address.index]
        return int(
            entry.raw
            if address.subindex == 0 and hasattr(entry, "raw")
            else entry[address.subindex].raw
        )

    @staticmethod
    def _download(node: Any, address: ObjectAddress, value: int) -> None:
        entry = node.sdo[address.index]
        if address.subindex == 0 and hasattr(entry, "raw"):
            entry.raw = value
        else:
            entry[address.subindex].raw = value

    # -- the sampling path (python-can's receive thread) ---------------------------------
    def _on_tpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        layout = self._tpdo_layouts.get(can_id)
        if layout is None:
            return
        try:
            values = layout.unpack(data)
        except ValueError:
            self._latch(f"TPDO 0x{can_id:X} of {len(data)} bytes, mapped {layout.size}")
            return
        self._pending[can_id] = values
        if len(self._pending) < len(self._tpdo_layouts):
            return
        first = self._pending[TPDO_COB_BASE[0] + self.settings.node_id]
        spring = self._pending[TPDO_COB_BASE[1] + self.settings.node_id][0]
        self._pending = {}
        statusword, motor_counts, torque_per_mille = first
        arrival = self._clock.now().nanoseconds if self._clock is not None else time.time_ns()
        stamp = self._stamp(arrival)
        with self._lock:
            self._last_tpdo = time.monotonic()
            self._observe(statusword)
        torque = torque_per_mille * self.rated_torque_nm / 1000.0
        self.readings += 1
        reading = EncoderReading(
            stamp, float(motor_counts), float(spring), torque / self.torque_constant
        )
        on_reading = self._on_reading
        if on_reading is not None:
            on_reading(reading)

    def _stamp(self, arrival_ns: int) -> int:
        """A sample's stamp: when its TPDOs arrived, always after the previous one.

        The drive latched the sample at the SYNC just before: the arrival time
        follows the SYNC's own timing (a SYNC produced in software jitters with
        its process), which no fixed grid would.
        """
        last = self._last_stamp_ns
        stamp = arrival_ns if last is None or arrival_ns > last else last + 1000
        self._last_stamp_ns = stamp
        return stamp

    def _observe(self, statusword: int) -> None:
        """The statusword of a sample: latch a fault, step the state machine (under the lock)."""
        self._statusword = statusword
        try:
            state = cia402.state_of(statusword)
        except cia402.UnknownState as err:
            self._latch(str(err))
            return
        previous = self._state
        self._state = state
        if statusword & cia402.STATUS_FAULT and not self._resetting and self._fault is None:
            self._latch(f"drive fault (statusword 0x{statusword:04X}): reading 0x603F")
            threading.Thread(target=self._read_error_code, daemon=True).start()
        if state is cia402.State.OPERATION_ENABLED and self._resetting:
            self._resetting = False
        elif self._resetting and time.monotonic() > self._reset_deadline:
            self._resetting = False
            self._latch(f"fault reset failed: the drive stayed in {state.label}")
        if previous is not state and self._logger is not None:
            self._logger.info(f"axis {self.axis}: drive {self.settings.node_id} {state.label}")
        self._controlword = cia402.controlword_toward(
            state, self._target, fault_reset=self._resetting, previous=self._controlword
        )

    def _read_error_code(self) -> None:
        try:
            code = self._upload(self._node, ERROR_CODE)
        except Exception:  # the bus is gone or the drive does not answer: keep the first text
            return
        with self._lock:
            if self._fault is not None and self._fault.endswith("reading 0x603F"):
                self._fault = (
                    f"drive fault {cia402.describe_error(code)} "
                    f"(statusword 0x{self._statusword or 0:04X})"
                )

    def _on_emcy(self, error: Any) -> None:
        if error.code & 0xFF00 == 0:
            return  # error reset
        with self._lock:
            if self._fault is None or self._fault.endswith("reading 0x603F"):
                self._fault = None
                self._latch(f"drive fault {cia402.describe_error(error.code)} (EMCY)")

    def _on_drive_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        self._last_heartbeat = time.monotonic()
        state = data[0] & 0x7F if data else None
        if state == NMT_OPERATIONAL:
            self._drive_operational = True
        elif self._drive_operational:  # it was operational and left (heartbeats sent before
            self._drive_nmt_state = state  # the NMT start still arrive: not those)

    def _latch(self, text: str) -> None:
        """Latch a fault: zero torque, disable, no re-enable until :meth:`reset_fault`."""
        if self._fault is None:
            self._fault = text
            if self._logger is not None:
                self._logger.error(f"axis {self.axis}: {text}: torque zero, drive disabled")
        self._target = cia402.Target.DISABLED
        self._resetting = False
        self._target_per_mille = 0
        self._controlword = cia402.DISABLE_VOLTAGE

    # -- the driver's side -----------------------------------------------------------------
    def write_current(self, amperes: float) -> None:
        """Send the RPDO: controlword, target torque (per mille of 0x6076; 0 unless enabled)."""
        network = self._network
        if network is None or self.rated_torque_nm <= 0:
            return
        with self._lock:
            enabled = (
                self._fault is None
                and not self._resetting
                and self._state is cia402.State.OPERATION_ENABLED
                and self._target is cia402.Target.ENABLED
            )
            per_mille = 0
            if enabled:
                per_mille = round(amperes * self.torque_constant / self.rated_torque_nm * 1000.0)
                per_mille = max(-32768, min(32767, per_mille))
            self._target_per_mille = per_mille
            payload = self._rpdo.pack([self._controlword, per_mille])
        try:
            network.send_message(self._rpdo_cob_id, payload)
            self.rpdos_sent += 1
        except Exception as err:  # the bus went away: a fault, never a traceback in the loop
            with self._lock:
                self._latch(f"cannot send the RPDO: {err}")

    def fault(self) -> str | None:
        """The latched fault (None: healthy); checks the TPDO and heartbeat timeouts first."""
        with self._lock:
            if self._fault is None and self._network is not None:
                now = time.monotonic()
                s = self.settings
                if self._last_tpdo is not None and now - self._last_tpdo > s.tpdo_timeout_s:
                    self._latch(f"no TPDO for {s.tpdo_timeout_s:g} s")
                elif (
                    self._last_heartbeat is not None
                    and now - self._last_heartbeat > s.heartbeat_timeout_s
                ):
                    self._latch(
                        f"no heartbeat from drive {s.node_id} for {s.heartbeat_timeout_s:g} s"
                    )
                elif self._drive_nmt_state not in (None, NMT_OPERATIONAL):
                    self._latch(
                        f"drive {s.node_id} left NMT operational (state {self._drive_nmt_state})"
                    )
            return self._fault

    def reset_fault(self) -> bool:
        """Start (or follow) a fault reset; True once the drive is enabled again with no fault.

        Refused (False, the fault kept) while the bus is not healthy: TPDOs and
        heartbeat must be arriving.  Never waits.
        """
        with self._lock:
            if self._network is None:
                return False
            if self._fault is None and not self._resetting:
                if self._target is cia402.Target.ENABLED:
                    return self._state is cia402.State.OPERATION_ENABLED
            now = time.monotonic()
            s = self.settings
            fresh = (
                self._last_tpdo is not None
                and now - self._last_tpdo <= s.tpdo_timeout_s
                and self._last_heartbeat is not None
                and now - self._last_heartbeat <= s.heartbeat_timeout_s
            )
            if not fresh:
                return False
            if self._fault is not None:
                self._fault = None
                self._resetting = True
                self._reset_deadline = now + s.enable_timeout_s
                self._target = cia402.Target.ENABLED
                if self._logger is not None:
                    self._logger.info(f"axis {self.axis}: fault reset")
            return not self._resetting and self._state is cia402.State.OPERATION_ENABLED

    def enable(self) -> None:
        """To OPERATION ENABLED in ``canopen.enable_timeout_s``; CanopenError naming the state."""
        with self._lock:
            if self._fault is not None:
                raise CanopenError(f"drive {self.settings.node_id} not enabled: {self._fault}")
            self._target = cia402.Target.ENABLED
        deadline = time.monotonic() + self.settings.enable_timeout_s
        while time.monotonic() < deadline:
            if self.fault() is not None:
                break
            if self._state is cia402.State.OPERATION_ENABLED:
                return
            time.sleep(0.002)
        with self._lock:
            self._target = cia402.Target.DISABLED
            if self._fault is not None:
                raise CanopenError(f"drive {self.settings.node_id} not enabled: {self._fault}")
            state = self._state.label if self._state is not None else "no statusword received"
            word = f"0x{self._statusword:04X}" if self._statusword is not None else "none"
        raise CanopenError(
            f"drive {self.settings.node_id} did not reach OPERATION ENABLED within "
            f"{self.settings.enable_timeout_s:g} s: stuck in {state} (statusword {word}, "
            f"controlword 0x{self._controlword:04X})"
        )

    def disable(self) -> None:
        """Zero torque and back to READY TO SWITCH ON (power stage off); does not wait."""
        with self._lock:
            self._target = cia402.Target.READY if self._fault is None else cia402.Target.DISABLED
            self._target_per_mille = 0

    @property
    def state(self) -> cia402.State | None:
        """The drive's power state from its last statusword (None before the first)."""
        return self._state

    def close(self) -> None:
        """Zero torque, disable, NMT pre-operational, the drive's consumer off; leave the bus."""
        network, node = self._network, self._node
        if network is None:
            return
        self._on_reading = None
        with self._lock:
            self._target = cia402.Target.DISABLED
            self._controlword = cia402.DISABLE_VOLTAGE
        try:
            network.sync.stop()
            network.send_message(self._rpdo_cob_id, self._rpdo.pack([cia402.DISABLE_VOLTAGE, 0]))
            node.nmt.state = "PRE-OPERATIONAL"
            node.sdo.RESPONSE_TIMEOUT, node.sdo.MAX_RETRIES = 0.3, 0  # a gone drive: 0.3 s
            node.sdo[0x1016][1].raw = 0  # stop consuming our heartbeat before it stops
        except Exception as err:  # the drive is gone: it disables itself on the lost heartbeat
            if self._logger is not None:
                self._logger.warning(
                    f"axis {self.axis}: drive {self.settings.node_id} close: {err}"
                )
        self._abandon()

    def _abandon(self) -> None:
        """Stop the heartbeat and SYNC and leave the bus, without talking to the drive."""
        network, self._network = self._network, None
        if network is None:
            return
        if self._heartbeat is not None:
            self._heartbeat.stop()
            self._heartbeat = None
        try:
            network.sync.stop()
        except Exception:  # never started
            pass
        network.disconnect()
