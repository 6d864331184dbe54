#!/usr/bin/env python3
"""The CANopen backend on the simulated drives: loop delay, jitter, bus load, CPU per axis.

    .venv/bin/python scripts/benchmark_canopen.py [--seconds 5] [--busy]

Three processes per rate (1 kHz, then 500 Hz), on python-can's udp_multicast bus on the
interface-local group ff01::7079:1 (never beyond this machine):

- the drives: ``python -m rfsea_ros.canopen.drive_sim --plant none`` (two drives, nothing
  behind them: the RFSEA plant's ~160 us per step is the simulator's cost, not the backend's);
- the master: two CanopenBackend objects as the two drivers hold them (x sends the SYNC),
  each answering every reading with a current command, as the driver does;
- a monitor that receives every frame on the bus and stamps it on arrival.

From the monitor's frames: the loop delay SYNC -> last TPDO -> RPDO of each axis and its
jitter, the SYNC period's jitter, and the load those frames would put on a 1 Mbit/s CAN bus
(each frame's exact length, bit stuffing and CRC included: rfsea_ros.canopen.busload).  From
the master: readings per second per axis, the time to OPERATION ENABLED and its CPU per
axis.  Then the master is killed with SIGKILL and the time until the drive's heartbeat
consumer sends its EMCY (0x8130) is measured.  ``--busy`` keeps one core busy meanwhile.

Targets (exit status 1 if one is missed): readings >= 90 % of the SYNC rate per axis,
OPERATION ENABLED within 1 s, the drive disabled within 0.5 s of the kill.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

GROUP = "ff01::7079:1"
NODES = (1, 2)
AXES = ("x", "y")


def bus(port: int):
    """A python-can bus on the benchmark's interface-local group."""
    import can

    return can.Bus(interface="udp_multicast", channel=GROUP, port=port, fd=False)


# -- the roles -------------------------------------------------------------------------------
def run_monitor(port: int, seconds: float) -> dict:
    """Receive every frame for ``seconds``; the statistics as a dict."""
    from rfsea_ros.canopen.busload import frame_bits

    monitor = bus(port)
    print("ready", flush=True)
    frames = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        msg = monitor.recv(timeout=0.05)
        if msg is not None:
            frames.append((time.perf_counter(), msg.arbitration_id, bytes(msg.data)))
    monitor.shutdown()
    if len(frames) < 2:
        return {"frames": len(frames)}
    duration = frames[-1][0] - frames[0][0]
    bits = sum(frame_bits(can_id, data) for _, can_id, data in frames)
    syncs = [t for t, can_id, _ in frames if can_id == 0x80]
    periods = [b - a for a, b in zip(syncs, syncs[1:])]
    result: dict = {
        "frames": len(frames),
        "frames_per_s": len(frames) / duration,
        "bits_per_s": bits / duration,
        "sync_per_s": len(syncs) / duration,
        "sync_period_jitter_us": statistics.pstdev(periods) * 1e6 if len(periods) > 1 else 0.0,
        "kinds_per_s": {},
        "axes": {},
    }
    kinds = {"SYNC": [0x80], "heartbeat": [0x700 + n for n in (*NODES, 65, 66)]}
    for node in NODES:
        kinds[f"TPDO1 {node}"] = [0x180 + node]
        kinds[f"TPDO2 {node}"] = [0x280 + node]
        kinds[f"RPDO1 {node}"] = [0x200 + node]
    for kind, ids in kinds.items():
        these = [(can_id, data) for _, can_id, data in frames if can_id in ids]
        result["kinds_per_s"][kind] = {
            "frames": len(these) / duration,
            "bits_per_s": sum(frame_bits(i, d) for i, d in these) / duration,
        }
    for node, axis in zip(NODES, AXES):
        tpdo_delays, loop_delays = [], []
        index = 0
        events = [
            (t, can_id) for t, can_id, _ in frames if can_id in (0x80, 0x280 + node, 0x200 + node)
        ]
        last_sync = None
        tpdo_seen = False
        for t, can_id in events:
            if can_id == 0x80:
                last_sync, tpdo_seen = t, False
            elif last_sync is not None and can_id == 0x280 + node and not tpdo_seen:
                tpdo_delays.append(t - last_sync)
                tpdo_seen = True
            elif last_sync is not None and can_id == 0x200 + node and tpdo_seen:
                loop_delays.append(t - last_sync)
                last_sync = None  # one loop per SYNC
            index += 1
        result["axes"][axis] = {
            "loops": len(loop_delays),
            "tpdo_delay_median_us": statistics.median(tpdo_delays) * 1e6 if tpdo_delays else None,
            "loop_delay_median_us": statistics.median(loop_delays) * 1e6 if loop_delays else None,
            "loop_delay_p99_us": quantile(loop_delays, 0.99) * 1e6 if loop_delays else None,
            "loop_delay_jitter_us": statistics.pstdev(loop_delays) * 1e6
            if len(loop_delays) > 1
            else None,
        }
    return result


