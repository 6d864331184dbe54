"""A hand on the load: interaction simulation and closed-loop analysis of the zero-force loops.

The hand moves along its own trajectory x_h(t) and is coupled to the load by
an arm-and-grip impedance, d_l = Kh (x_h - x_l) + Bh (x_h' - x_l').  Hand
impedances span a relaxed hold to a firm grasp: endpoint stiffness of a few
hundred N/m for a relaxed arm (Tsuji et al., "Human hand impedance
characteristics during maintained posture", Biol. Cybern. 72, 1995), rising
with grasp force (Takagi et al., "Endpoint stiffness magnitude increases
linearly with a stronger power grasp", Sci. Rep. 10, 2020), to 10-30 kN/m for a
stiff grip on a handle.  :data:`HAND_COUPLINGS` covers 500 N/m to 30 kN/m, each
with 5 and 100 N s/m (the low damping is the harder case: a stiff, lightly
damped grip puts the hand-load mode at 4-6 Hz, where the loops' delayed
cancellation of the motor's reflected inertia is least passive).

- :func:`simulate_interaction`: the full RFSEA model with the hand as part of
  the continuous dynamics (exact ZOH per sample), quantized encoders, the
  controller in the loop with an optional command delay of whole samples.
- :func:`apparent_impedance`: least-squares fit of d_l = m a_l + b v_l.
- :func:`closed_loop`: the linear discrete closed loop (plant, hand,
  controller's inner loop and steady-state observer: the matrices the
  controller steps with), for poles, stability, the driving-point impedance
  Z(jw) = F / v the hand feels (:func:`driving_point_impedance`) and the
  loop's margins (:func:`margins`).
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .control import INNER_INPUTS, ZeroForceController
from .errors import InputError
from .model import continuous_state_space, zoh
from .params import ActuatorParams
from .plant import SimulationResult, quantize

Matrix = NDArray[np.float64]


class HandCoupling(NamedTuple):
    """Arm-and-grip impedance between the hand's trajectory and the load."""

    stiffness: float  # N/m
    damping: float  # N s/m

    @property
    def label(self) -> str:
        """E.g. ``"2 kN/m, 10 N s/m"``."""
        k = self.stiffness
        stiffness = f"{k / 1000:g} kN/m" if k >= 1000 else f"{k:g} N/m"
        return f"{stiffness}, {self.damping:g} N s/m"


#: The couplings of the benchmark and the design tool: a relaxed hold to a stiff grip.
HAND_COUPLINGS = tuple(
    HandCoupling(stiffness, damping)
    for stiffness in (500.0, 2000.0, 10000.0, 30000.0)
    for damping in (5.0, 100.0)
)

#: The stiffest, least damped grip of :data:`HAND_COUPLINGS`: the hardest case.
STIFF_GRIP = HandCoupling(30000.0, 5.0)

#: x_h(t) [m] and x_h'(t) [m/s] of a motion, vectorized over time.
Trajectory = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]


class HandMotion(NamedTuple):
    """A hand trajectory of the benchmark."""

    name: str
    description: str
    duration_s: float
    trajectory: Trajectory


def minimum_jerk(distance: float, start_s: float, move_s: float) -> Trajectory:
    """A minimum-jerk reach (Flash & Hogan 1985): ``distance`` m in ``move_s`` from ``start_s``."""

    def trajectory(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        tau = np.clip((t - start_s) / move_s, 0.0, 1.0)
        position = distance * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)
        velocity = distance / move_s * (30 * tau**2 - 60 * tau**3 + 30 * tau**4)
        return position, velocity

    return trajectory


