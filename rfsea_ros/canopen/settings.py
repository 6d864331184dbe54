"""The ``canopen.*`` parameters of the driver, and their validation into :class:`CanopenSettings`.

No bus library is imported here: the driver declares these parameters
whatever its backend, and only ``backend:=canopen`` reads them.
"""

from __future__ import annotations

import ipaddress
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from rfsea_core.errors import ParameterError
from rfsea_core.validation import finite_number, positive_integer

from ..ros.parameters import Setting
from .pdo import ObjectAddress, parse_address

#: The simulated drive's EDS, shipped in config/ (installed to share/rfsea_ros/config).
DEFAULT_EDS = "cia402_drive.eds"

#: The one kind of multicast group ``udp_multicast`` may use here: interface-local IPv6.
LOCAL_GROUP_EXAMPLE = "ff01::7079:1"

SETTINGS = (
    Setting(
        "canopen.interface",
        "socketcan",
        "python-can interface of the CAN bus: socketcan (a lab PC), udp_multicast or virtual",
    ),
    Setting(
        "canopen.channel",
        "can0",
        f"python-can channel: can0; udp_multicast: an interface-local group, {LOCAL_GROUP_EXAMPLE}",
    ),
    Setting("canopen.bitrate", 1000000, "CAN bitrate, bit/s"),
    Setting("canopen.udp_port", 43113, "udp_multicast only: the UDP port of the shared bus"),
    Setting("canopen.node_id", 1, "CANopen node id of this axis's drive, 1-127"),
    Setting(
        "canopen.heartbeat_node_id",
        0,
        "node id of the driver's own heartbeat, which the drive consumes (0: 64 + node_id)",
    ),
    Setting(
        "canopen.eds_file",
        "",
        f"EDS or DCF of the drive ('': the simulated drive's config/{DEFAULT_EDS})",
    ),
    Setting("canopen.sync_period_s", 0.001, "SYNC period, the sampling period, s"),
    Setting(
        "canopen.sync_producer",
        True,
        "this driver sends the SYNC (false for the second axis on a shared bus)",
    ),
    Setting(
        "canopen.heartbeat_period_s",
        0.1,
        "heartbeat period of the driver and of the drive, s",
    ),
    Setting(
        "canopen.heartbeat_timeout_s",
        0.3,
        "a heartbeat missing this long is a fault, both ways (the drive disables itself), s",
    ),
    Setting("canopen.tpdo_timeout_s", 0.1, "no TPDO for this long is a fault, s"),
    Setting("canopen.enable_timeout_s", 1.0, "OPERATION ENABLED within this, or activate fails, s"),
    Setting("canopen.vendor_id", 0, "expected identity vendor id, 0x1018:01 (0: any)"),
    Setting("canopen.product_code", 0, "expected identity product code, 0x1018:02 (0: any)"),
    Setting("canopen.controlword", "0x6040", "RPDO object: controlword"),
    Setting("canopen.target_torque", "0x6071", "RPDO object: target torque, per mille"),
    Setting("canopen.statusword", "0x6041", "TPDO object: statusword"),
    Setting("canopen.motor_position", "0x6064", "TPDO object: motor encoder, counts"),
    Setting("canopen.torque_actual", "0x6077", "TPDO object: actual torque, per mille"),
    Setting(
        "canopen.spring_position",
        "0x60E4:01",
        "TPDO object: spring encoder, counts (additional position actual value)",
    ),
)