def quantile(values: list[float], q: float) -> float:
    """The q-quantile of values (nearest rank)."""
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def run_master(port: int, period: float, seconds: float) -> dict:
    """Two backends as the two drivers: enable, answer every reading, measure; a dict."""
    from rfsea_core.errors import RfseaError
    from rfsea_ros.canopen.backend import CanopenBackend

    backends = []
    for node, axis in reversed(list(zip(NODES, AXES))):  # y first: x then starts the SYNC
        backend = CanopenBackend(
            {
                "axis": axis,
                "canopen.interface": "udp_multicast",
                "canopen.channel": GROUP,
                "canopen.udp_port": port,
                "canopen.node_id": node,
                "canopen.sync_period_s": period,
                "canopen.sync_producer": axis == "x",
                "canopen.tpdo_timeout_s": 0.5,
            }
        )

        def answer(reading, backend=backend):
            backend.write_current(0.2)

        backend.open(None, axis, answer)
        backends.append(backend)
    backends.reverse()
    enable_s = []
    errors = []
    for backend in backends:
        start = time.monotonic()
        try:
            backend.enable()
        except RfseaError as err:
            errors.append(str(err))
        enable_s.append(time.monotonic() - start)
    before = [b.readings for b in backends]
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu_before = usage.ru_utime + usage.ru_stime
    start = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - start
    usage = resource.getrusage(resource.RUSAGE_SELF)
    cpu = usage.ru_utime + usage.ru_stime - cpu_before
    faults = [b.fault() for b in backends]
    readings = [(b.readings - n) / elapsed for b, n in zip(backends, before)]
    for backend in backends:
        backend.close()
    return {
        "enable_s": enable_s,
        "readings_per_s": readings,
        "cpu_core_fraction": cpu / elapsed,
        "faults": faults,
        "errors": errors,
    }


