"""rfsea replay --observer fixed_lag: the factory's smoother through the replayer, unchanged."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import rfsea_core
from test.tools.bagread import read_all
from test.tools.conftest import DT


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rfsea_ros.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_fixed_lag_replay_equals_the_core_smoother(sim_bag, tmp_path, simulated, params):
    out = tmp_path / "out"
    result = run_cli(
        "replay", str(sim_bag), "-o", str(out), "--observer", "fixed_lag", "--lag-s", "0.05", "-q"
    )
    assert result.returncode == 0, result.stderr
    after = read_all(out)
    for axis in "xy":
        sim = simulated[axis]
        args = (sim.motor_angle, sim.spring_deformation, sim.motor_torque)
        expected = rfsea_core.make_observer("fixed_lag", params, DT, lag_s=0.05).run(*args)
        causal = rfsea_core.make_observer("kalman", params, DT).run(*args)
        got = np.array(
            [getattr(m.wrench.force, axis) for _, m in after[f"/stage/{axis}/external_force"]]
        )
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
        assert np.abs(got - causal).max() > 0.1  # not the causal estimate


def test_lag_option_belongs_to_the_fixed_lag_observer(sim_bag, tmp_path):
    for args, message in (
        (("--observer", "kalman", "--lag-s", "0.1"), "--lag-s applies to the fixed_lag"),
        (("--observer", "fixed_lag", "--lag-s", "-1"), "parameter 'lag_s'"),
    ):
        result = run_cli("replay", str(sim_bag), "-o", str(tmp_path / "o"), *args, "-q")
        assert result.returncode == 1
        assert message in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "o").exists()
