"""The CANopen backend against the simulated CiA 402 drive on a virtual bus, in one process.

Bring-up, the PDO mapping as the drive holds it, torque and units, and every fault path.
Each test asserts orders and values, never the bus's timing.
"""

from __future__ import annotations

import struct

import pytest

import rfsea_core
from rfsea_ros.canopen.backend import CanopenError
from rfsea_ros.canopen.cia402 import State
from test.canopen.conftest import CountingPlant, wait_for

KT = rfsea_core.ActuatorParams().torque_constant


class Recorder:
    """The driver's side: records the readings and answers each with a current command."""

    def __init__(self, backend, amperes: float = 0.0):
        self.backend, self.amperes, self.readings = backend, amperes, []

    def __call__(self, reading):
        self.readings.append(reading)
        self.backend.write_current(self.amperes)


def opened(make_backend, recorder_amperes=0.0, **overrides):
    backend = make_backend(**overrides)
    recorder = Recorder(backend, recorder_amperes)
    backend.open(None, "x", recorder)
    return backend, recorder


def test_bring_up_configures_the_drive_and_streams_one_reading_per_sync(make_drive, make_backend):
    drive = make_drive()
    backend, recorder = opened(make_backend)
    wait_for(lambda: drive.nmt_state == "OPERATIONAL", what="NMT operational")
    assert drive.value(0x6060) == 10 and drive.value(0x6061) == 10
    assert drive.value(0x1016, 1) == (65 << 16) | 300  # consumes the driver's heartbeat, 300 ms
    assert drive.value(0x1017) == 100
    assert backend.identity[1] == 0x7079
    assert backend.rated_torque_nm == pytest.approx(0.1)
    wait_for(lambda: len(recorder.readings) >= 50, what="readings")
    # inactive: no power, zero torque
    assert drive.state is State.SWITCH_ON_DISABLED
    assert all(r.motor_current == 0.0 for r in recorder.readings)
    # one reading per SYNC, in order, stamps increasing
    counts = [r.motor_counts for r in recorder.readings]
    assert counts == [counts[0] + 3 * i for i in range(len(counts))]
    # stamped on arrival: increasing
    stamps = [r.stamp_ns for r in recorder.readings]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert backend.fault() is None


def test_the_pdo_mapping_is_what_the_drive_holds(make_drive, make_backend):
    drive = make_drive()
    opened(make_backend)
    rpdo = [drive.value(0x1600, i) for i in range(3)]
    tpdo1 = [drive.value(0x1A00, i) for i in range(4)]
    tpdo2 = [drive.value(0x1A01, i) for i in range(2)]
    assert rpdo == [2, 0x60400010, 0x60710010]
    assert tpdo1 == [3, 0x60410010, 0x60640020, 0x60770010]
    assert tpdo2 == [1, 0x60E40120]
    assert [drive.value(0x1800, 1), drive.value(0x1801, 1), drive.value(0x1400, 1)] == [
        0x181,
        0x281,
        0x201,
    ]
    assert drive.value(0x1800, 2) == 1 and drive.value(0x1801, 2) == 1  # on every SYNC


def test_the_spring_encoder_object_is_a_parameter(make_drive, make_backend):
    plant = CountingPlant(motor_step=5, spring_step=7)
    drive = make_drive(plant)
    _, recorder = opened(make_backend, **{"canopen.spring_position": "0x6064"})
    assert drive.value(0x1A01, 1) == 0x60640020
    wait_for(lambda: len(recorder.readings) >= 5, what="readings")
    assert all(r.spring_counts == r.motor_counts for r in recorder.readings)


def test_a_non_mappable_object_is_refused(make_drive, make_backend):
    make_drive()
    with pytest.raises(CanopenError, match="0x6076:00 is not PDO-mappable"):
        opened(make_backend, **{"canopen.torque_actual": "0x6076"})


