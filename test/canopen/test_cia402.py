"""The CiA 402 tables and state machine, against the profile's own bit patterns (CiA 402-2)."""

from __future__ import annotations

import pytest

from rfsea_ros.canopen import cia402
from rfsea_ros.canopen.cia402 import State, Target

# Statuswords as drives report them (remote bit 9, voltage bit 4), from the profile's table.
REPORTED = {
    0x0250: State.SWITCH_ON_DISABLED,
    0x0231: State.READY_TO_SWITCH_ON,
    0x0233: State.SWITCHED_ON,
    0x0237: State.OPERATION_ENABLED,
    0x0217: State.QUICK_STOP_ACTIVE,
    0x021F: State.FAULT_REACTION_ACTIVE,
    0x0218: State.FAULT,
    0x0200: State.NOT_READY_TO_SWITCH_ON,
}


@pytest.mark.parametrize("statusword,state", REPORTED.items())
def test_statusword_names_the_state(statusword, state):
    assert cia402.state_of(statusword) is state
    assert cia402.state_of(statusword | cia402.STATUS_WARNING | 0x0400) is state


@pytest.mark.parametrize("state", list(State))
def test_the_simulated_statusword_reads_back_as_its_state(state):
    assert cia402.state_of(cia402.statusword_of(state)) is state


def test_bring_up_is_shutdown_switch_on_enable_operation():
    state, previous, sent = State.SWITCH_ON_DISABLED, 0, []
    for _ in range(5):
        word = cia402.controlword_toward(state, Target.ENABLED, previous=previous)
        sent.append(word)
        state, previous = cia402.next_state(state, word, previous, fault=False), word
    assert sent[:3] == [0x06, 0x07, 0x0F]
    assert state is State.OPERATION_ENABLED
    assert sent[3:] == [0x0F, 0x0F]  # held


def test_a_fault_is_left_only_on_a_fault_reset_edge_once_its_cause_is_gone():
    # without a reset asked, the master sends disable voltage to a drive in FAULT
    assert cia402.controlword_toward(State.FAULT, Target.ENABLED) == cia402.DISABLE_VOLTAGE
    assert cia402.controlword_toward(State.FAULT, Target.ENABLED, fault_reset=True) == 0x80
    # the cause still present: the edge does nothing
    assert cia402.next_state(State.FAULT, 0x80, 0x00, fault=True) is State.FAULT
    # bit 7 held high is no edge
    assert cia402.next_state(State.FAULT, 0x80, 0x80, fault=False) is State.FAULT
    assert cia402.next_state(State.FAULT, 0x80, 0x00, fault=False) is State.SWITCH_ON_DISABLED


def test_a_fault_goes_through_fault_reaction_to_fault_from_any_state():
    for state in (State.OPERATION_ENABLED, State.SWITCHED_ON, State.SWITCH_ON_DISABLED):
        reaction = cia402.next_state(state, 0x0F, 0x0F, fault=True)
        assert reaction is State.FAULT_REACTION_ACTIVE
        assert cia402.next_state(reaction, 0x0F, 0x0F, fault=True) is State.FAULT


def test_quick_stop_then_disable_voltage():
    stopped = cia402.next_state(State.OPERATION_ENABLED, cia402.QUICK_STOP, 0x0F, fault=False)
    assert stopped is State.QUICK_STOP_ACTIVE
    # enabling again from quick stop goes through disable voltage first
    assert cia402.controlword_toward(stopped, Target.ENABLED) == cia402.DISABLE_VOLTAGE
    assert cia402.next_state(stopped, 0x00, 0x02, fault=False) is State.SWITCH_ON_DISABLED


def test_shutdown_from_operation_enabled_is_ready_to_switch_on():
    assert cia402.next_state(State.OPERATION_ENABLED, 0x06, 0x0F, fault=False) is (
        State.READY_TO_SWITCH_ON
    )
    assert cia402.controlword_toward(State.OPERATION_ENABLED, Target.READY) == cia402.SHUTDOWN


def test_error_codes_are_spelled_out():
    assert cia402.describe_error(0x7500) == "0x7500 communication error"
    assert cia402.describe_error(0x8130) == "0x8130 life guard or heartbeat error"
    assert cia402.describe_error(0x2311) == "0x2311 current (class 0x2000)"
    assert cia402.describe_error(0x0001) == "0x0001 unknown error code"


def test_an_unknown_statusword_is_refused():
    with pytest.raises(cia402.UnknownState, match="0x0001"):
        cia402.state_of(0x0001)
