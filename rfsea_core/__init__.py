"""rfsea_core: model, observers and simulator of a reaction-force-sensing SEA.

Pure Python (numpy/scipy); no ROS imports.  The stable API::

    params = load_params("config/rfsea.yaml", axis="x")
    obs = make_observer("kalman", params, dt=1e-3)
    force = obs.update(theta_m, x_s, tau_m)          # or stamp_ns=...
    forces = obs.run(theta_m, x_s, tau_m)            # or stamps_ns=...
    ctrl = make_controller("estimate", params, dt=1e-3)  # or "spring"
    tau = ctrl.update(theta_m, x_s)                  # or stamp_ns=..., tau_applied=...
    frf = estimate_frequency_response(tau_m, theta_m, x_s, dt)   # a calibration record
    fitted = fit_parameters(frf, params).params      # Jm ... Ks identified, +- fitted.std
"""

from .control import (
    CONTROLLER_MODES,
    ControllerSettings,
    ControllerStatus,
    ZeroForceController,
    make_controller,
)
from .errors import InputError, ParameterError, RfseaError, SampleRejected
from .factory import OBSERVER_KINDS, make_observer
from .fixed_lag import FixedLagSmoother, SmoothedEstimate
from .identification import (
    IDENTIFIED,
    CalibrationExcitation,
    FrequencyResponse,
    Identification,
    TimeDomainCheck,
    TuningCurve,
    calibration_excitation,
    check_calibration_record,
    check_coherence,
    estimate_frequency_response,
    fit_parameters,
    time_domain_check,
    tune_force_bandwidth,
)
from .kalman import (
    KalmanDesign,
    KalmanObserver,
    ObserverHealth,
    RtsSmoother,
    kalman_observer,
    thesis_kalman_observer,
)
from .model import (
    StateSpace,
    continuous_state_space,
    discretize_zoh,
    load_position_per_torque,
    transfer_functions,
)
from .observers import LinearObserver, ObserverRecord, RecentSamples, load_force_observer
from .params import ActuatorParams, load_params
from .plant import (
    AxisPlant,
    EndStops,
    SensorModel,
    SimulationResult,
    StageImperfections,
    StagePlant,
    simulate,
)

__all__ = [
    "IDENTIFIED",
    "CalibrationExcitation",
    "FrequencyResponse",
    "Identification",
    "TimeDomainCheck",
    "TuningCurve",
    "calibration_excitation",
    "check_calibration_record",
    "check_coherence",
    "estimate_frequency_response",
    "fit_parameters",
    "time_domain_check",
    "tune_force_bandwidth",
    "CONTROLLER_MODES",
    "ControllerSettings",
    "ControllerStatus",
    "ZeroForceController",
    "make_controller",
    "ActuatorParams",
    "AxisPlant",
    "FixedLagSmoother",
    "InputError",
    "KalmanDesign",
    "KalmanObserver",
    "LinearObserver",
    "OBSERVER_KINDS",
    "ObserverHealth",
    "ObserverRecord",
    "ParameterError",
    "RecentSamples",
    "RfseaError",
    "RtsSmoother",
    "EndStops",
    "SampleRejected",
    "SmoothedEstimate",
    "SensorModel",
    "SimulationResult",
    "StageImperfections",
    "StagePlant",
    "StateSpace",
    "continuous_state_space",
    "discretize_zoh",
    "kalman_observer",
    "load_force_observer",
    "load_params",
    "load_position_per_torque",
    "make_observer",
    "simulate",
    "thesis_kalman_observer",
    "transfer_functions",
]
