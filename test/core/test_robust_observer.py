"""The default observer on stages that are not its model: disturbance state, fit, known friction."""

from __future__ import annotations

import numpy as np
import pytest

from rfsea_core import (
    ActuatorParams,
    ParameterError,
    SampleRejected,
    kalman_observer,
    load_params,
    make_observer,
)
from rfsea_core.scenarios import FRICTION_STAGE, SCENARIOS

DT = 1e-3
SETTLE = 200


def rms(error: np.ndarray) -> float:
    return float(np.sqrt(np.mean(error**2)))


@pytest.fixture(scope="module")
def friction_run():
    return SCENARIOS["thesis_drive_friction"].run(ActuatorParams(), DT)


@pytest.fixture(scope="module")
def kt_high_run():
    return SCENARIOS["thesis_drive_kt_high"].run(ActuatorParams(), DT)


def columns(sim):
    return sim.motor_angle, sim.spring_deformation, sim.motor_torque


def test_the_default_models_a_motor_side_disturbance(params):
    design = make_observer("kalman", params, DT).design
    assert design.disturbance_index == design.n_states - 1
    assert design.motor_disturbance_density > 0.0
    plain = kalman_observer(params, DT, motor_disturbance_bandwidth_hz=0.0).design
    assert plain.disturbance_index is None and plain.n_states == design.n_states - 1


def test_the_fit_finds_the_torque_constant_error(params, kt_high_run):
    """The stage's drive applies 1.1 x the recorded torque: the fit says +10 %."""
    observer = make_observer("kalman", params, DT)
    estimate = observer.run(*columns(kt_high_run))
    assert observer.torque_constant_error == pytest.approx(0.1, abs=0.01)
    assert rms((estimate - kt_high_run.external_force)[SETTLE:]) <= 1.5
    # the force-only observer, which trusts the torque, is tens of newtons off
    plain = kalman_observer(
        params, DT, motor_disturbance_bandwidth_hz=0.0, friction_adaptation_s=0.0
    ).run(*columns(kt_high_run))
    assert rms((plain - kt_high_run.external_force)[SETTLE:]) > 10.0


def test_the_fit_finds_the_motor_coulomb_friction(params, friction_run):
    observer = make_observer("kalman", params, DT)
    estimate = observer.run(*columns(friction_run))
    assert observer.motor_friction_fit == pytest.approx(
        FRICTION_STAGE.motor_coulomb_friction, rel=0.1
    )
    # the load's 2 N remain (indistinguishable from an external force without a model)
    assert rms((estimate - friction_run.external_force)[SETTLE:]) <= 3.5


def test_friction_in_the_parameter_file_is_used(params, friction_run):
    known = params.replace(
        motor_coulomb_friction=FRICTION_STAGE.motor_coulomb_friction,
        load_coulomb_friction=FRICTION_STAGE.load_coulomb_friction,
    )
    truth = friction_run.external_force[SETTLE:]
    unknown = make_observer("kalman", params, DT).run(*columns(friction_run))
    given = make_observer("kalman", known, DT).run(*columns(friction_run))
    assert rms(given[SETTLE:] - truth) <= 1.0
    assert rms(given[SETTLE:] - truth) < 0.5 * rms(unknown[SETTLE:] - truth)


def test_streaming_in_chunks_equals_the_batch_run_with_friction(params, friction_run):
    """The nonlinear parts (friction sign, the fit) live in the one step: chunks equal batch."""
    known = params.replace(motor_coulomb_friction=2e-3, load_coulomb_friction=1.0)
    batch = make_observer("kalman", known, DT).run_detailed(*columns(friction_run))
    observer = make_observer("kalman", known, DT)
    streamed, accepted = [], []
    for a, x, t in zip(*(c.tolist() for c in columns(friction_run))):
        try:
            streamed.append(observer.update(a, x, t))
            accepted.append(True)
        except SampleRejected:
            streamed.append(observer.estimate)
            accepted.append(False)
    np.testing.assert_array_equal(np.array(accepted), batch.accepted)
    np.testing.assert_array_equal(np.array(streamed), batch.force)


def test_the_smoothers_over_the_default_beat_the_filter(params, friction_run):
    known = params.replace(
        motor_coulomb_friction=FRICTION_STAGE.motor_coulomb_friction,
        load_coulomb_friction=FRICTION_STAGE.load_coulomb_friction,
    )
    truth = friction_run.external_force[SETTLE:]
    errors = {
        kind: rms(make_observer(kind, known, DT).run(*columns(friction_run))[SETTLE:] - truth)
        for kind in ("kalman", "smoother", "fixed_lag")
    }
    assert errors["smoother"] < errors["kalman"]
    assert errors["fixed_lag"] < errors["kalman"]


def test_a_restart_forgets_the_fit(params, kt_high_run):
    observer = make_observer("kalman", params, DT)
    stamps = kt_high_run.stamps_ns.copy()
    stamps[2000:] += 1_000_000_000  # a gap longer than reset_after_s
    args = columns(kt_high_run)
    for k in range(2001):
        observer.update(*(float(c[k]) for c in args), int(stamps[k]))
    assert observer.restarts == 1
    assert observer.torque_constant_error == 0.0 and observer.motor_friction_fit == 0.0


def test_friction_is_read_from_a_parameter_file(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    x:\n"
        "      motor_coulomb_friction: 3.0e-3\n      load_coulomb_friction: 2.0\n"
    )
    params = load_params(path, "x")
    assert (params.motor_coulomb_friction, params.load_coulomb_friction) == (3e-3, 2.0)
    assert ActuatorParams().motor_coulomb_friction == 0.0  # unknown by default


@pytest.mark.parametrize(
    "field, value", [("motor_coulomb_friction", -1e-3), ("load_coulomb_friction", float("inf"))]
)
def test_friction_parameters_are_validated(field, value):
    with pytest.raises(ParameterError, match=field):
        ActuatorParams(**{field: value})


@pytest.mark.parametrize(
    "setting, value",
    [
        ("friction_adaptation_s", -1.0),
        ("friction_velocity_scale", 0.0),
        ("motor_disturbance_bandwidth_hz", 500.0),
        ("motor_disturbance_bandwidth_hz", -1.0),
    ],
)
def test_robustness_settings_are_validated(params, setting, value):
    with pytest.raises(ParameterError, match=setting):
        make_observer("kalman", params, DT, **{setting: value})
