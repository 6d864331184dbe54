"""Bring one CiA 402 drive up as the driver would, without ROS, and print what it reports.

    python -m rfsea_ros.canopen.check --channel can0 --node-id 1 [--eds FILE] [--seconds 10]
                                      [--enable]

It configures the drive exactly as ``actuator_driver -p backend:=canopen``
does (SDO checks, the PDO mapping read back, mode 10, heartbeats), then
prints ten times a second its state and the two encoders' counts: turn the
motor and push the load by hand and check the signs (the motor and the
spring encoder must count up when the load moves +x).  ``--enable`` takes it
to OPERATION ENABLED at zero torque; ``--reset`` resets a fault whose cause
is gone (controlword bit 7 edge) and enables it.  A fault is printed with its error
code.  Every mistake or bus problem is one line and exit status 1.
"""

from __future__ import annotations

import argparse
import sys
import time

from rfsea_core.errors import RfseaError

from ..nodes.backends import EncoderReading


def main(argv: list[str] | None = None) -> int:
    """The check; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m rfsea_ros.canopen.check",
        description="Bring one CiA 402 drive up as actuator_driver does and print its readings.",
    )
    parser.add_argument("--interface", default="socketcan", help="python-can interface")
    parser.add_argument("--channel", default="can0", help="python-can channel")
    parser.add_argument("--bitrate", type=int, default=1000000, help="bit/s")
    parser.add_argument("--udp-port", type=int, default=43113, help="udp_multicast port")
    parser.add_argument("--node-id", type=int, default=1, help="the drive's node id")
    parser.add_argument("--eds", default="", help="the drive's EDS or DCF")
    parser.add_argument("--sync-period", type=float, default=0.001, help="SYNC period, s")
    parser.add_argument("--tpdo-timeout", type=float, default=0.1, help="TPDO timeout, s")
    parser.add_argument("--seconds", type=float, default=10.0, help="how long to print, s")
    parser.add_argument("--enable", action="store_true", help="enable the drive at zero torque")
    parser.add_argument(
        "--reset", action="store_true", help="reset a drive fault (its cause removed), then enable"
    )
    args = parser.parse_args(argv)
    from .backend import CanopenBackend

    values = {
        "axis": "x",
        "canopen.interface": args.interface,
        "canopen.channel": args.channel,
        "canopen.bitrate": args.bitrate,
        "canopen.udp_port": args.udp_port,
        "canopen.node_id": args.node_id,
        "canopen.eds_file": args.eds,
        "canopen.sync_period_s": args.sync_period,
        "canopen.tpdo_timeout_s": args.tpdo_timeout,
    }
    latest: list[EncoderReading] = []
    try:
        backend = CanopenBackend(values)

        def on_reading(reading: EncoderReading) -> None:
            latest[:] = [reading]
            backend.write_current(0.0)

        backend.open(None, "x", on_reading)
    except RfseaError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    try:
        vendor, product, revision = backend.identity
        print(
            f"drive {args.node_id}: vendor 0x{vendor:08X} product 0x{product:08X} "
            f"revision 0x{revision:08X}, rated torque {backend.rated_torque_nm * 1000:g} mN m",
            flush=True,
        )
        if args.reset:
            deadline = time.monotonic() + 2.0
            while backend.state is None and time.monotonic() < deadline:
                time.sleep(0.01)
            deadline = time.monotonic() + 3.0
            if backend.fault() is None:
                backend.enable()  # no fault to reset
            while not backend.reset_fault():
                if time.monotonic() > deadline:
                    raise RfseaError(f"fault reset failed: {backend.fault() or 'no answer'}")
                time.sleep(0.01)
            print(f"drive {args.node_id}: fault reset, OPERATION ENABLED", flush=True)
        elif args.enable:
            backend.enable()
            print(f"drive {args.node_id}: OPERATION ENABLED at zero torque", flush=True)
        end = time.monotonic() + args.seconds
        while time.monotonic() < end:
            time.sleep(0.1)
            fault = backend.fault()
            state = backend.state.label if backend.state else "no statusword yet"
            if latest:
                reading = latest[0]
                print(
                    f"{state:24s} motor {reading.motor_counts:+12.0f}  "
                    f"spring {reading.spring_counts:+12.0f}  readings {backend.readings}"
                    + (f"  FAULT: {fault}" if fault else ""),
                    flush=True,
                )
    except RfseaError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        pass
    finally:
        backend.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
