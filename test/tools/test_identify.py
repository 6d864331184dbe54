"""``rfsea identify`` and ``rfsea tune`` on simulated bags: the file, the figure, the refusals.

The stage in the calibration bag is off Table 1 (its true parameters are the
reference), so the written file must hold the stage's values, not Table 1's.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

import rfsea_core
from rfsea_core import identification as ident
from rfsea_core.scenarios import CALIBRATION_TORQUE, SCENARIOS
from rfsea_ros.bag.reader import AxisRecord, StageBag
from rfsea_ros.bag.simulated import write_simulation_bag
from rfsea_ros.cli.main import main

DT = 1e-3

#: The stage in the calibration bags: each identified parameter off Table 1.
STAGE = rfsea_core.ActuatorParams().replace(
    motor_inertia=0.8e-5,
    motor_damping=0.45e-4,
    load_mass=33.0,
    load_damping=150.0,
    spring_mass=8.0,
    spring_damping=120.0,
    spring_stiffness=110_000.0,
)


def calibration_bag(path: Path, duration_s: float, torque=CALIBRATION_TORQUE) -> Path:
    run = rfsea_core.simulate(
        STAGE, int(round(duration_s / DT)), DT, motor_torque=torque, substeps=1, seed=2
    )
    return write_simulation_bag(path, {"x": run}, {"x": STAGE})


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("identify")
    weak = ident.CalibrationExcitation(peak_torque=2e-5)
    return {
        "good": calibration_bag(root / "good", 12.0),
        "short": calibration_bag(root / "short", 6.0),
        "weak": calibration_bag(root / "weak", 12.0, weak),
        "clipped": calibration_bag(
            root / "clipped", 2.0, lambda t: np.clip(CALIBRATION_TORQUE(t), -0.02, 0.02)
        ),
        "chirp": calibration_bag(
            root / "chirp",
            20.0,
            lambda t: 0.05 * signal.chirp(t, 0.5, 20.0, 40.0, method="logarithmic"),
        ),
        "drive": calibration_bag(
            root / "drive",
            12.0,
            lambda t: STAGE.torque_constant * SCENARIOS["thesis_drive"].motor_current(t),
        ),
    }


def one_line_error(capsys, status: int, *fragments: str) -> str:
    captured = capsys.readouterr()
    assert status == 1, captured.out + captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def test_identify_writes_a_file_that_load_params_and_replay_accept(bags, sim_bag, tmp_path):
    output = tmp_path / "params.yaml"
    result = subprocess.run(
        [sys.executable, "-m", "rfsea_ros.cli", "identify", str(bags["good"]), "-o", str(output)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    for name in ident.IDENTIFIED:
        assert name in result.stdout
    assert "load cell reads no force" in result.stdout  # a calibration is load free
    identified = rfsea_core.load_params(output, "x")
    for name in ident.IDENTIFIED:
        target = 0.02 if name in ("load_mass", "spring_stiffness") else 0.05
        assert getattr(identified, name) == pytest.approx(getattr(STAGE, name), rel=target), name
    # what was given stays exact; the axis not in the bag is Table 1's
    assert identified.motor_angle_quantum == STAGE.motor_angle_quantum
    assert rfsea_core.load_params(output, "y") == rfsea_core.ActuatorParams()
    assert (tmp_path / "params_x_frf.png").stat().st_size > 10_000
    replayed = subprocess.run(
        [
            sys.executable,
            "-m",
            "rfsea_ros.cli",
            "replay",
            str(sim_bag),
            "-o",
            str(tmp_path / "r"),
            "--params",
            str(output),
            "-q",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert replayed.returncode == 0, replayed.stderr


def test_identify_with_a_fixed_parameter_and_the_output_rules(bags, tmp_path, capsys):
    output = tmp_path / "p.yaml"
    status = main(
        [
            "identify",
            str(bags["good"]),
            "-o",
            str(output),
            "--fix",
            "Ml=33",
            "--no-plot",
            "--axis",
            "x",
        ]
    )
    assert status == 0, capsys.readouterr().err
    assert rfsea_core.load_params(output, "x").load_mass == 33.0
    assert "fixed load_mass" in output.read_text()
    capsys.readouterr()
    before = output.read_text()
    status = main(["identify", str(bags["good"]), "-o", str(output), "--no-plot"])
    one_line_error(capsys, status, "exists; pass --overwrite")
    assert output.read_text() == before
    assert not list(tmp_path.glob(".p.yaml.*"))  # no temporary left behind


@pytest.mark.parametrize(
    ("bag", "options", "fragments"),
    [
        ("short", [], ("axis x: record too short", "record at least 11 s")),
        ("weak", [], ("too little excitation", "raise the excitation's amplitude")),
        ("clipped", [], ("motor torque is clipped", "lower the excitation's amplitude")),
        ("good", ["--travel", "0.002"], ("end of its travel", "raise its lowest frequency")),
        ("good", ["--fix", "Nm=7000"], ("--fix takes NAME=VALUE",)),
        ("good", ["--fix", "Ks=-3"], ("--fix spring_stiffness: the value must be > 0",)),
        ("good", ["--axis", "y"], ("no joint states of axis y",)),
        ("good", ["--period", "0"], ("--period must be a positive number of seconds",)),
    ],
)
def test_bad_calibrations_are_refused_in_one_line(bags, tmp_path, capsys, bag, options, fragments):
    output = tmp_path / "p.yaml"
    status = main(["identify", str(bags[bag]), "-o", str(output), "--no-plot", *options])
    one_line_error(capsys, status, *fragments)
    assert not output.exists()


def test_identify_takes_a_chirp_that_is_no_calibration(bags, tmp_path, capsys):
    """A log chirp (not periodic): windowed estimates refined by the time-domain fit."""
    output = tmp_path / "p.yaml"
    status = main(["identify", str(bags["chirp"]), "-o", str(output), "--no-plot"])
    out = capsys.readouterr().out
    assert status == 0, out
    assert "not periodic: windowed estimates" in out and "time-domain fit" in out
    identified = rfsea_core.load_params(output, "x")
    for name in ident.IDENTIFIED:
        assert getattr(identified, name) == pytest.approx(getattr(STAGE, name), rel=0.01), name


def test_an_ordinary_drive_bag_is_refused_saying_which_bands_it_lacks(bags, tmp_path, capsys):
    """The thesis's 8 Hz drive is no excitation: not 'clipped', not 'lower the amplitude'."""
    output = tmp_path / "p.yaml"
    status = main(["identify", str(bags["drive"]), "-o", str(output), "--no-plot"])
    line = one_line_error(
        capsys, status, "axis x: too little excitation", "excites nothing in", "spring mode"
    )
    assert "clipped" not in line and "lower the" not in line
    assert not output.exists()