def test_a_device_that_is_not_a_cia402_drive_is_refused(make_drive, make_backend):
    drive = make_drive()
    drive.node.data_store[0x1000] = {0: struct.pack("<I", 0x00000191)}  # CiA 401 I/O module
    with pytest.raises(CanopenError, match="not a CiA 402 drive: device type 0x00000191"):
        opened(make_backend)


def test_a_wrong_identity_is_refused(make_drive, make_backend):
    make_drive()
    with pytest.raises(CanopenError, match="product_code 0x00007079, expected 0x00001234"):
        opened(make_backend, **{"canopen.product_code": 0x1234})


def test_no_drive_is_a_clear_error(make_drive, make_backend):
    make_drive(node_id=2)
    with pytest.raises(CanopenError, match="drive 1 does not answer .* at node id 1"):
        opened(make_backend)


def test_enable_walks_the_state_machine_and_torque_round_trips(make_drive, make_backend):
    plant = CountingPlant()
    drive = make_drive(plant)
    amperes = 1.5
    backend, recorder = opened(make_backend, recorder_amperes=amperes)
    wait_for(lambda: recorder.readings, what="a reading")
    backend.enable()
    assert drive.transitions == [
        State.SWITCH_ON_DISABLED,
        State.READY_TO_SWITCH_ON,
        State.SWITCHED_ON,
        State.OPERATION_ENABLED,
    ]
    per_mille = round(amperes * KT / 0.1 * 1000)  # of the rated 100 mN m
    assert per_mille == 204
    wait_for(lambda: drive.value(0x6071) == per_mille, what="the target torque")
    wait_for(lambda: recorder.readings[-1].motor_current != 0.0, what="the torque applied")
    # what the drive reports back is the per mille it applies, in A through Kt
    assert recorder.readings[-1].motor_current == pytest.approx(per_mille * 0.1e-3 / KT)
    assert recorder.readings[-1].motor_current == pytest.approx(amperes, abs=0.5e-4 / KT)
    # the plant gets the torque, N m, from the SYNC after the first non-zero reading
    wait_for(lambda: plant.torques and max(plant.torques) > 0.0, what="the plant's torque")
    assert max(plant.torques) == pytest.approx(per_mille * 0.1e-3)
    backend.disable()
    wait_for(lambda: drive.state is State.READY_TO_SWITCH_ON, what="disabled")
    wait_for(lambda: recorder.readings[-1].motor_current == 0.0, what="zero torque")


def test_negative_and_large_counts_arrive_signed(make_drive, make_backend):
    make_drive(CountingPlant(motor_step=-1, spring_step=1, start=(-(2**31) + 100, 2**31 - 100)))
    _, recorder = opened(make_backend)
    wait_for(lambda: len(recorder.readings) >= 3, what="readings")
    first = recorder.readings[0]
    assert -(2**31) < first.motor_counts < -(2**31) + 100
    assert 2**31 - 100 < first.spring_counts < 2**31


def enabled(make_drive, make_backend, plant=None, amperes=1.0, **overrides):
    drive = make_drive(plant)
    backend, recorder = opened(make_backend, recorder_amperes=amperes, **overrides)
    wait_for(lambda: recorder.readings, what="a reading")
    backend.enable()
    wait_for(lambda: drive.applied_torque_nm != 0.0, what="torque applied")
    return drive, backend, recorder


