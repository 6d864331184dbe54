"""Identifying an RFSEA axis from its own data: calibration excitation, FRFs, fit, checks.

A lab's stage has its own springs, load and motor, so Table 1 is only a
starting point.  This module turns a calibration run (motor-torque
excitation, load free, the two encoders) into the axis parameters, as the
thesis verified its model by frequency responses (Sec. 3, Figs. 6-8).

**Excitation.**  :class:`CalibrationExcitation` is a periodic multisine:
every frequency line ``k / period_s`` from ``min_frequency_hz`` to
``max_frequency_hz`` with the same amplitude and Schroeder phases
(``phi_k = -pi k (k - 1) / K``, a crest factor near 1.7), faded in over
``fade_in_s``.  Periodic because then a Welch estimate with rectangular
segments of one period each has no leakage at all (each segment holds whole
periods of every line) and the record's lines are the model's lines exactly;
a chirp or PRBS needs a tapered window, which smears the lightly damped
spring mode (~10 Hz, a half-power band of about 1 Hz) over neighbouring bins.
Open loop (no position hold) because a feedback loop makes the applied torque
depend on the encoders' quantization error and biases the FRF estimate H1;
the load does not run away: the damping (Bm + Bl/Nm^2, a 0.1 s time
constant with Table 1) stops the drift of a zero-mean torque, and the
lowest line and the amplitude are chosen (:func:`calibration_excitation`)
so that the predicted load travel stays within a fraction of the stage's
travel, with the peak torque within the drive's limit.

**Model** (eqs. 14-18, dl = 0).  With the impedances pm = Jm s^2 + Bm s,
pl = Ml s^2 + Bl s, ps = Ms s^2 + Bs s + Ks::

    theta_m / tau_m = 1 / (pm + pl ps / (Nm^2 (pl + ps)))            (motor angle)
    x_s / tau_m     = -(1 / Nm) pl / (pl + ps) * theta_m / tau_m      (spring deformation)

**Identifiability.**  The ratio of the two, -Nm x_s / theta_m = pl / (pl + ps),
fixes Ml, Bl, Ms, Bs relative to Ks; the motor-angle response then fixes Jm,
Bm and the scale Ks / Nm^2.  So with the transmission ratio Nm given (it
cannot be told apart from the spring encoder's scale), all seven of Jm, Bm,
Ml, Bl, Ms, Bs, Ks are identifiable, on the torque scale of the recorded
effort.  The joint states carry torque as Kt times the drive's current: if
Kt is off by a factor k, every identified value is off by the same factor k
(every impedance scales with the torque, the ratio does not see it).  Kt itself needs a
force reference (a load cell) and is not fitted here; ``fixed`` holds any
parameter known better from elsewhere (a weighed load, a data sheet).

**Any other record** (:func:`identify_record`).  A multisine of another
period is found (:func:`detect_period`) and treated as the calibration's.  A
chirp, PRBS or an experiment with the drive moving gets windowed (Hann,
Welch/H1) estimates, checked for excitation below, at and above the spring
mode (:func:`check_excitation`: the refusal names the band and the response
that lack it); their fit, biased by the window at the spring mode, starts a
time-domain fit (:func:`fit_time_domain`): the model simulated with the
recorded torque, least squares on both encoders in units of their
quantization.

**Fit.**  A linear least-squares start (Levy's method on the ratio, then on
the motor response), then nonlinear least squares
(:func:`scipy.optimize.least_squares`) on the complex log of model over
measurement of both FRFs (log magnitude and phase error), each line weighted
by its coherence, over the logarithms of the free parameters.  The Jacobian
at the solution, scaled by the residual variance, gives the covariance and
so the standard uncertainty of each parameter.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, Collection, Mapping, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError, ParameterError
from .model import zoh
from .params import ActuatorParams
from .validation import check_interval, finite_number, positive_number

#: The parameters :func:`fit_parameters` identifies, in the order of its vectors.
IDENTIFIED = (
    "motor_inertia",
    "motor_damping",
    "load_mass",
    "load_damping",
    "spring_mass",
    "spring_damping",
    "spring_stiffness",
)

#: Thesis symbols of :data:`IDENTIFIED`, for tables.
SYMBOLS = dict(zip(IDENTIFIED, ("Jm", "Bm", "Ml", "Bl", "Ms", "Bs", "Ks")))


@dataclass(frozen=True)
class CalibrationExcitation:
    """A periodic multisine motor torque for identification (see the module docstring).

    Attributes
    ----------
    peak_torque : float
        Largest torque magnitude of the signal, N m.
    period_s : float
        Period, s; the frequency lines are multiples of ``1 / period_s``.
    min_frequency_hz, max_frequency_hz : float
        Band of the excited lines, Hz.
    fade_in_s : float
        Raised-cosine fade-in at the start, s (0: none).
    """

    peak_torque: float = 0.05
    period_s: float = 2.0
    min_frequency_hz: float = 0.5
    max_frequency_hz: float = 40.0
    fade_in_s: float = 1.0

    def __post_init__(self) -> None:
        positive_number(self.peak_torque, "peak_torque")
        positive_number(self.period_s, "period_s")
        positive_number(self.min_frequency_hz, "min_frequency_hz")
        positive_number(self.max_frequency_hz, "max_frequency_hz")
        finite_number(self.fade_in_s, "fade_in_s", minimum=0.0)
        if self.min_frequency_hz < 1.0 / self.period_s - 1e-9:
            raise ParameterError(
                f"min_frequency_hz ({self.min_frequency_hz:g} Hz) must be at least "
                f"1 / period_s ({1.0 / self.period_s:g} Hz)"
            )
        if self.line_numbers.size < 3:
            raise ParameterError(
                "the excitation needs at least 3 frequency lines between min_frequency_hz "
                f"and max_frequency_hz at a spacing of 1 / period_s = {1 / self.period_s:g} Hz"
            )

    @property
    def line_numbers(self) -> NDArray[np.int64]:
        """Harmonic numbers k of the excited lines (frequency k / period_s)."""
        first = math.ceil(self.min_frequency_hz * self.period_s - 1e-9)
        last = math.floor(self.max_frequency_hz * self.period_s + 1e-9)
        return np.arange(first, last + 1, dtype=np.int64)

    @property
    def frequencies_hz(self) -> NDArray[np.float64]:
        """Frequencies of the excited lines, Hz."""
        return self.line_numbers / self.period_s

    def _phases(self) -> NDArray[np.float64]:
        count = self.line_numbers.size
        k = np.arange(1, count + 1, dtype=np.float64)
        return -math.pi * k * (k - 1.0) / count

    @functools.cached_property
    def _unit_peak(self) -> float:
        """Peak of the unscaled sum of unit sines over one period.

        A grid of 50 points per cycle of the highest line, then the largest
        few refined by a bounded scalar search, so that the scaled signal never
        exceeds ``peak_torque`` by more than 1e-9 of it between grid points.
        """
        from scipy import optimize

        step = 1.0 / (50.0 * self.max_frequency_hz)
        t = np.arange(0.0, self.period_s, step)
        values = np.abs(self._sum(t))
        peak = 0.0
        for k in np.argsort(values)[-8:]:
            found = optimize.minimize_scalar(
                lambda x: -abs(float(self._sum(np.array([x]))[0])),
                bounds=(t[k] - step, t[k] + step),
                method="bounded",
                options={"xatol": 1e-12},
            )
            peak = max(peak, float(values[k]), -float(found.fun))
        return peak

    def _sum(self, t: NDArray[np.float64]) -> NDArray[np.float64]:
        """sum_k sin(2 pi f_k t + phi_k) at times ``t`` (any shape), in chunks of 4096 times."""
        omega = 2.0 * math.pi * self.frequencies_hz
        phases = self._phases()
        times = np.asarray(t, dtype=np.float64)
        flat = times.reshape(-1)
        total = np.empty(flat.shape)
        for start in range(0, flat.size, 4096):
            chunk = flat[start : start + 4096]
            total[start : start + 4096] = np.sin(np.outer(chunk, omega) + phases).sum(axis=1)
        return total.reshape(times.shape)

    @property
    def line_amplitude(self) -> float:
        """Torque amplitude of every line, N m."""
        return self.peak_torque / self._unit_peak

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        """The motor torque at times ``t`` (s, from the start of the run), N m."""
        times = np.asarray(t, dtype=np.float64)
        torque = self.line_amplitude * self._sum(times)
        if self.fade_in_s > 0.0:
            ramp = np.clip(times / self.fade_in_s, 0.0, 1.0)
            torque = torque * 0.5 * (1.0 - np.cos(math.pi * ramp))
        return np.where(times < 0.0, 0.0, torque)

    def settle_s(self) -> float:
        """Time from the start after which the response is periodic: the fade-in and one period."""
        return self.fade_in_s + self.period_s


def predicted_travel(
    params: ActuatorParams, excitation: CalibrationExcitation, margin: float = 1.5
) -> float:
    """Peak load travel of the excitation's steady state on ``params`` (times ``margin``), m.

    The periodic load position sum_k A |G_l(f_k)| sin(...) of eq. (14)'s
    x_l / tau_m, with ``margin`` for a stage whose damping is below the nominal
    one (travel at low frequency goes as 1 / damping).
    """
    from .model import transfer_functions

    g = transfer_functions(params, excitation.frequencies_hz).load_position_per_torque
    t = np.linspace(0.0, excitation.period_s, 4000, endpoint=False)
    omega = 2.0 * math.pi * excitation.frequencies_hz
    phases = excitation._phases()
    x = np.zeros_like(t)
    for w, phi, gain in zip(omega, phases, g):
        x += abs(gain) * np.sin(w * t + phi + np.angle(gain))
    x *= excitation.line_amplitude
    return float(margin * (np.max(x) - np.min(x)))


def calibration_excitation(
    params: ActuatorParams,
    max_torque: float,
    travel_m: float,
    *,
    torque_fraction: float = 0.8,
    period_s: float = 2.0,
    min_frequency_hz: float = 0.5,
    max_frequency_hz: float = 40.0,
    fade_in_s: float = 1.0,
) -> CalibrationExcitation:
    """The excitation for a stage: peak torque within the drive, travel within the stops.

    Parameters
    ----------
    params : ActuatorParams
        The nominal model (Table 1, or a previous identification).
    max_torque : float
        The drive's torque limit, N m (``DriveLimits.max_torque(Kt)``).
    travel_m : float
        Load travel from the start position to either end, m.
    torque_fraction : float
        Peak torque as a fraction of ``max_torque`` (the rest is headroom).

    The peak torque is ``torque_fraction * max_torque``, lowered if the
    predicted load travel (:func:`predicted_travel`, with its margin) would
    exceed half of ``travel_m`` either way of the start position.
    """
    positive_number(max_torque, "max_torque")
    positive_number(travel_m, "travel_m")
    if not 0.0 < torque_fraction <= 1.0:
        raise ParameterError(f"torque_fraction must be in (0, 1], got {torque_fraction!r}")
    excitation = CalibrationExcitation(
        torque_fraction * max_torque, period_s, min_frequency_hz, max_frequency_hz, fade_in_s
    )
    swing = predicted_travel(params, excitation)  # peak to peak, with margin
    allowed = travel_m  # peak-to-peak swing around the start: half the travel either way
    if swing > allowed:
        excitation = CalibrationExcitation(
            excitation.peak_torque * allowed / swing,
            period_s,
            min_frequency_hz,
            max_frequency_hz,
            fade_in_s,
        )
    return excitation


class FrequencyResponse(NamedTuple):
    """Measured frequency responses of one axis at the excited lines.

    Attributes
    ----------
    frequencies_hz : ndarray
        The lines, Hz.
    motor_angle_per_torque, spring_deformation_per_torque : ndarray of complex
        H1 estimates (cross spectrum over input spectrum), rad/(N m) and m/(N m).
    motor_angle_coherence, spring_deformation_coherence : ndarray
        Coherence of each with the torque (0 to 1): the lower of the magnitude-squared
        coherence between segments and the output's share above the noise floor
        (see :func:`estimate_frequency_response`).
    segments : int
        Number of averaged segments.
    dt : float
        Sample interval of the record, s.
    """

    frequencies_hz: NDArray[np.float64]
    motor_angle_per_torque: NDArray[np.complex128]
    spring_deformation_per_torque: NDArray[np.complex128]
    motor_angle_coherence: NDArray[np.float64]
    spring_deformation_coherence: NDArray[np.float64]
    segments: int
    dt: float


#: Fewest segments (periods) a frequency response is averaged over.
MIN_SEGMENTS = 4

#: Coherence every used line must reach, and the share of the lines that must reach it.
MIN_COHERENCE = 0.9
MIN_COHERENT_SHARE = 0.6


def estimate_frequency_response(
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    dt: float,
    *,
    segment_s: float = 2.0,
    settle_s: float = 3.0,
    min_frequency_hz: float = 0.0,
    max_frequency_hz: float = math.inf,
) -> FrequencyResponse:
    """Welch estimates (``scipy.signal.csd``, rectangular segments) of both FRFs.

    The record after ``settle_s`` is cut into segments of ``segment_s`` (one
    period of the excitation: no leakage, see the module docstring); each
    segment's mean is removed.  Lines are the bins whose torque power is at
    least 1e-3 of the strongest, within the band given.  The coherence of each
    line is the lower of the usual one (between segments) and the share of
    the output power above the noise floor, the median output power of the
    unexcited bins: a quantized periodic record repeats its quantization error
    in every segment, which the usual coherence cannot see.

    Raises
    ------
    InputError
        Signals of different lengths, too short a record (fewer than
        :data:`MIN_SEGMENTS` segments after ``settle_s``), or no torque.
    """
    from scipy import signal  # local: scipy.signal takes most of a second to import

    dt = check_interval(dt)
    u, theta, xs = (
        np.asarray(v, dtype=np.float64) for v in (motor_torque, motor_angle, spring_deformation)
    )
    if not (u.shape == theta.shape == xs.shape) or u.ndim != 1:
        raise InputError(
            "motor_torque, motor_angle and spring_deformation must be 1-D arrays of one length, "
            f"got shapes {u.shape}, {theta.shape}, {xs.shape}"
        )
    per_segment = int(round(segment_s / dt))
    start = int(round(settle_s / dt))
    usable = u.size - start
    segments = usable // per_segment if per_segment > 0 else 0
    if segments < MIN_SEGMENTS:
        needed = settle_s + MIN_SEGMENTS * segment_s
        raise InputError(
            f"record too short: {u.size * dt:.1f} s, of which {max(usable, 0) * dt:.1f} s after "
            f"the first {settle_s:g} s; record at least {needed:g} s of the calibration "
            f"excitation ({MIN_SEGMENTS} periods of {segment_s:g} s after the fade-in)"
        )
    stop = start + segments * per_segment
    u, theta, xs = u[start:stop], theta[start:stop], xs[start:stop]
    if not np.any(u != u[0]):
        raise InputError("the motor torque is constant: the bag holds no excitation")
    fs = 1.0 / dt

    def spectrum(
        first: NDArray[np.float64], second: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
        f, p = signal.csd(
            first,
            second,
            fs=fs,
            window="boxcar",
            nperseg=per_segment,
            noverlap=0,
            detrend="constant",
        )
        return np.asarray(f, dtype=np.float64), np.asarray(p, dtype=np.complex128)

    f, _ = spectrum(u, u)
    _, put = spectrum(u, theta)
    _, pux = spectrum(u, xs)
    puu, ptt, pxx = (spectrum(v, v)[1].real for v in (u, theta, xs))
    strongest = np.max(puu[1:]) if puu.size > 1 else 0.0
    lines = (
        (f > 0.0)
        & (f >= min_frequency_hz)
        & (f <= max_frequency_hz)
        & (puu >= 1e-3 * strongest)
        & (strongest > 0.0)
    )
    if not np.any(lines):
        raise InputError("no excited frequency lines in the band: the torque carries no excitation")
    # the unexcited bins hold the noise and distortion floor (quantization is close to white);
    # an error that repeats every period (a quantized periodic signal) is invisible to the
    # coherence between segments, but not to the floor
    unexcited = (f > 0.0) & (puu < 1e-6 * strongest)
    floors = [float(np.median(p[unexcited])) if np.any(unexcited) else 0.0 for p in (ptt, pxx)]
    coherences = []
    for cross, output, floor in ((put, ptt, floors[0]), (pux, pxx, floors[1])):
        with np.errstate(divide="ignore", invalid="ignore"):
            between = np.abs(cross[lines]) ** 2 / (puu[lines] * output[lines])
            against_floor = output[lines] / (output[lines] + floor)
        coherences.append(np.nan_to_num(np.minimum(between, against_floor), nan=0.0))
    return FrequencyResponse(
        frequencies_hz=f[lines],
        motor_angle_per_torque=put[lines] / puu[lines],
        spring_deformation_per_torque=pux[lines] / puu[lines],
        motor_angle_coherence=coherences[0],
        spring_deformation_coherence=coherences[1],
        segments=int(segments),
        dt=dt,
    )


def sampled_response(
    params: ActuatorParams, frequencies_hz: ArrayLike, dt: float
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """theta_m / tau_m and x_s / tau_m of the axis as a record at ``dt`` measures them.

    The zero-order-hold discretization of eq. (14) with dl = 0 (see
    :func:`_sampled_response`), at ``frequencies_hz`` below the Nyquist frequency.
    """
    values = np.array([getattr(params, name) for name in IDENTIFIED])
    f = np.asarray(frequencies_hz, dtype=np.float64)
    return _sampled_response(values, params.transmission_ratio, f, check_interval(dt))


def _sampled_response(
    values: NDArray[np.float64], nm: float, frequencies_hz: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """Both FRFs of the sampled axis from a vector of :data:`IDENTIFIED` values.

    What a record at ``dt`` measures: the torque held over each sample
    (zero-order hold) and the encoders read at the sample stamps (the
    package's timing, :mod:`rfsea_core.plant`), so the response is
    C (z I - Ad)^-1 Bd at z = exp(j 2 pi f dt) of the exact ZOH
    discretization, not eq. (14) at s = j 2 pi f: at 10 Hz and 1 kHz the two
    differ by 5 degrees of phase, as much as the damping shows.
    """
    ad, bd = _sampled_system(values, nm, dt)
    z = np.exp(2j * math.pi * np.asarray(frequencies_hz) * dt)
    resolvent = z[:, None, None] * np.eye(4) - ad
    states = np.linalg.solve(resolvent, np.broadcast_to(bd, (z.size, 4, 1)))
    return states[:, 0, 0], states[:, 1, 0]


def _sampled_system(
    values: NDArray[np.float64], nm: float, dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(Ad, Bd) of the axis (states theta_m, x_s and their rates; dl = 0), torque held over dt."""
    jm, bm, ml, bl, ms, bs, ks = values
    mass = np.array([[jm + ml / nm**2, ml / nm], [ml / nm, ms + ml]])
    damping = np.array([[bm + bl / nm**2, bl / nm], [bl / nm, bs + bl]])
    inverse_mass = np.linalg.inv(mass)
    a = np.zeros((4, 4))
    a[0:2, 2:4] = np.eye(2)
    a[2:4, 1] = -inverse_mass[:, 1] * ks
    a[2:4, 2:4] = -inverse_mass @ damping
    b = np.zeros((4, 1))
    b[2:4, 0] = inverse_mass[:, 0]
    return zoh(a, b, dt)


def linear_start(response: FrequencyResponse, transmission_ratio: float) -> NDArray[np.float64]:
    """Values of :data:`IDENTIFIED` by two linear least-squares fits (Levy's method).

    The ratio a = -Nm x_s / theta_m = pl / (pl + ps) gives
    a (1 + (Ml + Ms)/Ks s^2 + (Bl + Bs)/Ks s) = Ml/Ks s^2 + Bl/Ks s, linear in
    the four ratios to Ks; then 1 / (theta_m / tau_m) = Jm s^2 + Bm s + Ks/Nm^2 g(s)
    with g = pl ps / (Ks (pl + ps)) known, linear in Jm, Bm and Ks.  Weighted
    by coherence like the nonlinear fit.  Negative results are replaced by
    small positive values (the nonlinear fit works on logarithms).
    """
    nm = transmission_ratio
    s = 2j * math.pi * response.frequencies_hz
    weight = _weights(response)
    ratio = -nm * response.spring_deformation_per_torque / response.motor_angle_per_torque
    # a = u1 s^2 (1 - a) - u2 a s^2 + u3 s (1 - a) - u4 a s, u = [Ml, Ms, Bl, Bs] / Ks
    columns = (
        np.stack([s**2 * (1 - ratio), -ratio * s**2, s * (1 - ratio), -ratio * s], axis=1)
        * weight[1][:, None]
    )
    rhs = ratio * weight[1]
    u = _real_lstsq(columns, rhs)
    ml_k, ms_k, bl_k, bs_k = np.maximum(u, [1e-9, 1e-9, 1e-9, 1e-9])
    g = (ml_k * s**2 + bl_k * s) * (ms_k * s**2 + bs_k * s + 1.0)
    g = g / ((ml_k + ms_k) * s**2 + (bl_k + bs_k) * s + 1.0)
    # undo the hold and the sampling to first order: H_sampled ~ G(s) sinc(w dt/2) exp(-s dt/2)
    half = math.pi * response.frequencies_hz * response.dt
    inverse = np.sinc(half / math.pi) * np.exp(-1j * half) / response.motor_angle_per_torque
    columns = np.stack([s**2, s, g / nm**2], axis=1)
    # relative weighting: the inverse response spans decades, divide each row by its size
    scale = weight[0] / np.abs(inverse)
    jm, bm, ks = _real_lstsq(columns * scale[:, None], inverse * scale)
    ks = max(ks, 1.0)
    values = np.array([jm, bm, ml_k * ks, bl_k * ks, ms_k * ks, bs_k * ks, ks])
    return np.asarray(np.maximum(values, 1e-12), dtype=np.float64)


def _real_lstsq(columns: NDArray[Any], rhs: NDArray[Any]) -> NDArray[np.float64]:
    """Real x minimizing |columns x - rhs| over complex rows (real and imaginary parts stacked)."""
    a = np.concatenate([columns.real, columns.imag])
    b = np.concatenate([rhs.real, rhs.imag])
    norms = np.linalg.norm(a, axis=0)
    norms[norms == 0.0] = 1.0
    x, *_ = np.linalg.lstsq(a / norms, b, rcond=None)
    return np.asarray(x / norms, dtype=np.float64)


#: Largest coherence used in the weights: a noise-free record would otherwise weigh infinitely.
COHERENCE_CEILING = 1.0 - 1e-10


def _weights(response: FrequencyResponse) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weights of the log-residuals of each line: 1 / their standard deviation (Bendat & Piersol).

    The relative random error of an H1 estimate is sqrt((1 - g^2) / (2 n g^2))
    for coherence g^2 over n segments (Bendat & Piersol); the segments are not
    counted here because the floor part of the coherence does not average
    out (it repeats every period), and the fit scales the covariance by the
    residuals anyway.
    """
    out = []
    for coherence in (response.motor_angle_coherence, response.spring_deformation_coherence):
        g2 = np.clip(coherence, 1e-6, COHERENCE_CEILING)
        out.append(np.sqrt(2.0 * g2 / (1.0 - g2)))
    return out[0], out[1]


class Identification(NamedTuple):
    """The result of :func:`fit_parameters`.

    Attributes
    ----------
    params : ActuatorParams
        The nominal parameters with the identified values in place.
    std : dict
        Standard uncertainty (one sigma) of each identified value, same unit; 0 for fixed ones.
    fixed : tuple of str
        The parameters held at given values.
    correlation : ndarray
        Correlation matrix of the free parameters' logarithms (order of :data:`IDENTIFIED`
        without the fixed ones).
    residual_rms : float
        RMS of the weighted log-residuals (about 1 if the coherence tells the noise).
    lines : int
        Frequency lines used.
    method : str
        How the values were found: fitted to the frequency responses, or refined
        by the time-domain fit (:func:`fit_time_domain`).
    """

    params: ActuatorParams
    std: dict[str, float]
    fixed: tuple[str, ...]
    correlation: NDArray[np.float64]
    residual_rms: float
    lines: int
    method: str = "frequency responses"


def _identification(
    base: ActuatorParams,
    values: NDArray[np.float64],
    free: Sequence[int],
    fixed: Collection[str],
    jac: NDArray[np.float64],
    scale: float,
    residual_variance: float,
    lines: int,
    method: str = "frequency responses",
) -> Identification:
    """The :class:`Identification` of a least-squares fit in the parameters' logarithms.

    ``values`` are all :data:`IDENTIFIED` values, ``free`` the indices fitted,
    ``jac`` the residuals' Jacobian in their logarithms, and the covariance is
    ``inv(J^T J) * scale`` (the residual variance, inflated for correlated
    residuals where they are).
    """
    try:
        covariance = np.linalg.inv(jac.T @ jac) * scale
    except np.linalg.LinAlgError:
        covariance = np.full((len(free), len(free)), np.inf)
    log_std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
    std = {name: 0.0 for name in IDENTIFIED}
    for k, index in enumerate(free):
        std[IDENTIFIED[index]] = float(values[index] * log_std[k])
    with np.errstate(divide="ignore", invalid="ignore"):
        correlation = covariance / np.outer(log_std, log_std)
    identified = base.replace(**{name: float(v) for name, v in zip(IDENTIFIED, values)})
    return Identification(
        identified,
        std,
        tuple(name for name in IDENTIFIED if name in fixed),
        correlation,
        math.sqrt(residual_variance),
        lines,
        method,
    )


def fit_parameters(
    response: FrequencyResponse,
    nominal: ActuatorParams,
    fixed: Mapping[str, float] | None = None,
) -> Identification:
    """Fit :data:`IDENTIFIED` to measured FRFs; the other fields of ``nominal`` are kept.

    Parameters
    ----------
    response : FrequencyResponse
        From :func:`estimate_frequency_response`.
    nominal : ActuatorParams
        Gives the transmission ratio Nm, the torque constant, the encoder quanta.
    fixed : mapping, optional
        Parameters of :data:`IDENTIFIED` held at these values (SI units).

    Raises
    ------
    ParameterError
        A fixed name that is not identified here, or a value that is not positive.
    InputError
        Too few lines for the free parameters.
    """
    from scipy import optimize

    fixed = dict(fixed or {})
    for name, value in fixed.items():
        if name not in IDENTIFIED:
            raise ParameterError(
                f"cannot fix {name!r}: the identified parameters are {', '.join(IDENTIFIED)}"
            )
        positive_number(value, name)
    free = [k for k, name in enumerate(IDENTIFIED) if name not in fixed]
    if not free:
        raise ParameterError("every identified parameter is fixed: nothing left to fit")
    lines = response.frequencies_hz.size
    if 4 * lines < len(free) + 1:
        raise InputError(f"{lines} frequency lines cannot determine {len(free)} parameters")
    nm = nominal.transmission_ratio
    start = linear_start(response, nm)
    for name, value in fixed.items():
        start[IDENTIFIED.index(name)] = value
    frequencies = response.frequencies_hz
    dt = response.dt
    w_motor, w_spring = _weights(response)
    measured_motor = response.motor_angle_per_torque
    measured_spring = response.spring_deformation_per_torque

    def residuals(log_free: NDArray[np.float64]) -> NDArray[np.float64]:
        values = start.copy()
        values[free] = np.exp(log_free)
        motor, spring = _sampled_response(values, nm, frequencies, dt)
        e_motor = np.log(motor / measured_motor) * w_motor
        e_spring = np.log(spring / measured_spring) * w_spring
        return np.concatenate([e_motor.real, e_motor.imag, e_spring.real, e_spring.imag])

    x0 = np.log(start[free])
    best = None
    # the linear start, and Table 1-like restarts scaled to it, guard against a local minimum
    for guess in (x0, np.log(_nominal_vector(nominal)[free])):
        solution = optimize.least_squares(residuals, guess, method="lm", x_scale=1.0, max_nfev=4000)
        if best is None or solution.cost < best.cost:
            best = solution
    assert best is not None
    values = start.copy()
    values[free] = np.exp(best.x)
    dof = max(best.fun.size - len(free), 1)
    residual_variance = float(2.0 * best.cost / dof)
    jac = np.asarray(best.jac, dtype=np.float64)
    return _identification(
        nominal, values, free, fixed, jac, residual_variance, residual_variance, int(lines)
    )


def _nominal_vector(params: ActuatorParams) -> NDArray[np.float64]:
    return np.array([max(getattr(params, name), 1e-12) for name in IDENTIFIED])


class TimeDomainCheck(NamedTuple):
    """How well a model reproduces a record's encoders from its torque.

    ``motor_angle_fit`` and ``spring_deformation_fit`` are
    1 - |measured - simulated| / |measured - mean|, in percent (100: exact),
    after the settling time, with the mean and linear trend removed from both.
    """

    motor_angle_fit: float
    spring_deformation_fit: float
    simulated_motor_angle: NDArray[np.float64]
    simulated_spring_deformation: NDArray[np.float64]


def time_domain_check(
    params: ActuatorParams,
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    dt: float,
    *,
    settle_s: float = 3.0,
) -> TimeDomainCheck:
    """Simulate ``motor_torque`` (held over each sample) through ``params``; compare encoders."""
    from scipy import signal

    from .plant import SensorModel, simulate

    u = np.asarray(motor_torque, dtype=np.float64)
    theta = np.asarray(motor_angle, dtype=np.float64)
    xs = np.asarray(spring_deformation, dtype=np.float64)
    result = simulate(
        params,
        u.size,
        dt,
        motor_torque=u,
        substeps=1,
        sensors=SensorModel(quantize=False),
        initial_state=[theta[0], xs[0], 0.0, 0.0],
    )
    start = min(int(round(settle_s / dt)), u.size - 2)

    def fit(measured: NDArray[np.float64], simulated: NDArray[np.float64]) -> float:
        m = signal.detrend(measured[start:])
        e = m - signal.detrend(simulated[start:])
        spread = float(np.linalg.norm(m))
        return 100.0 * (1.0 - float(np.linalg.norm(e)) / spread) if spread > 0 else 0.0

    return TimeDomainCheck(
        fit(theta, result.motor_angle),
        fit(xs, result.spring_deformation),
        result.motor_angle,
        result.spring_deformation,
    )


def check_calibration_record(
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    transmission_ratio: float,
    *,
    travel_m: float,
    torque_limit: float | None = None,
) -> None:
    """Refuse a record that cannot give a sound fit: clipped torque or the load at a stop.

    Raises
    ------
    InputError
        With what to change in the run: the torque sat at its largest value,
        three samples or more in a row, for more than 0.2 % of the samples
        (clipped by the drive), or reached
        ``torque_limit``; or the load went within 2 % of ``travel_m`` of the
        start position (an end stop).
    """
    u = np.asarray(motor_torque, dtype=np.float64)
    theta = np.asarray(motor_angle, dtype=np.float64)
    xs = np.asarray(spring_deformation, dtype=np.float64)
    peak = float(np.max(np.abs(u))) if u.size else 0.0
    if peak > 0.0:
        # clipped: flat tops, runs of 3 or more samples at the peak (a periodic signal whose
        # period is a whole number of samples reaches the same peak once a period: not clipped)
        top = np.abs(u) >= peak * (1.0 - 1e-9)
        runs = top[2:] & top[1:-1] & top[:-2]
        flat = np.zeros_like(top)
        for shift in range(3):
            flat[shift : shift + runs.size] |= runs
        at_peak = int(np.count_nonzero(flat))
        if at_peak > max(3, 0.002 * u.size):
            raise InputError(
                f"the motor torque is clipped: {at_peak} samples sit at its largest magnitude "
                f"{peak:.4g} N m; lower the excitation's amplitude below the drive's limit"
            )
        if torque_limit is not None and peak >= torque_limit * (1.0 - 1e-6):
            raise InputError(
                f"the motor torque reached the drive's limit ({torque_limit:.4g} N m); "
                "lower the excitation's amplitude"
            )
    load = xs + theta / transmission_ratio
    excursion = float(np.max(np.abs(load - load[0]))) if load.size else 0.0
    if excursion >= 0.98 * travel_m:
        raise InputError(
            f"the load travelled {excursion * 1e3:.1f} mm from its start, at the end of its "
            f"travel ({travel_m * 1e3:.0f} mm): lower the excitation's amplitude or raise its "
            "lowest frequency"
        )


def check_coherence(response: FrequencyResponse) -> None:
    """Refuse FRFs too noisy to fit: fewer than 60 % of the lines with coherence >= 0.9.

    Raises
    ------
    InputError
        Naming the response and its median coherence, and what to change.
    """
    for name, coherence in (
        ("motor angle", response.motor_angle_coherence),
        ("spring deformation", response.spring_deformation_coherence),
    ):
        share = float(np.mean(coherence >= MIN_COHERENCE))
        if share < MIN_COHERENT_SHARE:
            raise InputError(
                f"too little excitation: the {name} is coherent with the torque (>= "
                f"{MIN_COHERENCE}) on only {100 * share:.0f} % of the lines (median "
                f"{float(np.median(coherence)):.2f}); raise the excitation's amplitude or "
                "record longer"
            )


class TuningCurve(NamedTuple):
    """RMS error of an observer against a reference force over a range of one setting."""

    force_bandwidth_hz: NDArray[np.float64]
    rms_error: NDArray[np.float64]
    best_hz: float
    best_rms: float


#: Smallest RMS force a load cell must read for the tuning to mean anything, N.
MIN_TUNING_FORCE_RMS = 1.0


def tune_force_bandwidth(
    params: ActuatorParams,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    motor_torque: ArrayLike,
    reference_force: ArrayLike,
    dt: float,
    *,
    bandwidths_hz: ArrayLike | None = None,
    settle_s: float = 0.2,
) -> TuningCurve:
    """The default (``kalman``) observer's ``force_bandwidth_hz`` with the least RMS error.

    Runs the observer once per candidate bandwidth (default: 16 values from 2
    to 150 Hz, log-spaced) and returns the whole curve.

    Raises
    ------
    InputError
        The reference reads no force (RMS below :data:`MIN_TUNING_FORCE_RMS`):
        a load-free run cannot tell one bandwidth from another.
    """
    from .evaluation import rms_error
    from .factory import make_observer

    reference = np.asarray(reference_force, dtype=np.float64)
    start = int(round(settle_s / dt))
    force_rms = float(np.sqrt(np.mean(reference[start:] ** 2))) if reference.size > start else 0.0
    if force_rms < MIN_TUNING_FORCE_RMS:
        raise InputError(
            f"the load cell reads no force (RMS {force_rms:.2g} N): tuning needs a run with an "
            "external force on the load (a push or a sinusoid) recorded with the load cell"
        )
    if bandwidths_hz is None:
        candidates = np.geomspace(2.0, min(150.0, 0.4 / dt), 16)
    else:
        candidates = np.asarray(bandwidths_hz, dtype=np.float64)
    errors = np.empty(candidates.size)
    for k, bandwidth in enumerate(candidates):
        observer = make_observer("kalman", params, dt, force_bandwidth_hz=float(bandwidth))
        estimate = observer.run(motor_angle, spring_deformation, motor_torque)
        errors[k] = rms_error(estimate, reference, dt, settle_s)
    best = int(np.argmin(errors))
    return TuningCurve(candidates, errors, float(candidates[best]), float(errors[best]))


# -- records that are not the calibration's periodic multisine ---------------------------------
#
# A chirp, PRBS, a multisine of another period, an experiment with the drive moving: the
# frequency responses are windowed (Welch/H1) estimates, which the Hann window biases at the
# lightly damped spring mode (it smears a 1 Hz wide peak over 0.25 Hz bins), so the fit to
# them is only the start of a time-domain fit: the model, simulated with the recorded torque,
# least squares on both encoders.

#: Welch segment length of a non-periodic record, s (0.25 Hz bins); halves overlap.
WINDOW_SEGMENT_S = 4.0
#: Coherence a line of a windowed estimate must reach to count as excited.
MIN_BAND_COHERENCE = 0.8
#: Coherent lines each response needs in each band (:func:`excitation_bands`).
MIN_BAND_LINES = 3
#: Left out at the start of the time-domain fit: the simulation starts at rest, the stage may not.
TIME_FIT_SETTLE_S = 1.0
#: Residual RMS (in units of the encoders' noise) above which the time-domain fit restarts
#: from the nominal model.
RESTART_RESIDUAL_RMS = 3.0


def is_periodic(
    motor_torque: ArrayLike, dt: float, period_s: float, settle_s: float, tolerance: float = 1e-3
) -> bool:
    """Whether the torque after ``settle_s`` repeats every ``period_s`` (a whole number of samples).

    True if it holds at least one period and a half after ``settle_s`` and the
    RMS of u(t + period) - u(t) is within ``tolerance`` of the torque's RMS.
    """
    u = np.asarray(motor_torque, dtype=np.float64)
    per = int(round(period_s / dt))
    if per < 2 or abs(per * dt - period_s) > 1e-6 * period_s:
        return False
    start = int(round(settle_s / dt))
    tail = u[start:]
    if tail.size < per + per // 2:
        return False
    spread = float(np.sqrt(np.mean((tail - tail.mean()) ** 2)))
    if spread == 0.0:
        return False
    change = float(np.sqrt(np.mean((tail[per:] - tail[:-per]) ** 2)))
    return change <= tolerance * spread


def detect_period(motor_torque: ArrayLike, dt: float, settle_s: float = 1.0) -> float | None:
    """The period of a periodic torque (a multisine of any period), s; None if it has none.

    The first lag of at least 0.2 s at which the torque's autocorrelation (after
    ``settle_s``) reaches 0.999 of its value at 0, confirmed by
    :func:`is_periodic`, if the record holds at least :data:`MIN_SEGMENTS` such periods.
    """
    u = np.asarray(motor_torque, dtype=np.float64)[int(round(settle_s / dt)) :]
    if u.size < 16 or not np.any(u != u[0]):
        return None
    v = u - u.mean()
    spectrum = np.fft.rfft(v, 2 * v.size)
    correlation = np.fft.irfft(np.abs(spectrum) ** 2)[: v.size]
    overlap = v.size - np.arange(v.size)
    normalized = correlation / np.maximum(overlap, 1) / (correlation[0] / v.size)
    first = max(int(round(0.2 / dt)), 2)
    last = v.size // MIN_SEGMENTS
    candidates = np.flatnonzero(normalized[first : last + 1] >= 0.999)
    if candidates.size == 0:
        return None
    period = (first + int(candidates[0])) * dt
    return period if is_periodic(u, dt, period, 0.0) else None


def windowed_frequency_response(
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    dt: float,
    *,
    segment_s: float = WINDOW_SEGMENT_S,
    min_frequency_hz: float = 0.0,
    max_frequency_hz: float = math.inf,
) -> FrequencyResponse:
    """Welch (H1) estimates of both FRFs of any record: Hann segments, half overlapping.

    Each segment's linear trend is removed (the motor angle drifts with any
    torque offset).  Lines are the bins within the band whose torque power is
    at least 1e-4 of the band's strongest; the coherence is the usual
    magnitude-squared coherence (quantization of a non-periodic record does
    not repeat, so it shows there).

    Raises
    ------
    InputError
        Signals of different lengths, a record shorter than
        :data:`MIN_SEGMENTS` half-overlapping segments, or no torque.
    """
    from scipy import signal

    dt = check_interval(dt)
    u, theta, xs = (
        np.asarray(v, dtype=np.float64) for v in (motor_torque, motor_angle, spring_deformation)
    )
    if not (u.shape == theta.shape == xs.shape) or u.ndim != 1:
        raise InputError(
            "motor_torque, motor_angle and spring_deformation must be 1-D arrays of one length, "
            f"got shapes {u.shape}, {theta.shape}, {xs.shape}"
        )
    per_segment = int(round(segment_s / dt))
    segments = (u.size - per_segment) // (per_segment // 2) + 1 if u.size >= per_segment else 0
    if segments < MIN_SEGMENTS:
        needed = (MIN_SEGMENTS + 1) * segment_s / 2
        raise InputError(
            f"record too short: {u.size * dt:.1f} s; record at least {needed:g} s of a broadband "
            f"excitation ({MIN_SEGMENTS} half-overlapping windows of {segment_s:g} s)"
        )
    if not np.any(u != u[0]):
        raise InputError("the motor torque is constant: the bag holds no excitation")
    half = per_segment // 2

    def linear(segment: NDArray[Any]) -> NDArray[Any]:
        return np.asarray(signal.detrend(segment, type="linear"))

    def spectrum(
        first: NDArray[np.float64], second: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.complex128]]:
        f, p = signal.csd(
            first,
            second,
            fs=1.0 / dt,
            window="hann",
            nperseg=per_segment,
            noverlap=half,
            detrend=linear,
        )
        return np.asarray(f, dtype=np.float64), np.asarray(p, dtype=np.complex128)

    f, puu_c = spectrum(u, u)
    _, put = spectrum(u, theta)
    _, pux = spectrum(u, xs)
    _, ptt_c = spectrum(theta, theta)
    _, pxx_c = spectrum(xs, xs)
    f = np.asarray(f, dtype=np.float64)
    puu, ptt, pxx = (np.asarray(v).real for v in (puu_c, ptt_c, pxx_c))
    band = (f > 0.0) & (f >= min_frequency_hz) & (f <= max_frequency_hz)
    strongest = float(np.max(puu[band])) if np.any(band) else 0.0
    lines = band & (puu >= 1e-4 * strongest) & (strongest > 0.0)
    if not np.any(lines):
        raise InputError("no excited frequency lines in the band: the torque carries no excitation")
    with np.errstate(divide="ignore", invalid="ignore"):
        motor_coherence = np.abs(put[lines]) ** 2 / (puu[lines] * ptt[lines])
        spring_coherence = np.abs(pux[lines]) ** 2 / (puu[lines] * pxx[lines])
    return FrequencyResponse(
        frequencies_hz=f[lines],
        motor_angle_per_torque=np.asarray(put[lines] / puu[lines], dtype=np.complex128),
        spring_deformation_per_torque=np.asarray(pux[lines] / puu[lines], dtype=np.complex128),
        motor_angle_coherence=np.nan_to_num(motor_coherence, nan=0.0),
        spring_deformation_coherence=np.nan_to_num(spring_coherence, nan=0.0),
        segments=int(segments),
        dt=dt,
    )


def spring_mode_hz(params: ActuatorParams) -> float:
    """Natural frequency of the spring mode (the lightly damped pole pair of x_l / tau_m), Hz."""
    from .model import load_position_per_torque

    poles = load_position_per_torque(params).poles
    pair = [p for p in poles if p.imag > 0.0]
    if not pair:  # overdamped: the fastest real pole
        return float(np.max(np.abs(poles)) / (2.0 * math.pi))
    return float(abs(pair[0]) / (2.0 * math.pi))


def excitation_bands(
    params: ActuatorParams, dt: float, min_frequency_hz: float = 0.5
) -> list[tuple[str, float, float]]:
    """The bands a record must excite to identify the axis: below, at and above the spring mode.

    (name, low Hz, high Hz) with the spring mode of ``params`` (its
    frequency times 0.6 and 1.6 as the edges), up to 4 times the mode or
    40 Hz, whichever is higher, within 0.4 / dt.  Below the mode the total mass
    and damping show, at it the stiffness and the spring's damping, above it
    how the mass divides between motor and load.
    """
    mode = spring_mode_hz(params)
    top = min(max(4.0 * mode, 40.0), 0.4 / dt)
    return [
        ("below the spring mode", min_frequency_hz, 0.6 * mode),
        ("at the spring mode", 0.6 * mode, 1.6 * mode),
        ("above the spring mode", 1.6 * mode, top),
    ]


def check_excitation(response: FrequencyResponse, params: ActuatorParams) -> None:
    """Refuse a windowed estimate that lacks excitation, naming each band and response missing.

    Each response (motor angle, spring deformation) needs :data:`MIN_BAND_LINES`
    lines with coherence of at least :data:`MIN_BAND_COHERENCE` in each band of
    :func:`excitation_bands` (with ``params``, the starting model).

    Raises
    ------
    InputError
        "too little excitation: ..." with, per band, whether the torque excites
        it at all and which response is not coherent there (its best coherence).
    """
    f = response.frequencies_hz
    missing = []
    for name, low, high in excitation_bands(params, response.dt):
        inside = (f >= low) & (f < high)
        where = f"{low:.3g}-{high:.3g} Hz ({name})"
        count = int(np.count_nonzero(inside))
        if count < MIN_BAND_LINES:
            excited = (
                "nothing" if count == 0 else "only " + ", ".join(f"{v:g} Hz" for v in f[inside])
            )
            missing.append(f"the torque excites {excited} in {where}")
            continue
        weak = [
            f"the {label} (best coherence {float(np.max(coherence[inside])):.2f})"
            for label, coherence in (
                ("motor angle", response.motor_angle_coherence),
                ("spring deformation", response.spring_deformation_coherence),
            )
            if np.count_nonzero(coherence[inside] >= MIN_BAND_COHERENCE) < MIN_BAND_LINES
        ]
        if weak:
            verb = "does" if len(weak) == 1 else "do"
            missing.append(f"in {where} {' and '.join(weak)} {verb} not follow the torque")
    if missing:
        raise InputError(
            "too little excitation: "
            + "; ".join(missing)
            + ". Identification needs a torque that moves the drive across the band (the "
            "calibration excitation, a chirp, PRBS or multisine) at an amplitude well above "
            "the encoders' resolution"
        )


def simulate_encoders(
    params: ActuatorParams, motor_torque: ArrayLike, dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Motor angle and spring deformation of the axis at rest at sample 0 driven by the torque.

    The sampled model of :func:`sampled_response` (torque held over each
    sample, encoders at the stamps, no quantization), as the plant simulates
    it, run as two linear filters (fast: a 30 s record at 1 kHz in
    milliseconds).
    """
    values = np.array([getattr(params, name) for name in IDENTIFIED])
    u = np.asarray(motor_torque, dtype=np.float64)
    return _simulate_encoders(values, params.transmission_ratio, u, check_interval(dt))