def test_tune_prints_the_curve_and_the_best_bandwidth(sim_bag, capsys):
    status = main(["tune", str(sim_bag), "--axis", "x"])
    out = capsys.readouterr().out
    assert status == 0
    assert "best: force_bandwidth_hz" in out and "<- least" in out
    rows = [line.split() for line in out.splitlines() if line.strip()[:1].isdigit()]
    errors = [float(row[1]) for row in rows]
    assert len(errors) == 16
    best = float(out.split("best: force_bandwidth_hz ")[1].split()[0])
    assert float(rows[int(np.argmin(errors))][0]) == pytest.approx(best, rel=0.01)


def test_tune_without_a_force_says_what_it_needs(bags, capsys):
    status = main(["tune", str(bags["clipped"])])
    one_line_error(capsys, status, "load cell reads no force", "external force")


def test_simulate_calibration_has_the_scenario_and_a_duration(tmp_path, capsys):
    status = main(
        ["simulate", "calibration", "--axes", "x", "--duration", "1.5", "-o", str(tmp_path)]
    )
    assert status == 0
    from rfsea_ros.bag.reader import read_stage_bag

    record = read_stage_bag(tmp_path / "calibration").records["x"]
    assert record.size == 1500
    expected = SCENARIOS["calibration"].motor_torque(np.arange(1500) * DT)
    np.testing.assert_allclose(record.motor_torque, expected, atol=1e-15)


