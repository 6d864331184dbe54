"""PDO mapping entries and packing, and the canopen.* parameters' validation."""

from __future__ import annotations

import struct

import pytest

from rfsea_core.errors import ParameterError
from rfsea_ros.canopen.pdo import (
    MappedObject,
    ObjectAddress,
    PdoLayout,
    entry_address,
    parse_address,
)
from rfsea_ros.canopen.settings import canopen_settings


def test_mapping_entries_follow_cia_301():
    position = MappedObject(ObjectAddress(0x6064), 32, True)
    spring = MappedObject(ObjectAddress(0x60E4, 1), 32, True)
    assert position.entry == 0x60640020
    assert spring.entry == 0x60E40120
    assert entry_address(0x60410010) == (ObjectAddress(0x6041), 16)


def test_layout_packs_little_endian_and_wraps_to_size():
    layout = PdoLayout(
        [
            MappedObject(ObjectAddress(0x6041), 16, False),
            MappedObject(ObjectAddress(0x6064), 32, True),
            MappedObject(ObjectAddress(0x6077), 16, True),
        ]
    )
    data = layout.pack([0x0237, -123456, -5])
    assert data == struct.pack("<Hih", 0x0237, -123456, -5)
    assert layout.unpack(data) == (0x0237, -123456, -5)
    assert layout.unpack(layout.pack([0x1_0001, 2**31, 0]))[:2] == (1, -(2**31))
    with pytest.raises(ValueError, match="mapped 8"):
        layout.unpack(data[:4])


def test_a_pdo_holds_eight_bytes():
    objects = [MappedObject(ObjectAddress(0x6064 + i), 32, True) for i in range(3)]
    with pytest.raises(ParameterError, match="12 bytes"):
        PdoLayout(objects)


@pytest.mark.parametrize(
    "text,address",
    [
        ("0x6064", (0x6064, 0)),
        ("0x60E4:01", (0x60E4, 1)),
        ("0x60e4:0A", (0x60E4, 10)),
        ("24676", (0x6064, 0)),
    ],
)
def test_object_addresses(text, address):
    assert parse_address(text, "p") == address


@pytest.mark.parametrize("text", ["6064h", "0x6064:", "0x0100", "0x60E4:100", ""])
def test_bad_object_addresses_name_the_parameter(text):
    with pytest.raises(ParameterError, match="'canopen.motor_position'"):
        parse_address(text, "canopen.motor_position")


def test_default_settings():
    settings = canopen_settings({})
    assert (settings.interface, settings.channel, settings.bitrate) == (
        "socketcan",
        "can0",
        1000000,
    )
    assert settings.node_id == 1 and settings.heartbeat_node_id == 65
    assert settings.spring_position == (0x60E4, 1)
    assert settings.eds_file.endswith("cia402_drive.eds")


@pytest.mark.parametrize("channel", ["239.74.163.2", "ff02::1", "ff15::7079:1", "can0"])
def test_udp_multicast_takes_only_an_interface_local_group(channel):
    with pytest.raises(ParameterError, match="interface-local IPv6 group"):
        canopen_settings({"canopen.interface": "udp_multicast", "canopen.channel": channel})
    ok = canopen_settings({"canopen.interface": "udp_multicast", "canopen.channel": "ff01::7079:1"})
    assert ok.bus_arguments() == {
        "interface": "udp_multicast",
        "channel": "ff01::7079:1",
        "fd": False,
        "port": 43113,
    }


@pytest.mark.parametrize(
    "values,match",
    [
        ({"canopen.node_id": 0}, "'canopen.node_id'"),
        ({"canopen.node_id": 128}, "'canopen.node_id'"),
        ({"canopen.heartbeat_node_id": 1}, "must differ"),
        ({"canopen.heartbeat_timeout_s": 0.1}, "'canopen.heartbeat_timeout_s'"),
        ({"canopen.tpdo_timeout_s": 0.001}, "'canopen.tpdo_timeout_s'"),
        ({"canopen.sync_period_s": -1.0}, "'canopen.sync_period_s'"),
        ({"canopen.eds_file": "/nonexistent.eds"}, "'canopen.eds_file'"),
        ({"canopen.statusword": "status"}, "'canopen.statusword'"),
        ({"canopen.vendor_id": -1}, "'canopen.vendor_id'"),
    ],
)
def test_bad_settings_are_one_line_errors(values, match):
    with pytest.raises(ParameterError, match=match) as info:
        canopen_settings(values)
    assert "\n" not in str(info.value)