def _simulate_encoders(
    values: NDArray[np.float64], nm: float, u: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    from scipy import signal

    ad, bd = _sampled_system(values, nm, dt)
    # modal form: one first-order recursion per eigenvalue, accurate to ~1e-12 of the signal
    # (a 4th-order transfer function in direct form loses ~1e-8 of it to its pole at z = 1,
    # as much as a finite-difference Jacobian's step changes the simulation)
    eigenvalues, vectors = np.linalg.eig(ad)
    if np.linalg.cond(vectors) < 1e8:
        inputs = np.linalg.solve(vectors, bd[:, 0])
        theta = np.zeros(u.size)
        xs = np.zeros(u.size)
        for k, pole in enumerate(eigenvalues):
            mode = signal.lfilter([0.0, inputs[k]], [1.0, -pole], u.astype(np.complex128))
            theta += (vectors[0, k] * mode).real
            xs += (vectors[1, k] * mode).real
        return theta, xs
    c = np.zeros((2, 4))  # (repeated poles: no modal form)
    c[0, 0] = c[1, 1] = 1.0
    numerators, denominator = signal.ss2tf(ad, bd, c, np.zeros((2, 1)))
    return (
        np.asarray(signal.lfilter(numerators[0], denominator, u), dtype=np.float64),
        np.asarray(signal.lfilter(numerators[1], denominator, u), dtype=np.float64),
    )


def _correlation_time(residual: NDArray[np.float64]) -> float:
    """Integrated autocorrelation time of a residual, in samples (1 for white noise).

    1 + 2 sum of its autocorrelation up to the first lag where it turns negative:
    the factor by which colored residuals hold fewer independent samples than samples.
    """
    r = residual - residual.mean()
    n = r.size
    spectrum = np.fft.rfft(r, 2 * n)
    correlation = np.fft.irfft(np.abs(spectrum) ** 2)[: min(n, 20_000)]
    if correlation[0] <= 0.0:
        return 1.0
    rho = correlation / correlation[0]
    negative = np.flatnonzero(rho <= 0.0)
    end = int(negative[0]) if negative.size else rho.size
    return float(max(1.0, 1.0 + 2.0 * np.sum(rho[1:end])))


def fit_time_domain(
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    dt: float,
    start: ActuatorParams,
    fixed: Mapping[str, float] | None = None,
    *,
    settle_s: float = TIME_FIT_SETTLE_S,
    lines: int = 0,
) -> Identification:
    """Refine :data:`IDENTIFIED` by least squares on the encoders of the simulated record.

    The model (``start``'s values as the first guess) is driven by the
    recorded torque from rest (:func:`simulate_encoders`); the residuals are
    the differences from the recorded motor angle (an offset and a constant
    drift removed: the record's zero and an unknown constant torque or start
    velocity) and spring deformation (its offset removed), after
    ``settle_s``, each divided by its signal's RMS.  Levenberg-Marquardt over
    the logarithms of the free parameters.  The uncertainty is the
    Jacobian's, scaled by the residual variance and by the residuals'
    correlation time (colored residuals hold fewer independent samples).

    Raises
    ------
    InputError
        Signals of different lengths, or a record no longer than ``settle_s``.
    """
    from scipy import optimize

    dt = check_interval(dt)
    u, theta, xs = (
        np.asarray(v, dtype=np.float64) for v in (motor_torque, motor_angle, spring_deformation)
    )
    if not (u.shape == theta.shape == xs.shape) or u.ndim != 1:
        raise InputError(
            "motor_torque, motor_angle and spring_deformation must be 1-D arrays of one length"
        )
    first = int(round(settle_s / dt))
    if u.size - first < 100:
        raise InputError(f"record too short for the time-domain fit: {u.size * dt:.1f} s")
    fixed = dict(fixed or {})
    free = [k for k, name in enumerate(IDENTIFIED) if name not in fixed]
    if not free:
        raise ParameterError("every identified parameter is fixed: nothing left to fit")
    nm = start.transmission_ratio
    guess = _nominal_vector(start)
    for name, value in fixed.items():
        guess[IDENTIFIED.index(name)] = positive_number(value, name)
    t = np.arange(u.size - first, dtype=np.float64)
    trend = np.stack([np.ones_like(t), t / t[-1]], axis=1)
    trend_q, _ = np.linalg.qr(trend)

    def detrend(values: NDArray[np.float64]) -> NDArray[np.float64]:
        return values - trend_q @ (trend_q.T @ values)

    measured_theta = detrend(theta[first:])
    measured_xs = xs[first:] - xs[first:].mean()
    # each encoder's residual in units of its noise, the quantization's (q / sqrt 12), or for
    # an encoder of unknown resolution 1e-4 of its signal; a first pass in units of the
    # signals' sizes brings the start close enough (the weighted cost is a narrow valley)
    noise = [
        quantum / math.sqrt(12.0) if quantum > 0.0 else 1e-4 * float(np.std(signal)) or 1.0
        for quantum, signal in (
            (start.motor_angle_quantum, measured_theta),
            (start.spring_deformation_quantum, measured_xs),
        )
    ]
    scales = [float(np.std(measured_theta)) or 1.0, float(np.std(measured_xs)) or 1.0]
    root_n = math.sqrt(measured_theta.size)

    def parts(log_free: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        values = guess.copy()
        values[free] = np.exp(log_free)
        sim_theta, sim_xs = _simulate_encoders(values, nm, u, dt)
        e_theta = (measured_theta - detrend(sim_theta[first:])) / scales[0]
        sim = sim_xs[first:]
        e_xs = (measured_xs - (sim - sim.mean())) / scales[1]
        return e_theta, e_xs

    def residuals(log_free: NDArray[np.float64]) -> NDArray[np.float64]:
        e_theta, e_xs = parts(log_free)
        return np.concatenate([e_theta, e_xs]) / root_n

    solution = optimize.least_squares(
        residuals, np.log(guess[free]), method="lm", x_scale=1.0, max_nfev=200
    )
    scales = noise
    solution = optimize.least_squares(residuals, solution.x, method="lm", max_nfev=400)
    values = guess.copy()
    values[free] = np.exp(solution.x)
    e_theta, e_xs = parts(solution.x)
    dof = max(2 * e_theta.size - len(free), 1)
    residual_variance = float(np.sum(e_theta**2) + np.sum(e_xs**2)) / dof
    inflation = max(_correlation_time(e_theta), _correlation_time(e_xs))
    jac = np.asarray(solution.jac, dtype=np.float64) * root_n
    return _identification(
        start,
        values,
        free,
        fixed,
        jac,
        residual_variance * inflation,
        residual_variance,
        int(lines),
        "time-domain fit",
    )


class RecordIdentification(NamedTuple):
    """What :func:`identify_record` found, and how.

    Attributes
    ----------
    response : FrequencyResponse
        The measured frequency responses (periodic or windowed estimates).
    result : Identification
        The identified parameters.
    period_s : float or None
        The excitation's period if the record was periodic, else None (windowed).
    settle_s : float
        Time from the start left out of the estimates and of the time-domain check, s.
    """

    response: FrequencyResponse
    result: Identification
    period_s: float | None
    settle_s: float


def identify_record(
    motor_torque: ArrayLike,
    motor_angle: ArrayLike,
    spring_deformation: ArrayLike,
    dt: float,
    nominal: ActuatorParams,
    fixed: Mapping[str, float] | None = None,
    *,
    period_s: float = 2.0,
    fade_in_s: float = 1.0,
) -> RecordIdentification:
    """Identify :data:`IDENTIFIED` from any record with enough excitation.

    - A torque periodic with ``period_s`` after ``fade_in_s`` and one period
      (the calibration excitation), or with a period found in it
      (:func:`detect_period`): the periodic estimates
      (:func:`estimate_frequency_response`, no leakage) and the fit to them.
    - Any other record (a chirp, PRBS, an experiment with the drive moving):
      windowed estimates (:func:`windowed_frequency_response`), checked for
      excitation in every band (:func:`check_excitation`), the fit to them as
      the start, then :func:`fit_time_domain` on the whole record.

    Raises
    ------
    InputError
        Too short a record, or too little excitation, saying what is missing.
    """
    u = np.asarray(motor_torque, dtype=np.float64)
    theta = np.asarray(motor_angle, dtype=np.float64)
    xs = np.asarray(spring_deformation, dtype=np.float64)
    period: float | None = None
    if is_periodic(u, dt, period_s, fade_in_s + period_s):
        period = period_s
    else:
        found = detect_period(u, dt, settle_s=fade_in_s)
        if found is not None:
            period = found
    if period is not None:
        settle = fade_in_s + period
        response = estimate_frequency_response(u, theta, xs, dt, segment_s=period, settle_s=settle)
        check_coherence(response)
        check_excitation(response, nominal)
        return RecordIdentification(
            response, fit_parameters(response, nominal, fixed), period, settle
        )
    response = windowed_frequency_response(u, theta, xs, dt)
    check_excitation(response, nominal)
    coherent = (response.motor_angle_coherence >= MIN_BAND_COHERENCE) & (
        response.spring_deformation_coherence >= MIN_BAND_COHERENCE
    )
    trusted = response._replace(
        **{
            field: getattr(response, field)[coherent]
            for field in (
                "frequencies_hz",
                "motor_angle_per_torque",
                "spring_deformation_per_torque",
                "motor_angle_coherence",
                "spring_deformation_coherence",
            )
        }
    )
    start = fit_parameters(trusted, nominal, fixed).params
    lines = int(coherent.sum())
    best = fit_time_domain(u, theta, xs, dt, start, fixed, lines=lines)
    if best.residual_rms > RESTART_RESIDUAL_RMS:  # a poor start: try the nominal model's
        restart = fit_time_domain(u, theta, xs, dt, nominal, fixed, lines=lines)
        if restart.residual_rms < best.residual_rms:
            best = restart
    return RecordIdentification(response, best, None, TIME_FIT_SETTLE_S)