def oscillation(amplitude: float, frequency_hz: float, ramp_s: float = 0.5) -> Trajectory:
    """A sinusoid of ``amplitude`` m at ``frequency_hz``, faded in over ``ramp_s``."""
    w = 2.0 * math.pi * frequency_hz

    def trajectory(t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        fade = np.clip(t / ramp_s, 0.0, 1.0)
        fade_rate = np.where(t < ramp_s, 1.0 / ramp_s, 0.0)
        position = amplitude * fade * np.sin(w * t)
        velocity = amplitude * (fade_rate * np.sin(w * t) + fade * w * np.cos(w * t))
        return position, velocity

    return trajectory


#: Motions within the drive's 0.068 N m: the motor's own 0.47 N m per m/s of load
#: speed (Bm Nm) and 0.05 N m per m/s^2 (Jm Nm) bound what any loop can follow.
HAND_MOTIONS = (
    HandMotion("slow_reach", "5 cm in 2 s (min. jerk)", 3.0, minimum_jerk(0.05, 0.3, 2.0)),
    HandMotion("fast_reach", "4 cm in 0.8 s (min. jerk)", 2.0, minimum_jerk(0.04, 0.3, 0.8)),
    HandMotion("slow_oscillation", "±2 cm at 0.5 Hz", 4.0, oscillation(0.02, 0.5)),
    HandMotion("fast_oscillation", "±4 mm at 2 Hz", 3.0, oscillation(0.004, 2.0)),
    HandMotion("slow_push", "thesis Fig. 17: -3 cm in 1.5 s", 2.5, minimum_jerk(-0.03, 0.3, 1.5)),
    HandMotion(
        "fast_push", "thesis Fig. 18: -1.5 cm in 0.35 s", 1.5, minimum_jerk(-0.015, 0.3, 0.35)
    ),
)

#: The fast push, then the hand held still for 1.85 s: a loop that limit-cycles keeps
#: swinging after the push (see :func:`limit_cycles`); a stable one comes to rest.
PUSH_AND_HOLD = HandMotion(
    "push_and_hold", "-1.5 cm in 0.35 s, then held", 2.5, minimum_jerk(-0.015, 0.3, 0.35)
)


def hand_motion(name: str) -> HandMotion:
    """The motion of :data:`HAND_MOTIONS` (or :data:`PUSH_AND_HOLD`) called ``name``."""
    for motion in HAND_MOTIONS + (PUSH_AND_HOLD,):
        if motion.name == name:
            return motion
    known = ", ".join(m.name for m in HAND_MOTIONS)
    raise InputError(f"unknown hand motion {name!r}; known: {known}")


def _load_rows(params: ActuatorParams) -> tuple[Matrix, Matrix]:
    """Rows giving x_l and x_l' from the mechanical state."""
    n = params.transmission_ratio
    return np.array([1.0 / n, 1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0 / n, 1.0])


def coupled_plant(params: ActuatorParams, coupling: HandCoupling) -> tuple[Matrix, Matrix]:
    """Continuous (A, B) of the axis with the hand, the model's states.

    Inputs [tau_m, x_h, x_h', f]: the motor torque, the hand's trajectory and
    an extra force on the load (for the driving-point impedance).
    """
    mech = continuous_state_space(params)
    position, velocity = _load_rows(params)
    kh, bh = coupling
    force_column = mech.B[:, 1]
    a = mech.A - np.outer(force_column, kh * position + bh * velocity)
    b = np.column_stack([mech.B[:, 0], kh * force_column, bh * force_column, force_column])
    return a, b


class InteractionResult(NamedTuple):
    """Samples of an interaction run (SI units)."""

    time: Matrix
    load_position: Matrix
    load_velocity: Matrix
    load_acceleration: Matrix
    hand_force: Matrix  # d_l, the force the hand applies to the load
    motor_torque: Matrix  # applied
    spring_force: Matrix  # Ks x_s (true)
    saturated: Matrix  # bool: the controller clipped its torque
    torque_limit: float
    motor_angle: Matrix  # theta_m as the encoder read it (quantized unless asked not to), rad
    spring_deformation: Matrix  # x_s as the encoder read it, m
    states: Matrix  # (n, 4) true [theta_m, x_s, theta_m', x_s'] at each sample

    def as_simulation(self) -> SimulationResult:
        """The run as a plant simulation: encoders, applied torque, load cell = hand force.

        So that an interaction run can be written as a bag and replayed like any
        scenario (the hand force is the true external force, and the load cell's
        reading, without noise).
        """
        stamps = np.round(self.time * 1e9).astype(np.int64)
        return SimulationResult(
            stamps_ns=stamps,
            motor_angle=self.motor_angle.copy(),
            spring_deformation=self.spring_deformation.copy(),
            motor_torque=self.motor_torque.copy(),
            load_cell=self.hand_force.copy(),
            external_force=self.hand_force.copy(),
            states=self.states.copy(),
        )


def simulate_interaction(
    params: ActuatorParams,
    controller: ZeroForceController | None,
    motion: HandMotion,
    coupling: HandCoupling,
    *,
    dt: float = 1e-3,
    delay_samples: int = 0,
    quantize_encoders: bool = True,
) -> InteractionResult:
    """Run ``motion`` through ``coupling`` on the axis ``params`` (the true plant).

    ``controller`` None is the motor off.  The controller's command computed
    at sample k is applied from sample k + ``delay_samples``; it is told the
    torque really applied.
    """
    if delay_samples < 0:
        raise InputError(f"delay_samples must be >= 0, got {delay_samples}")
    a, b = coupled_plant(params, coupling)
    b = b[:, :3]  # no extra force
    ad, bd = zoh(a, b, dt)
    steps = int(round(motion.duration_s / dt))
    t: Matrix = np.arange(steps, dtype=np.float64) * dt
    hand_x, hand_v = motion.trajectory(t)
    position_row, velocity_row = _load_rows(params)
    kh, bh = coupling
    x = np.zeros(4)
    pending = [0.0] * delay_samples
    applied_before = 0.0
    if controller is not None:
        controller.reset()
    rows = np.empty((steps, 6))
    measured = np.empty((steps, 2))
    states = np.empty((steps, 4))
    saturated = np.zeros(steps, dtype=bool)
    for k in range(steps):
        angle, deformation = x[0], x[1]
        if quantize_encoders:
            angle = float(quantize(angle, params.motor_angle_quantum))
            deformation = float(quantize(deformation, params.spring_deformation_quantum))
        measured[k] = angle, deformation
        states[k] = x
        if controller is None:
            applied = 0.0
        else:
            before = controller.saturated
            command = controller.update(
                angle, deformation, stamp_ns=int(round(t[k] * 1e9)), tau_applied=applied_before
            )
            saturated[k] = controller.saturated > before
            pending.append(command)
            applied = pending.pop(0)
        u = np.array([applied, hand_x[k], hand_v[k]])
        derivative = a @ x + b @ u
        xl, vl = position_row @ x, velocity_row @ x
        rows[k] = (
            xl,
            vl,
            velocity_row @ derivative,
            kh * (hand_x[k] - xl) + bh * (hand_v[k] - vl),
            applied,
            params.spring_stiffness * x[1],
        )
        x = ad @ x + bd @ u
        applied_before = applied
    limit = controller.settings.torque_limit if controller is not None else 0.0
    position, velocity, acceleration, hand, torque, spring = (rows[:, i].copy() for i in range(6))
    return InteractionResult(
        t,
        position,
        velocity,
        acceleration,
        hand,
        torque,
        spring,
        saturated,
        limit,
        measured[:, 0].copy(),
        measured[:, 1].copy(),
        states,
    )


def limit_cycles(result: InteractionResult, window_s: float = 0.4) -> bool:
    """Whether a run whose hand has come to rest ends in a sustained oscillation.

    Over the last two windows of ``window_s``: the torque saturates in the
    last one, or the hand force still swings (RMS about its mean above 1 N)
    and its swing has not fallen below 0.7 of the window before's.  A
    decaying ring passes; quantization noise is far below 1 N of hand force.
    """
    samples = int(round(window_s / float(result.time[1] - result.time[0])))
    if result.time.size < 2 * samples:
        raise InputError(f"the run is shorter than two windows of {window_s} s")
    last = result.hand_force[-samples:]
    before = result.hand_force[-2 * samples : -samples]
    if np.any(result.saturated[-samples:]):
        return True
    swing, swing_before = float(np.std(last)), float(np.std(before))
    return swing > 1.0 and swing > 0.7 * swing_before


class ApparentImpedance(NamedTuple):
    """What the hand feels, from a least-squares fit of d_l = m a_l + b v_l."""

    mass: float  # kg
    damping: float  # N s/m
    rms_force: float  # N
    peak_force: float  # N
    peak_torque: float  # N m
    fit_residual: float  # RMS of d_l - (m a_l + b v_l), N


class ImpedanceFit:
    """Streaming least-squares fit of d_l = m a_l + b v_l (bounded memory).

    It keeps the sums of the normal equations, so that samples may come one
    at a time (:meth:`add`, a live graph) or as arrays (:meth:`add_many`, a
    batch run); both feed the same sums and :meth:`result` solves the same
    2 x 2 system.  With ``memory_samples`` the sums forget: each new sample
    multiplies the old ones by 1 - 1/memory_samples (a fit over roughly the
    last that many samples, for a live view); the peaks never forget.
    """

    def __init__(self, memory_samples: float | None = None) -> None:
        if memory_samples is not None and not memory_samples >= 1.0:
            raise InputError(f"memory_samples must be >= 1, got {memory_samples!r}")
        self._keep = 1.0 if memory_samples is None else 1.0 - 1.0 / memory_samples
        # count (weighted), sum aa, av, vv, af, vf, ff; then peak |f|, peak |tau|
        self._sums = [0.0] * 7
        self._peaks = [0.0, 0.0]
        self._taken = 0

    @property
    def samples(self) -> int:
        """Samples taken so far."""
        return self._taken

    def add(self, force: float, velocity: float, acceleration: float, torque: float = 0.0) -> None:
        """Take one sample: hand force (N), load velocity (m/s), acceleration (m/s^2)."""
        s = self._sums
        if self._keep != 1.0:
            for i in range(7):
                s[i] *= self._keep
        self._taken += 1
        s[0] += 1.0
        s[1] += acceleration * acceleration
        s[2] += acceleration * velocity
        s[3] += velocity * velocity
        s[4] += acceleration * force
        s[5] += velocity * force
        s[6] += force * force
        self._peaks[0] = max(self._peaks[0], abs(force))
        self._peaks[1] = max(self._peaks[1], abs(torque))

    def add_many(
        self,
        force: ArrayLike,
        velocity: ArrayLike,
        acceleration: ArrayLike,
        torque: ArrayLike = 0.0,
    ) -> None:
        """Take arrays of samples (as many :meth:`add` calls)."""
        f, v, a = (np.asarray(x, dtype=np.float64) for x in (force, velocity, acceleration))
        if not (f.shape == v.shape == a.shape):
            raise InputError(
                f"force, velocity and acceleration must have one shape, got "
                f"{f.shape}, {v.shape}, {a.shape}"
            )
        if f.size == 0:
            return
        s = self._sums
        if self._keep != 1.0:  # the newest sample weighs 1, the one before keep, ...
            weights = self._keep ** np.arange(f.size - 1, -1, -1, dtype=np.float64)
            for i in range(7):
                s[i] *= self._keep**f.size
            wa, wv = weights * a, weights * v
            products = (wa @ a, wa @ v, wv @ v, wa @ f, wv @ f, (weights * f) @ f)
            s[0] += float(weights.sum())
        else:
            products = (a @ a, a @ v, v @ v, a @ f, v @ f, f @ f)
            s[0] += f.size
        for i, value in enumerate(products, start=1):
            s[i] += float(value)
        self._taken += f.size
        self._peaks[0] = max(self._peaks[0], float(np.max(np.abs(f))))
        self._peaks[1] = max(self._peaks[1], float(np.max(np.abs(np.asarray(torque)))))

    def result(self) -> ApparentImpedance:
        """The fitted mass and damping, RMS and peak force, peak torque and the fit's residual.

        Raises InputError with fewer than two samples or without motion.
        """
        n, aa, av, vv, af, vf, ff = self._sums
        det = aa * vv - av * av
        if self._taken < 2 or not det > 1e-12 * max(aa * vv, 1e-300):
            raise InputError("the fit needs at least two samples with the load moving")
        mass = (vv * af - av * vf) / det
        damping = (aa * vf - av * af) / det
        # sum of (f - m a - b v)^2 expanded over the sums
        residual = ff - 2 * (mass * af + damping * vf) + mass * mass * aa
        residual += 2 * mass * damping * av + damping * damping * vv
        return ApparentImpedance(
            float(mass),
            float(damping),
            math.sqrt(ff / n),
            self._peaks[0],
            self._peaks[1],
            math.sqrt(max(residual, 0.0) / n),
        )


def apparent_impedance(result: InteractionResult, skip_s: float = 0.2) -> ApparentImpedance:
    """Fit the felt mass and damping over the run after ``skip_s``."""
    keep = result.time >= skip_s
    fit = ImpedanceFit()
    fit.add_many(
        result.hand_force[keep],
        result.load_velocity[keep],
        result.load_acceleration[keep],
        result.motor_torque,
    )
    return fit.result()


class Hand(NamedTuple):
    """A hand moving along ``motion`` and holding the load through ``coupling``."""

    motion: HandMotion
    coupling: HandCoupling

    def force(self, t: float, load_position: float, load_velocity: float) -> float:
        """d_l = Kh (x_h(t) - x_l) + Bh (x_h'(t) - x_l'), N, on the load at time ``t`` s."""
        position, velocity = self.motion.trajectory(np.array([t], dtype=np.float64))
        kh, bh = self.coupling
        return float(kh * (position[0] - load_position) + bh * (velocity[0] - load_velocity))


# -- linear analysis -------------------------------------------------------------------------


class ClosedLoop(NamedTuple):
    """x[k+1] = A x[k] + B [x_h, x_h', f][k]; ``velocity`` and ``command`` rows read x.

    ``f`` is an extra force on the load (for the driving-point impedance).
    """

    A: Matrix
    B: Matrix
    velocity: Matrix
    command: Matrix


def closed_loop(
    controller: ZeroForceController | None,
    plant: ActuatorParams,
    coupling: HandCoupling = HandCoupling(0.0, 0.0),
    delay_samples: int = 0,
    torque_gain: float = 1.0,
) -> ClosedLoop:
    """The nominal discrete loop of the plant ``plant`` with the hand and the controller.

    The controller enters with the matrices it steps with (its inner loop
    over one nominal interval, the observer's steady-state filter, the
    estimate's full share); saturation and fallback are left out (a linear
    model).  ``None``: the motor off.  The command computed at sample k is
    applied from k + ``delay_samples``, times ``torque_gain`` (a torque-constant
    error the controller does not know of).
    """
    dt = controller_dt(controller)
    ap, bp = zoh(*coupled_plant(plant, coupling), dt)  # inputs tau, x_h, x_h', f
    velocity_row = _load_rows(plant)[1]
    if controller is None:
        return ClosedLoop(ap, bp[:, 1:].copy(), velocity_row, np.zeros(4))
    inner = controller.loop
    ac, bc = controller.discrete(int(round(dt * 1e9)))
    obs = controller.observer
    n_obs = 0 if obs is None else obs.discretization().A.shape[0]
    n_ctrl = ac.shape[0]
    n_hist = delay_samples + 1
    i_ctrl, i_obs = 4, 4 + n_ctrl
    i_hist = i_obs + n_obs
    total = i_hist + n_hist
    n = controller.params.transmission_ratio
    last = i_hist + delay_samples  # the torque commanded for [k-1, k]
    taps = np.zeros((len(INNER_INPUTS), total))  # the inner loop's inputs as rows over the state
    taps[0, 1] = controller.params.spring_stiffness  # the measured spring force
    taps[1, last] = -n  # the applied force, -Nm tau
    observer_rows = np.zeros((n_obs, total))  # the observer's next state
    if obs is not None:
        # a fixed filter: estimate C z + D w and next state A z + B w, w = [theta_m, x_s, ., .]
        d = obs.discretization()
        observer_rows[:, i_obs:i_hist] = d.A
        observer_rows[:, 0] += d.B[:, 0]
        observer_rows[:, 1] += d.B[:, 1]
        reaction = np.zeros(total)
        reaction[i_obs:i_hist] = d.C
        reaction[0] += d.D[0]
        reaction[1] += d.D[1]
        taps[2] = -reaction  # the reference: minus the weighted reaction, full share
    command = -(inner.C[0] @ np.eye(n_ctrl, total, i_ctrl) + inner.D[0] @ taps) / n
    big_a = np.zeros((total, total))
    big_b = np.zeros((total, 3))
    big_a[:4, :4] = ap
    big_b[:4] = bp[:, 1:]
    torque_column = torque_gain * bp[:, 0]
    if delay_samples == 0:
        big_a[:4] += np.outer(torque_column, command)
    else:
        big_a[:4, i_hist + delay_samples - 1] += torque_column
    big_a[i_ctrl:i_obs] = bc @ taps
    big_a[i_ctrl:i_obs, i_ctrl:i_obs] += ac
    big_a[i_obs:i_hist] = observer_rows
    big_a[i_hist] = command
    for j in range(1, n_hist):
        big_a[i_hist + j, i_hist + j - 1] = 1.0
    velocity = np.zeros(total)
    velocity[:4] = velocity_row
    return ClosedLoop(big_a, big_b, velocity, command)


def controller_dt(controller: ZeroForceController | None) -> float:
    """The sample interval of the analysis (1 ms for the motor off)."""
    return 1e-3 if controller is None else controller.dt


def poles(loop: ClosedLoop) -> NDArray[np.complex128]:
    """The closed loop's discrete poles."""
    return np.linalg.eigvals(loop.A).astype(np.complex128)


def is_stable(loop: ClosedLoop, coupled: bool) -> bool:
    """Every pole inside the unit circle (no hand: the free position's z = 1 is allowed once)."""
    z = poles(loop)
    inside = np.abs(z) < 1.0 - 1e-9
    if coupled:
        return bool(np.all(inside))
    at_one = np.abs(z - 1.0) < 1e-6
    return bool(np.all(inside | at_one) and np.count_nonzero(at_one) <= 1)


def _response(
    loop: ClosedLoop, dt: float, frequencies_hz: ArrayLike, column: int, row: Matrix
) -> NDArray[np.complex128]:
    identity = np.eye(loop.A.shape[0])
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    out = np.empty(f.size, dtype=complex)
    for i, fi in enumerate(f):
        z = np.exp(2j * math.pi * fi * dt)
        out[i] = row @ np.linalg.solve(z * identity - loop.A, loop.B[:, column])
    return out


def driving_point_impedance(
    controller: ZeroForceController | None,
    plant: ActuatorParams,
    frequencies_hz: ArrayLike,
    delay_samples: int = 0,
) -> NDArray[np.complex128]:
    """Z(jw) = F / v_l the hand feels at the load (no hand dynamics), N s/m.

    The force enters held over each sample and the velocity is read at the
    samples, which alone delays the response by half a sample; that artefact
    of the analysis (not of the controller) is taken out, so that the motor
    off, a passive mechanism, comes out passive.
    """
    loop = closed_loop(controller, plant, HandCoupling(0.0, 0.0), delay_samples)
    dt = controller_dt(controller)
    f = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    half_sample = np.exp(-1j * math.pi * f * dt)
    return half_sample / _response(loop, dt, f, 2, loop.velocity)


def fit_impedance(
    frequencies_hz: ArrayLike, impedance: NDArray[np.complex128]
) -> tuple[float, float]:
    """(m, b) of Z(jw) ~ b + j w m by least squares over the given band."""
    w = 2.0 * math.pi * np.asarray(frequencies_hz, dtype=float)
    zeros, ones = np.zeros_like(w), np.ones_like(w)
    design = np.vstack([np.column_stack([zeros, ones]), np.column_stack([w, zeros])])
    target = np.concatenate([impedance.real, impedance.imag])
    (mass, damping), *_ = np.linalg.lstsq(design, target, rcond=None)
    return float(mass), float(damping)


class Margins(NamedTuple):
    """How far a design is from instability, found on the closed loop's poles.

    ``torque_gain`` is the range of factors on the torque the drive really
    applies (a torque-constant error: the controller believes its command)
    within which the loop stays stable; ``delay_ms`` the command delay it
    tolerates (beyond the one analysed).
    """

    torque_gain_low: float
    torque_gain_high: float
    delay_ms: float


def margins(
    controller: ZeroForceController,
    plant: ActuatorParams,
    coupling: HandCoupling,
    delay_samples: int = 0,
    longest_delay: int = 30,
) -> Margins:
    """:class:`Margins` of ``controller`` on ``plant`` with ``coupling`` (bisection on poles)."""

    def stable(gain: float, delay: int = delay_samples) -> bool:
        return is_stable(closed_loop(controller, plant, coupling, delay, gain), coupled=True)

    if not stable(1.0):
        return Margins(math.nan, math.nan, 0.0)

    def edge(inside: float, outside: float) -> float:
        if stable(outside):
            return outside
        for _ in range(30):
            middle = math.sqrt(inside * outside)
            inside, outside = (middle, outside) if stable(middle) else (inside, middle)
        return inside

    extra = 0
    while extra < longest_delay and stable(1.0, delay_samples + extra + 1):
        extra += 1
    return Margins(edge(1.0, 0.01), edge(1.0, 100.0), extra * controller.dt * 1e3)


# -- design summary (the `rfsea design` command and the benchmark) ------------------------

#: The band the felt mass and damping are fitted over, Hz (where hands move).
HAND_BAND_HZ = (0.1, 1.5)

#: Plant errors the designs must survive (the controller keeps Table 1): each parameter alone.
PLANT_ERRORS = tuple(
    (name, factor)
    for name in ("load_mass", "load_damping", "spring_stiffness")
    for factor in (0.7, 1.3)
)


def perturbed(params: ActuatorParams, name: str, factor: float) -> ActuatorParams:
    """``params`` with ``name`` scaled by ``factor``."""
    from dataclasses import replace

    return replace(params, **{name: getattr(params, name) * factor})


class DesignSummary(NamedTuple):
    """The linear figures of one design (or the motor off) on the full RFSEA model."""

    label: str
    mass: float  # felt mass over HAND_BAND_HZ, kg
    damping: float  # felt damping, N s/m
    passive_up_to_hz: float  # Re Z >= 0 from 0 up to this frequency (inf: everywhere checked)
    slowest_pole_hz: float  # natural frequency of the least damped closed-loop pole, hand coupled
    least_damping_ratio: float  # its damping ratio
    margins: Margins | None  # with the stiffest coupling; None for the motor off
    unstable: tuple[str, ...]  # "coupling / plant error / delay" cases with an unstable loop
    cases: int  # how many cases were checked


def _least_damped(loop: ClosedLoop, dt: float) -> tuple[float, float]:
    z = poles(loop)
    z = z[np.abs(z - 1.0) > 1e-6]
    s = np.log(z.astype(complex)) / dt
    wn = np.abs(s)
    zeta = -s.real / np.where(wn > 0, wn, 1.0)
    i = int(np.argmin(zeta))
    return float(wn[i] / (2 * math.pi)), float(zeta[i])


def design_summary(
    label: str,
    controller: ZeroForceController | None,
    params: ActuatorParams,
    delays: Sequence[int] = (2, 3),
) -> DesignSummary:
    """Felt impedance, passivity, poles and margins of a design, and where it is unstable.

    The unstable cases are searched over :data:`HAND_COUPLINGS`, the plant errors
    of :data:`PLANT_ERRORS` and ``delays`` (command delays in samples).
    """
    band = np.linspace(*HAND_BAND_HZ, 30)
    delay = delays[0]
    mass, damping = fit_impedance(band, driving_point_impedance(controller, params, band, delay))
    dt = controller_dt(controller)
    sweep = np.logspace(-2, math.log10(0.45 / dt), 400)
    real = driving_point_impedance(controller, params, sweep, delay).real
    negative = np.nonzero(real < 0)[0]
    passive_up_to = math.inf if negative.size == 0 else float(sweep[negative[0]])
    stiff = max(HAND_COUPLINGS, key=lambda h: (h.stiffness, -h.damping))
    frequency, zeta = _least_damped(closed_loop(controller, params, stiff, delay), dt)
    unstable = []
    cases = 0
    plants = [("nominal", params)] + [
        (f"{name} x{factor:g}", perturbed(params, name, factor)) for name, factor in PLANT_ERRORS
    ]
    for coupling in HAND_COUPLINGS:
        for plant_label, plant in plants:
            for d in delays if controller is not None else (0,):
                cases += 1
                if not is_stable(closed_loop(controller, plant, coupling, d), coupled=True):
                    unstable.append(f"{coupling.label} / {plant_label} / {d} ms")
    found = None if controller is None else margins(controller, params, stiff, delay)
    return DesignSummary(
        label, mass, damping, passive_up_to, frequency, zeta, found, tuple(unstable), cases
    )