# -- the orchestration -------------------------------------------------------------------------
def spawn(*arguments: str) -> subprocess.Popen:
    """A Python subprocess in the repository, its output piped."""
    return subprocess.Popen(
        [sys.executable, *arguments],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_line(process: subprocess.Popen, text: str, timeout: float = 30.0) -> None:
    """Read the process's output until a line holds ``text``; exit with a reason if never."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = process.stdout.readline()
        if text in line:
            return
        if not line and process.poll() is not None:
            break
    raise SystemExit(f"error: {process.args[1:3]} did not print {text!r}")


def one_rate(rate_hz: float, seconds: float, port: int) -> tuple[dict, dict]:
    """The drives, the master and the monitor at one SYNC rate; their results."""
    period = 1.0 / rate_hz
    drives = spawn(
        "-m",
        "rfsea_ros.canopen.drive_sim",
        "--udp-port",
        str(port),
        "--node-ids",
        *map(str, NODES),
        "--period",
        str(period),
        "--plant",
        "none",  # the plant's 160 us per step is the simulator's cost, not the backend's
    )
    try:
        wait_line(drives, "ready")
        script = str(Path(__file__).resolve())
        master = spawn(
            script,
            "--role",
            "master",
            "--port",
            str(port),
            "--period",
            str(period),
            "--seconds",
            str(seconds + 1.0),
        )
        time.sleep(1.5)  # configured and enabled
        monitor = spawn(script, "--role", "monitor", "--port", str(port), "--seconds", str(seconds))
        monitor_out, _ = monitor.communicate(timeout=seconds + 60)
        master_out, _ = master.communicate(timeout=seconds + 60)
    finally:
        drives.send_signal(signal.SIGTERM)
        drives.wait(timeout=10)
    return last_json(master_out), last_json(monitor_out)


def last_json(output: str) -> dict:
    """The last JSON line of a role's output."""
    for line in reversed(output.splitlines()):
        if line.startswith("{"):
            return json.loads(line)
    raise SystemExit(f"error: no result in\n{output}")


def kill_delay(port: int) -> float:
    """SIGKILL a driver's process; seconds until the drive's heartbeat-error EMCY arrives."""
    drives = spawn("-m", "rfsea_ros.canopen.drive_sim", "--udp-port", str(port), "--node-ids", "1")
    try:
        wait_line(drives, "ready")
        listener = bus(port)
        master = spawn(
            "-m",
            "rfsea_ros.canopen.check",
            "--interface",
            "udp_multicast",
            "--channel",
            GROUP,
            "--udp-port",
            str(port),
            "--enable",
            "--seconds",
            "60",
            "--tpdo-timeout",
            "0.5",
        )
        wait_line(master, "OPERATION ENABLED")
        time.sleep(0.5)
        while listener.recv(timeout=0.0) is not None:
            pass
        killed = time.perf_counter()
        os.kill(master.pid, signal.SIGKILL)
        master.wait(timeout=10)
        deadline = killed + 5.0
        while time.perf_counter() < deadline:
            msg = listener.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == 0x81 and msg.data[:2] == b"\x30\x81":
                listener.shutdown()
                return time.perf_counter() - killed
        listener.shutdown()
        return float("inf")
    finally:
        drives.send_signal(signal.SIGTERM)
        drives.wait(timeout=10)


def busy_core() -> subprocess.Popen:
    """A process that keeps one core busy."""
    return subprocess.Popen([sys.executable, "-c", "while True: pass"])


def main() -> int:
    """The benchmark (or one of its roles); the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n", 1)[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="measured seconds per rate")
    parser.add_argument("--busy", action="store_true", help="keep one core busy meanwhile")
    parser.add_argument("--role", choices=("master", "monitor"), help=argparse.SUPPRESS)
    parser.add_argument("--port", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--period", type=float, default=0.001, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.role == "monitor":
        print(json.dumps(run_monitor(args.port, args.seconds)), flush=True)
        return 0
    if args.role == "master":
        print(json.dumps(run_master(args.port, args.period, args.seconds)), flush=True)
        return 0
    port = 44000 + os.getpid() % 1000
    load = busy_core() if args.busy else None
    ok = True
    try:
        print(
            f"CANopen backend on the simulated drives, two axes, {args.seconds:g} s per rate"
            + (", one core busy" if load else "")
        )
        for rate in (1000.0, 500.0):
            master, monitor = one_rate(rate, args.seconds, port)
            print(
                f"\n{rate:g} Hz SYNC ({monitor.get('sync_per_s', 0):.0f} SYNC/s seen, "
                f"period jitter {monitor.get('sync_period_jitter_us', 0):.0f} us std)"
            )
            for axis, readings, enable in zip(AXES, master["readings_per_s"], master["enable_s"]):
                a = monitor["axes"][axis]
                print(
                    f"  axis {axis}: {readings:.0f} readings/s ({readings / rate:.0%} of SYNC), "
                    f"OPERATION ENABLED in {enable * 1000:.0f} ms\n"
                    f"    loop SYNC->TPDO->RPDO median {a['loop_delay_median_us']:.0f} us, "
                    f"p99 {a['loop_delay_p99_us']:.0f} us, jitter "
                    f"{a['loop_delay_jitter_us']:.0f} us std "
                    f"(last TPDO at {a['tpdo_delay_median_us']:.0f} us)"
                )
                ok &= readings >= 0.9 * rate and enable <= 1.0
            load_1m = monitor["bits_per_s"] / 1e6
            print(
                f"  bus load at 1 Mbit/s: {load_1m:.1%} ({monitor['frames_per_s']:.0f} frames/s, "
                f"{monitor['bits_per_s'] / 1000:.0f} kbit/s, stuffing and CRC included)"
            )
            cycle_bits = sum(
                value["bits_per_s"] / value["frames"]
                for kind, value in monitor["kinds_per_s"].items()
                if kind != "heartbeat" and value["frames"] > 0
            )
            print(
                f"  at the full rate, one of each frame per SYNC ({cycle_bits:.0f} bits a cycle, "
                f"their mean lengths as seen): {cycle_bits * rate / 1e6:.1%} of 1 Mbit/s"
            )
            for kind, value in monitor["kinds_per_s"].items():
                print(
                    f"    {kind:10s} {value['frames']:7.0f} frames/s "
                    f"{value['bits_per_s'] / 1000:7.1f} kbit/s"
                )
            print(
                f"  CPU of the master process: {master['cpu_core_fraction']:.0%} of a core, "
                f"{master['cpu_core_fraction'] / 2:.0%} per axis; faults {master['faults']}"
            )
            for error in master["errors"]:
                print(f"  error: {error}")
            ok &= not any(master["faults"]) and not master["errors"]
        delay = kill_delay(port)
        print(
            "\nkill -9 of the driver's process -> the drive's heartbeat EMCY "
            "(0x8130, torque off): "
            f"{delay * 1000:.0f} ms (consumer time 300 ms)"
        )
        ok &= delay <= 0.5
    finally:
        if load is not None:
            load.kill()
    print("\nall targets met" if ok else "\nTARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