@dataclass(frozen=True)
class CanopenSettings:
    """The validated ``canopen.*`` parameters of one axis's drive (periods in s)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1000000
    udp_port: int = 43113
    node_id: int = 1
    heartbeat_node_id: int = 65
    eds_file: str = ""
    sync_period_s: float = 0.001
    sync_producer: bool = True
    heartbeat_period_s: float = 0.1
    heartbeat_timeout_s: float = 0.3
    tpdo_timeout_s: float = 0.1
    enable_timeout_s: float = 1.0
    vendor_id: int = 0
    product_code: int = 0
    controlword: ObjectAddress = ObjectAddress(0x6040)
    target_torque: ObjectAddress = ObjectAddress(0x6071)
    statusword: ObjectAddress = ObjectAddress(0x6041)
    motor_position: ObjectAddress = ObjectAddress(0x6064)
    torque_actual: ObjectAddress = ObjectAddress(0x6077)
    spring_position: ObjectAddress = ObjectAddress(0x60E4, 1)

    def bus_arguments(self) -> dict[str, Any]:
        """The keyword arguments of ``can.Bus`` for this bus."""
        arguments: dict[str, Any] = {"interface": self.interface, "channel": self.channel}
        if self.interface == "udp_multicast":
            arguments.update(fd=False, port=self.udp_port)
        elif self.interface != "virtual":
            arguments["bitrate"] = self.bitrate
        return arguments


def _node_id(value: Any, name: str) -> int:
    node_id = positive_integer(value, name)
    if node_id > 127:
        raise ParameterError(f"parameter '{name}' must be a node id 1-127, got {value!r}")
    return node_id


def check_channel(interface: str, channel: str) -> None:
    """ParameterError unless a udp_multicast channel is an interface-local IPv6 group.

    Such a group (ff01::/16, ff11::...) never leaves this machine; any other
    group, python-can's default IPv4 one included, goes out on the network.
    """
    if interface != "udp_multicast":
        return
    try:
        address = ipaddress.IPv6Address(channel)
    except ValueError:
        address = None
    if address is None or not address.is_multicast or (int(address) >> 112) & 0x000F != 1:
        raise ParameterError(
            f"parameter 'canopen.channel': udp_multicast needs an interface-local IPv6 group "
            f"such as {LOCAL_GROUP_EXAMPLE} (it never leaves this machine), got {channel!r}"
        )


def canopen_settings(values: Mapping[str, Any]) -> CanopenSettings:
    """CanopenSettings from the driver's parameter values; ParameterError naming a bad one."""
    interface = str(values.get("canopen.interface", "socketcan")).strip()
    channel = str(values.get("canopen.channel", "can0")).strip()
    if not interface or not channel:
        raise ParameterError(
            "parameters 'canopen.interface' and 'canopen.channel' may not be empty"
        )
    check_channel(interface, channel)
    node_id = _node_id(values.get("canopen.node_id", 1), "canopen.node_id")
    heartbeat_id = values.get("canopen.heartbeat_node_id", 0)
    if heartbeat_id == 0:
        heartbeat_id = 64 + node_id if node_id <= 63 else node_id - 63
    heartbeat_id = _node_id(heartbeat_id, "canopen.heartbeat_node_id")
    if heartbeat_id == node_id:
        raise ParameterError("parameter 'canopen.heartbeat_node_id' must differ from the drive's")
    eds_file = str(values.get("canopen.eds_file", "")).strip() or str(default_eds_path())
    if not Path(eds_file).is_file():
        raise ParameterError(f"parameter 'canopen.eds_file': no file {eds_file!r}")

    def period(name: str, default: float) -> float:
        return finite_number(values.get(name, default), name, positive=True)

    sync_period = period("canopen.sync_period_s", 0.001)
    heartbeat_period = period("canopen.heartbeat_period_s", 0.1)
    heartbeat_timeout = period("canopen.heartbeat_timeout_s", 0.3)
    tpdo_timeout = period("canopen.tpdo_timeout_s", 0.1)
    if heartbeat_timeout <= heartbeat_period:
        raise ParameterError(
            "parameter 'canopen.heartbeat_timeout_s' must exceed canopen.heartbeat_period_s"
        )
    if tpdo_timeout < 2 * sync_period:
        raise ParameterError("parameter 'canopen.tpdo_timeout_s' must be at least two SYNC periods")
    if not math.isclose(heartbeat_period * 1000, round(heartbeat_period * 1000)):
        raise ParameterError("parameter 'canopen.heartbeat_period_s' must be whole milliseconds")
    addresses = {
        name: parse_address(values.get(f"canopen.{name}", default), f"canopen.{name}")
        for name, default in (
            ("controlword", "0x6040"),
            ("target_torque", "0x6071"),
            ("statusword", "0x6041"),
            ("motor_position", "0x6064"),
            ("torque_actual", "0x6077"),
            ("spring_position", "0x60E4:01"),
        )
    }
    identity = {
        name: positive_integer(values.get(f"canopen.{name}", 0), f"canopen.{name}", minimum=0)
        for name in ("vendor_id", "product_code")
    }
    return CanopenSettings(
        interface=interface,
        channel=channel,
        bitrate=positive_integer(values.get("canopen.bitrate", 1000000), "canopen.bitrate"),
        udp_port=udp_port(values.get("canopen.udp_port", 43113)),
        node_id=node_id,
        heartbeat_node_id=heartbeat_id,
        eds_file=eds_file,
        sync_period_s=sync_period,
        sync_producer=bool(values.get("canopen.sync_producer", True)),
        heartbeat_period_s=heartbeat_period,
        heartbeat_timeout_s=heartbeat_timeout,
        tpdo_timeout_s=tpdo_timeout,
        enable_timeout_s=period("canopen.enable_timeout_s", 1.0),
        **identity,
        **addresses,
    )


def udp_port(value: Any) -> int:
    """A UDP port 1024-65535 (``canopen.udp_port``)."""
    port = positive_integer(value, "canopen.udp_port", minimum=1024)
    if port > 65535:
        raise ParameterError(f"parameter 'canopen.udp_port' must be 1024-65535, got {value!r}")
    return port


def bus_arguments(values: Mapping[str, Any]) -> dict[str, Any]:
    """``can.Bus`` arguments from ``canopen.interface``, ``.channel``, ``.bitrate``, ``.udp_port``.

    What the simulated drives need (they take no other canopen.* setting).
    """
    interface = str(values.get("canopen.interface", "socketcan")).strip()
    channel = str(values.get("canopen.channel", "can0")).strip()
    check_channel(interface, channel)
    return CanopenSettings(
        interface=interface,
        channel=channel,
        bitrate=positive_integer(values.get("canopen.bitrate", 1000000), "canopen.bitrate"),
        udp_port=udp_port(values.get("canopen.udp_port", 43113)),
    ).bus_arguments()


def default_eds_path() -> Path:
    """The simulated drive's EDS: the repository's config/ or the installed share/."""
    source = Path(__file__).resolve().parents[2] / "config" / DEFAULT_EDS
    if source.is_file():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("rfsea_ros")) / "config" / DEFAULT_EDS
    except (ImportError, LookupError):
        return source
