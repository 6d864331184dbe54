"""torque_profile over real DDS: the calibration profile is the identification excitation."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64

from rfsea_core.errors import ParameterError
from rfsea_core.scenarios import CALIBRATION_TORQUE
from rfsea_ros.nodes.torque_profile import TorqueProfile
from test.ros.conftest import wait_for
from test.ros.probes import Probe


def profile_node(graph, **overrides):
    parameters = [Parameter("axes", value=["x"])]
    parameters += [Parameter(k, value=v) for k, v in overrides.items()]
    return graph.add(TorqueProfile(parameter_overrides=parameters))


def test_calibration_profile_publishes_the_simulated_calibration_excitation(graph):
    node = profile_node(graph, excitation="calibration", rate_hz=500.0)
    # with Table 1 and the default limits it is the very excitation of 'rfsea simulate calibration'
    assert node.excitations["x"] == CALIBRATION_TORQUE
    probe = graph.add(Probe())
    probe.record("/stage/x/torque_command", Float64)
    wait_for(lambda: probe.count("/stage/x/torque_command") > 1500, 30, "1500 torque commands")
    values = np.array([msg.data for msg in probe.get("/stage/x/torque_command")])
    assert np.max(np.abs(values)) <= CALIBRATION_TORQUE.peak_torque * (1 + 1e-9)
    # after the fade-in, the power of a multisine is that of its lines: N A^2 / 2
    settled = values[values.size // 2 :]
    lines = CALIBRATION_TORQUE.frequencies_hz.size
    expected_rms = CALIBRATION_TORQUE.line_amplitude * np.sqrt(lines / 2)
    assert np.sqrt(np.mean(settled**2)) == pytest.approx(expected_rms, rel=0.25)


def test_calibration_profile_follows_the_drive_limits_and_refuses_bad_settings(graph):
    node = profile_node(graph, excitation="calibration", **{"x.limits.torque_limit": 0.02})
    assert node.excitations["x"].peak_torque == pytest.approx(0.8 * 0.02)
    graph.remove(node)
    with pytest.raises(ParameterError, match="calibration.max_frequency_hz"):
        profile_node(graph, excitation="calibration", rate_hz=50.0)
    with pytest.raises(ParameterError, match="excitation"):
        profile_node(graph, excitation="chirp")