def record_with_gap(gap: slice) -> StageBag:
    n = 2000
    stamps = np.arange(n, dtype=np.int64) * 1_000_000
    angle = np.linspace(0.0, 1.0, n) ** 2
    keep = np.ones(n, dtype=bool)
    keep[gap] = False
    record = AxisRecord(
        "x",
        stamps[keep],
        angle[keep],
        0.001 * angle[keep],
        np.sin(np.arange(n))[keep],
        np.ones(keep.sum(), dtype=bool),
        np.arange(keep.sum()),
    )
    return StageBag(Path("mem"), {}, {"x": record}, {}, int(keep.sum()))


def test_short_runs_of_lost_samples_are_filled_and_long_ones_refused():
    from rfsea_ros.cli.identify import uniform_record

    filled = uniform_record(record_with_gap(slice(50, 53)), "x")
    assert (
        filled.dt == pytest.approx(1e-3) and filled.motor_angle.size == 2000 and filled.filled == 3
    )
    grid = np.linspace(0.0, 1.0, 2000)
    # the encoders linear across the gap, the torque held from the last sample before it
    np.testing.assert_allclose(
        filled.motor_angle[50:53], np.interp([50, 51, 52], [49, 53], grid[[49, 53]] ** 2)
    )
    assert np.all(filled.motor_torque[50:53] == np.sin(49.0))
    with pytest.raises(rfsea_core.InputError, match="samples are missing .*longest gap 10"):
        uniform_record(record_with_gap(slice(50, 60)), "x")


def test_analyze_draws_a_calibration_bags_responses_over_the_model(bags, tmp_path, capsys):
    status = main(["analyze", "-o", str(tmp_path / "a"), "--bag", str(bags["good"])])
    out = capsys.readouterr().out
    assert status == 0, out
    assert (tmp_path / "a" / "bode.png").stat().st_size > 10_000
    # 80 lines 0.5-40 Hz; the quantized stage is coherent on every one of them
    assert "measured: 80 lines 0.5-40 Hz from good (4 periods), 80 with coherence >= 0.9" in out


def test_analyze_refuses_a_bag_that_is_too_short_in_one_line(bags, tmp_path, capsys):
    status = main(["analyze", "-o", str(tmp_path / "a"), "--bag", str(bags["short"])])
    one_line_error(capsys, status, "record too short", "at least 11 s")
    assert not (tmp_path / "a").exists()


def test_identify_never_writes_into_its_inputs_nor_over_another_file(bags, tmp_path, capsys):
    bag = bags["good"]
    metadata = bag / "metadata.yaml"
    before = metadata.read_bytes()
    for output in (metadata, bag / "params.yaml"):
        status = main(["identify", str(bag), "-o", str(output), "--overwrite", "--no-plot"])
        one_line_error(capsys, status, "lies inside the input")
    assert metadata.read_bytes() == before and not (bag / "params.yaml").exists()
    params = tmp_path / "given.yaml"
    params.write_text("/**:\n  ros__parameters:\n    x:\n      load_mass: 30.0\n")
    status = main(["identify", str(bag), "-o", str(params), "--params", str(params), "--overwrite"])
    one_line_error(capsys, status, "is or lies inside the input")
    other = tmp_path / "notes.txt"
    other.write_text("a lab notebook, not a parameter file\n")
    status = main(["identify", str(bag), "-o", str(other), "--overwrite", "--no-plot"])
    one_line_error(capsys, status, "not a ROS 2 parameter file")
    assert other.read_text() == "a lab notebook, not a parameter file\n"
    # a parameter file (the last run's) is replaced with --overwrite
    status = main(["identify", str(bag), "-o", str(params), "--overwrite", "--no-plot"])
    assert status == 0, capsys.readouterr()
    assert "identified from good" in params.read_text()