def test_emcy_latches_a_fault_naming_the_error_code(make_drive, make_backend):
    drive, backend, recorder = enabled(make_drive, make_backend)
    drive.inject_fault(0x7500)
    text = wait_for(backend.fault, what="the fault")
    assert text == "drive fault 0x7500 communication error (EMCY)"
    assert drive.state is State.FAULT and drive.applied_torque_nm == 0.0
    wait_for(lambda: drive.value(0x6071) == 0, what="zero target torque")
    # no automatic re-enable: the cause gone, the drive stays in FAULT until a reset
    drive.clear_fault()
    seen = len(recorder.readings)
    wait_for(lambda: len(recorder.readings) >= seen + 50, what="more readings")
    assert drive.state is State.FAULT and backend.fault() == text
    assert drive.value(0x6040) == 0x0000  # disable voltage, no reset edge
    assert backend.reset_fault() is False  # started
    assert wait_for(backend.reset_fault, what="the drive enabled again")
    assert backend.fault() is None and drive.state is State.OPERATION_ENABLED
    assert drive.transitions[-4:] == [
        State.SWITCH_ON_DISABLED,
        State.READY_TO_SWITCH_ON,
        State.SWITCHED_ON,
        State.OPERATION_ENABLED,
    ]
    assert drive.emcy_sent == [0x7500, 0x0000]  # the fault, then its reset


def test_the_fault_bit_alone_is_a_fault_read_from_0x603f(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend)
    drive.inject_fault(0x4310, emcy=False)
    text = wait_for(
        lambda: (backend.fault() or "").startswith("drive fault 0x4310") and backend.fault(),
        what="the error code",
    )
    assert text == "drive fault 0x4310 excess temperature of the drive (statusword 0x0218)"
    assert drive.emcy_sent == []


def test_a_reset_while_the_cause_stays_fails_and_keeps_the_torque_off(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend, **{"canopen.enable_timeout_s": 0.2})
    drive.inject_fault(0x2310)
    wait_for(backend.fault, what="the fault")
    assert backend.reset_fault() is False
    text = wait_for(
        lambda: (backend.fault() or "").startswith("fault reset failed") and backend.fault(),
        what="the failed reset",
    )
    assert text == "fault reset failed: the drive stayed in FAULT"
    assert drive.state is State.FAULT and drive.applied_torque_nm == 0.0


def test_enable_names_the_state_it_stuck_in(make_drive, make_backend):
    drive = make_drive()
    backend, recorder = opened(make_backend, **{"canopen.enable_timeout_s": 0.2})
    wait_for(lambda: recorder.readings, what="a reading")
    drive.inject_fault(0x3220)
    wait_for(backend.fault, what="the fault")
    with pytest.raises(CanopenError, match="not enabled: drive fault 0x3220 DC link under voltage"):
        backend.enable()


def test_a_lost_drive_heartbeat_is_a_fault(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend)
    drive.node.nmt.stop_heartbeat()
    text = wait_for(backend.fault, what="the fault")
    assert text == "no heartbeat from drive 1 for 0.3 s"
    wait_for(lambda: drive.state is State.SWITCH_ON_DISABLED, what="the drive disabled")
    assert backend.reset_fault() is False  # refused: the heartbeat is still missing


def test_missing_tpdos_are_a_fault(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend)
    backend._network.sync.stop()  # no SYNC, no TPDO
    text = wait_for(backend.fault, what="the fault")
    assert text == "no TPDO for 0.3 s"
    assert backend.reset_fault() is False  # refused while no TPDO arrives


def test_a_driver_that_dies_leaves_the_drive_disabled(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend)
    backend._abandon()  # as a kill -9: no close sequence, the heartbeat and SYNC just stop
    wait_for(lambda: drive.state is State.FAULT, timeout=2.0, what="the drive's own fault")
    assert drive.emcy_sent == [0x8130]  # heartbeat error
    assert drive.applied_torque_nm == 0.0
    assert drive.transitions[-2:] == [State.OPERATION_ENABLED, State.FAULT]


def test_close_leaves_the_drive_pre_operational_and_not_consuming(make_drive, make_backend):
    drive, backend, _ = enabled(make_drive, make_backend)
    backend.close()
    wait_for(lambda: drive.nmt_state == "PRE-OPERATIONAL", what="NMT pre-operational")
    assert drive.state is State.SWITCH_ON_DISABLED
    assert drive.value(0x1016, 1) == 0
    assert drive.emcy_sent == []
