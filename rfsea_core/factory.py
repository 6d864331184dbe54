"""``make_observer``: build any observer by name."""

from __future__ import annotations

from typing import Any, Union

from .errors import ParameterError
from .fixed_lag import FixedLagSmoother, lag_samples
from .kalman import KalmanObserver, RtsSmoother, kalman_observer, thesis_kalman_observer
from .observers import LinearObserver, load_force_observer
from .params import ActuatorParams

Observer = Union[LinearObserver, KalmanObserver, RtsSmoother, FixedLagSmoother]

#: Default lag of the fixed-lag smoother, s.
DEFAULT_LAG_S = 0.1

#: Observer names and what they are.
OBSERVER_KINDS = {
    "kalman": "Kalman observer, integrated random-walk force and a motor-side disturbance torque "
    "(friction, torque constant), knob: force_bandwidth_hz (default)",
    "kalman_thesis": "the thesis's Kalman observer: constant force, hand-set Q (5) and R (2)",
    "lfo": "load force observer with the Q-filter (cutoff_hz), full spring dynamics",
    "lfo_thesis": "load force observer neglecting the spring part's motion, as the thesis suggests",
    "smoother": "Rauch-Tung-Striebel smoother over a whole record (offline, run() only)",
    "fixed_lag": "fixed-lag smoother over the Kalman observer, lag_s behind (bounded memory; "
    "streams smoothed estimates)",
}


def make_observer(kind: str, params: ActuatorParams, dt: float = 1e-3, **settings: Any) -> Observer:
    """An observer by name (see :data:`OBSERVER_KINDS`); ``settings`` go to its builder.

    kalman: ``force_bandwidth_hz``, ``motor_angle_noise_std``, ``spring_deformation_noise_std``;
    kalman_thesis: ``process_noise``, ``measurement_noise``; lfo/lfo_thesis: ``cutoff_hz``;
    smoother: as kalman; fixed_lag: as kalman and ``lag_s`` (s, default 0.1).
    All take ``reset_after_s`` and ``interval_resolution_s``; the Kalman
    kinds (and the smoother) also the robustness settings of
    :class:`rfsea_core.kalman.KalmanObserver` (``gate_sigma``, ``outlier_run_limit``,
    ``lost_torque_factor``, ``initial_std_n``, ``settled_tolerance``).
    """
    if not isinstance(params, ActuatorParams):
        raise ParameterError(
            f"params must be ActuatorParams (see load_params), got {type(params).__name__}"
        )
    try:
        if kind == "kalman":
            return kalman_observer(params, dt, **settings)
        if kind == "kalman_thesis":
            return thesis_kalman_observer(params, dt, **settings)
        if kind == "lfo":
            return load_force_observer(params, dt, **settings)
        if kind == "lfo_thesis":
            return load_force_observer(params, dt, neglect_spring_motion=True, **settings)
        if kind == "smoother":
            return RtsSmoother(kalman_observer(params, dt, **settings))
        if kind == "fixed_lag":
            lag_s = settings.pop("lag_s", DEFAULT_LAG_S)
            forward = kalman_observer(params, dt, **settings)
            return FixedLagSmoother(forward, lag_samples(lag_s, forward.dt))
    except TypeError as err:
        raise ParameterError(f"observer '{kind}': {err}") from None
    raise ParameterError(f"unknown observer {kind!r}; choose one of {', '.join(OBSERVER_KINDS)}")
