"""Zero-force (zero-impedance) control of one RFSEA axis.

Two controllers share one inner loop, a disturbance observer (DOB) with a PD
compensator on the spring force, the scheme of Oh & Kong (IEEE/ASME TMech 2016)
the thesis uses in Sec. 5.2.

The inner loop works in force at the screw, ``u = -Nm tau_m`` (N).  Eliminating
the load from eqs. (12)-(13) with theta_m = Nm (x_l - x_s) gives, exactly::

    (Ms + Jm Nm^2) x_s'' + (Bs + Bm Nm^2) x_s' + Ks x_s = u + (Jm Nm^2 s^2 + Bm Nm^2 s) x_l

so the spring force F_s = Ks x_s follows the nominal plant
Pn(s) = Ks / (Mr s^2 + Br s + Ks) (Mr = Ms + Jm Nm^2, Br = Bs + Bm Nm^2, about
405 kg and 3800 N s/m) driven by u and by a disturbance d: the motor's
reflected inertia and damping dragged along by the load.  That needs neither
Ml nor Bl.  The DOB estimates d with a Q-filter and cancels it::

    d^ = Q(s) (Pn(s)^-1 F_s - u_applied)
    u  = F_ref + kp (F_ref - F_s) - kd F_s' - d^

Q(s) = (4 tq s + 1) / (tq s + 1)^4 has 1 - Q ~ 6 tq^2 s^2 at low frequency,
so the cancellation leaves no apparent mass or damping behind (a plain
second-order Q would leave 2 Br / wq, ~30 kg at 40 Hz), and Q Pn^-1 is
strictly proper: the 1.4 N quantum of the spring encoder is not amplified by
Pn^-1's s^2 (with a third-order Q it reaches ~0.1 N m of torque at 40 Hz).  The DOB takes the
torque the drive applied, so saturation winds nothing up.

- ``mode="spring"`` (the thesis): F_ref = 0 on the measured Ks x_s.  A person
  then feels the load's own Ml, Bl (eq. 12 with x_s = 0).
- ``mode="estimate"``: the same inner loop with F_ref = -w r^, where
  r^ = gm (Ml x_l'' + Ms x_s'') + gb (Bl x_l' + Bs x_s') is the load force
  observer's estimate of d_l - Ks x_s (eqs. 24-26 without the Ks x_s term):
  the gap between the external force and the spring force that Sec. 5.2 of
  the thesis measures.  With the spring pushing by that much, eq. (12) leaves
  the hand (1 - gm) Ml and (1 - gb) Bl.  ``w`` (0..1) is the estimate's
  share: it falls to 0 within ``fallback_s`` when the estimate is not to be
  trusted (a refused reading, a spring-force jump no spring makes, a long gap,
  a reaction beyond ``reaction_limit_n``), leaving exactly the spring loop,
  and comes back over ``recover_s``.

Both loops carry a passivity observer and controller on the interaction port
(:mod:`rfsea_core.passivity`, Ryu & Hannaford): while the energy the hand has
put in goes negative beyond ``passivity_tolerance_j``, it adds a damping
alpha v_l to F_ref (up to ``passivity_max_damping``; 0 turns it off).  Its
energy and the energy it dissipated are in :attr:`ZeroForceController.status`.

Why not the Kalman estimate: it uses the motor torque, which reaches the load
through ~395 kg of reflected inertia; fed back, a 1 % torque-constant error or
a 30 % error in Ks made the loop unstable (``scripts/benchmark_zero_force.py``
history, issue 8 note).  The reaction estimate needs no torque and no Ks.
The felt mass is harder to take away than the damping: the spring can push
the load only as fast as the inner loop tracks, and a stiff grip with little
damping on the lighter load then goes unstable (see the benchmark).

Every step is one discrete state-space update of the inner loop (exact ZOH of
the continuous filters over the actual sample interval), the same matrices
:mod:`rfsea_core.interaction` analyses.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError, SampleRejected
from .model import zoh
from .observers import RESTART, LinearObserver, SampleClock, check_sample, load_force_observer
from .params import ActuatorParams
from .passivity import PassivityController, PassivitySettings
from .validation import check_interval, is_real, non_negative_number, positive_number

ControllerMode = Literal["spring", "estimate"]

#: The controllers :func:`make_controller` builds.
CONTROLLER_MODES: tuple[ControllerMode, ...] = ("spring", "estimate")

#: Order of the Q-filter's denominator (its relative degree is one less).
DOB_ORDER = 4

#: Inputs of the inner loop's state space, in order (N; applied force = -Nm tau applied).
INNER_INPUTS = ("spring_force", "applied_force", "force_reference")

Matrix = NDArray[np.float64]


@dataclass(frozen=True)
class ControllerSettings:
    """Gains, cut-offs and limits of a zero-force controller (units in the names' docs).

    Attributes
    ----------
    dob_cutoff_hz : float
        Q-filter cut-off of the disturbance observer, Hz.
    force_gain : float
        Proportional gain kp on the spring-force error (dimensionless: N per N).
    force_rate_gain : float
        Derivative gain kd on the spring-force rate, s.
    rate_cutoff_hz : float
        Cut-off of the filtered derivative of the measured spring force
        Hz.
    mass_compensation : float
        gm: the share of the load's inertia the spring takes over (``estimate``).
    damping_compensation : float
        gb: the share of the load's damping the spring takes over (``estimate``).
    reaction_cutoff_hz : float
        Q-filter cut-off of the reaction estimate, Hz.
    reaction_limit_n : float
        A reaction estimate beyond this is not trusted, N.
    fallback_s : float
        Time for the estimate's share to fall from 1 to 0 when it is not trusted, s.
    recover_s : float
        Time for the share to come back from 0 to 1, s.
    engage_s : float
        After a (re)start the output ramps from the applied torque to the
        controller's over this time (a bumpless start), s.
    torque_limit : float
        Largest torque magnitude returned, N m (default: the drive's
        min(torque_limit, current_limit * Kt) with Table 1's torque constant).
    reset_after_s : float
        A stamp gap longer than this restarts the controller, s.
    spring_step_limit_n : float
        A spring-force change larger than this per nominal interval is a
        corrupt reading: refused, N.
    passivity_max_damping : float
        Largest damping the passivity controller adds on the load, N s/m
        (0 turns it off; its observer still observes).
    passivity_memory_s : float
        Time over which the passivity observer's energy forgets, s.
    passivity_dissipate_s : float
        Time over which the passivity controller dissipates an energy deficit, s.
    passivity_cutoff_hz : float
        Cut-off of the passivity observer's filter of the load's motion, Hz.
    passivity_tolerance_j : float
        The passivity controller acts on an energy deficit beyond this only, J.
    """

    dob_cutoff_hz: float = 40.0
    force_gain: float = 10.0
    force_rate_gain: float = 0.02
    rate_cutoff_hz: float = 100.0
    mass_compensation: float = 0.0
    damping_compensation: float = 0.5
    reaction_cutoff_hz: float = 40.0
    reaction_limit_n: float = 200.0
    fallback_s: float = 0.02
    recover_s: float = 0.2
    engage_s: float = 0.05
    torque_limit: float = 0.068
    reset_after_s: float = 0.25
    spring_step_limit_n: float = 30.0
    passivity_max_damping: float = 500.0
    passivity_memory_s: float = 0.5
    passivity_dissipate_s: float = 0.02
    passivity_cutoff_hz: float = 30.0
    passivity_tolerance_j: float = 0.02

    def __post_init__(self) -> None:
        for f in fields(self):
            check = non_negative_number if f.name in _MAY_BE_ZERO else positive_number
            check(getattr(self, f.name), f.name)

    def as_dict(self) -> dict[str, float]:
        """The settings by name."""
        return asdict(self)


_MAY_BE_ZERO = frozenset(
    {
        "force_gain",
        "force_rate_gain",
        "mass_compensation",
        "damping_compensation",
        "engage_s",
        "passivity_max_damping",
        "passivity_tolerance_j",
    }
)

#: Per-mode defaults, chosen with ``scripts/benchmark_zero_force.py``: both loops must be
#: linearly stable with every grip of ``interaction.HAND_COUPLINGS`` (to 30 kN/m with 5 N s/m),
#: every plant error and 2-3 ms of delay.  The spring loop's stiff grips need more
#: derivative (kd 0.3 s) than before and a lighter kp (5: 8 ms of delay margin left with
#: the 2 kN/m hold and with the stiff grip, where kp 20 left 4 ms and saturated under lost
#: samples); the derivative is filtered at 30 Hz, so that the 1.4 N quantum of Ks x_s costs
#: no more torque chatter than the lighter PD did.  The estimate loop has the same PD (kp 10
#: and more are unstable with some plant errors and the stiff grip; its kp 40 of before left
#: 3 ms of margin and saturated under lost samples);
#: with the 30 kN/m, 5 N s/m grip it can take over no share of the load's inertia (0.05 is
#: unstable with the plant errors), only half of Bl.
MODE_DEFAULTS: dict[str, dict[str, float]] = {
    "spring": {
        "dob_cutoff_hz": 40.0,
        "force_gain": 5.0,
        "force_rate_gain": 0.3,
        "rate_cutoff_hz": 30.0,
    },
    "estimate": {
        "dob_cutoff_hz": 40.0,
        "force_gain": 5.0,
        "force_rate_gain": 0.3,
        "rate_cutoff_hz": 30.0,
        "mass_compensation": 0.0,
        "damping_compensation": 0.5,
    },
}

#: Setting docs for the node's ``--help`` and parameter descriptions.
SETTING_DOCS = {
    "dob_cutoff_hz": "disturbance-observer Q-filter cut-off, Hz",
    "force_gain": "proportional gain on the spring-force error, N/N",
    "force_rate_gain": "derivative gain on the spring-force rate, s",
    "rate_cutoff_hz": "spring mode: cut-off of the spring-force derivative, Hz",
    "mass_compensation": "estimate mode: share of the load's inertia the spring takes over",
    "damping_compensation": "estimate mode: share of the load's damping the spring takes over",
    "reaction_cutoff_hz": "estimate mode: Q-filter cut-off of the reaction estimate, Hz",
    "reaction_limit_n": "estimate mode: a reaction estimate beyond this is not trusted, N",
    "fallback_s": "estimate mode: time to hand over to the spring loop, s",
    "recover_s": "estimate mode: time to hand back to the estimate loop, s",
    "engage_s": "bumpless start: ramp from the applied torque over this time, s",
    "torque_limit": "largest torque returned, N m",
    "reset_after_s": "a sample gap longer than this restarts the controller, s",
    "spring_step_limit_n": "a spring-force jump larger than this per 1 ms is a corrupt reading, N",
    "passivity_max_damping": "largest damping the passivity controller adds, N s/m (0: off)",
    "passivity_memory_s": "time over which the passivity observer's energy forgets, s",
    "passivity_dissipate_s": "time over which an energy deficit is dissipated, s",
    "passivity_cutoff_hz": "cut-off of the passivity observer's motion filter, Hz",
    "passivity_tolerance_j": "the passivity controller acts on a deficit beyond this only, J",
}


def controller_settings(mode: str, **overrides: Any) -> ControllerSettings:
    """The default settings of ``mode`` with ``overrides`` (refused by name if unknown)."""
    check_mode(mode)
    known = {f.name for f in fields(ControllerSettings)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ParameterError(
            f"unknown controller setting(s) {', '.join(unknown)}; known: {', '.join(sorted(known))}"
        )
    return replace(ControllerSettings(), **{**MODE_DEFAULTS[mode], **overrides})


def check_mode(mode: str) -> ControllerMode:
    """``mode`` if it is one of :data:`CONTROLLER_MODES`, else a :class:`ParameterError`."""
    if mode not in CONTROLLER_MODES:
        raise ParameterError(
            f"parameter 'mode' must be one of {', '.join(CONTROLLER_MODES)}, got {mode!r}"
        )
    return mode


class InnerLoop(NamedTuple):
    """The continuous inner loop: x' = A x + B w, u = C x + D w, w = :data:`INNER_INPUTS`."""

    A: Matrix
    B: Matrix
    C: Matrix
    D: Matrix


def inner_loop(params: ActuatorParams, settings: ControllerSettings) -> InnerLoop:
    """DOB + PD of the module docstring as one continuous state space.

    The states are the Q-filter's (observable canonical form, both DOB
    channels over its one denominator), then the filtered derivative of the
    measured spring force.
    """
    p, s = params, settings
    n = p.transmission_ratio
    mr = p.spring_mass + p.motor_inertia * n**2
    br = p.spring_damping + p.motor_damping * n**2
    ks = p.spring_stiffness
    tq = 1.0 / (2.0 * math.pi * s.dob_cutoff_hz)
    order = DOB_ORDER
    # monic (s + 1/tq)^order, and Q's numerator (order tq s + 1) / tq^order over it
    den = np.poly(np.full(order, -1.0 / tq))
    q_num = np.array([order / tq ** (order - 1), 1.0 / tq**order])
    qp_num = np.convolve(q_num, np.array([mr, br, ks]) / ks)

    def observable_column(num: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        """B column and D of num/den in observable canonical form."""
        padded = np.concatenate([np.zeros(order + 1 - num.size), num])
        direct = float(padded[0])
        return (padded - direct * den)[1:], direct

    b_force, d_force = observable_column(qp_num)
    b_applied, d_applied = observable_column(q_num)
    td = 1.0 / (2.0 * math.pi * s.rate_cutoff_hz)
    a = np.zeros((order + 1, order + 1))
    a[:order, 0] = -den[1:]
    a[: order - 1, 1:order] = np.eye(order - 1)
    a[order, order] = -1.0 / td  # f' = (F_s - f) / td, the rate is (F_s - f) / td
    b = np.zeros((order + 1, len(INNER_INPUTS)))
    b[:order, 0] = b_force
    b[:order, 1] = -b_applied
    b[order, 0] = 1.0 / td
    c = np.zeros((1, order + 1))
    c[0, 0] = -1.0  # u = -d^ + ...
    c[0, order] = s.force_rate_gain / td
    d = np.zeros((1, len(INNER_INPUTS)))
    d[0, 0] = -d_force - s.force_gain - s.force_rate_gain / td
    d[0, 1] = d_applied
    d[0, 2] = 1.0 + s.force_gain
    return InnerLoop(a, b, c, d)


class ControllerStatus(NamedTuple):
    """What a controller did with its last sample (see :attr:`ZeroForceController.status`)."""

    mode: str
    estimate_share: float  # weight of the estimate loop, 0..1 (0 in spring mode)
    trusted: bool  # the estimate was sound at the last sample (spring mode: True)
    reaction: float  # the weighted load-reaction estimate r^, N (NaN in spring mode)
    reference: float  # the spring-force reference of the last sample, N
    fallbacks: int  # times the estimate loop handed over to the spring loop
    rejected: int  # samples not used (non-finite, absurd, stamps not increasing, gated)
    saturated: int  # samples whose torque was clipped at the limit
    restarts: int  # (re)starts: the first sample, long gaps
    passivity_energy: float  # the energy the hand has put in, as the passivity observer sees it, J
    passivity_dissipated: float  # energy the passivity controller's damping dissipated so far, J
    passivity_damping: float  # the damping it adds at the last sample, N s/m (0: inactive)


class ZeroForceController:
    """A zero-force controller of one axis (build with :func:`make_controller`).

    ``update(theta_m, x_s)`` returns the torque to apply from this sample
    until the next, N m, always finite and within ``settings.torque_limit``.
    The controller assumes its previous torque was applied; ``tau_applied``
    says otherwise (a driver's limits, another torque source while this
    controller only listens).
    """

    def __init__(
        self, params: ActuatorParams, dt: float, mode: ControllerMode, settings: ControllerSettings
    ) -> None:
        check_interval(dt)
        self.params = params
        self.dt = float(dt)
        self.mode = check_mode(mode)
        self.settings = settings
        self.observer: LinearObserver | None = None
        if mode == "estimate":
            self.observer = reaction_observer(params, settings, dt)
        self.loop = inner_loop(params, settings)
        self.passivity = PassivityController(params, passivity_settings(params, settings))
        self._nominal_ns = int(round(self.dt * 1e9))
        self._clock = SampleClock(self._nominal_ns, int(round(settings.reset_after_s * 1e9)))
        self._discrete: dict[int, tuple[Matrix, Matrix]] = {}
        self._equilibrium = -np.linalg.solve(self.loop.A, self.loop.B)
        self.fallbacks = self.rejected = self.saturated = self.restarts = 0
        self.reset()

    def reset(self) -> None:
        """Forget all samples; the next one (re)starts the controller with a bumpless ramp."""
        self._x: Matrix | None = None
        self._clock.last_ns = None
        self._last_spring_force: float | None = None
        self._reference_n = 0.0
        self._output = 0.0
        self._ramp = 0.0
        self._share = 0.0
        self._trusted = self.mode == "spring"
        if self.observer is not None:
            self.observer.reset()
        self.passivity.reset()

    def engage(self) -> None:
        """Ramp the output in from the applied torque again (a controller that was listening)."""
        self._ramp = 0.0

    @property
    def output(self) -> float:
        """The last torque returned, N m."""
        return self._output

    @property
    def status(self) -> ControllerStatus:
        """The controller's figures now (:class:`ControllerStatus`)."""
        obs = self.observer
        return ControllerStatus(
            self.mode,
            self._share,
            self._trusted,
            math.nan if obs is None else obs.estimate,
            self._reference_n,
            self.fallbacks,
            self.rejected,
            self.saturated,
            self.restarts,
            self.passivity.last.energy,
            self.passivity.state.dissipated,
            self.passivity.last.damping,
        )

    def discrete(self, interval_ns: int) -> tuple[Matrix, Matrix]:
        """(Ad, Bd) of the inner loop over ``interval_ns`` (ZOH), cached on a 10 us grid."""
        key = max(1, int(round(interval_ns / 10_000)))
        cached = self._discrete.get(key)
        if cached is None:
            cached = zoh(self.loop.A, self.loop.B, key * 1e-5)
            if len(self._discrete) < 4096:
                self._discrete[key] = cached
        return cached

    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        stamp_ns: int | None = None,
        tau_applied: float | None = None,
    ) -> float:
        """Use one sample [rad, m]; return the torque to apply until the next one, N m.

        ``tau_applied`` is the torque applied since the previous sample
        (default: this controller's previous output).  A sample that cannot
        be used (non-finite, absurd, a stamp not after the previous one)
        holds the previous output and counts in ``status.rejected``.
        """
        applied = self._output if tau_applied is None else tau_applied
        if not (is_real(applied) and math.isfinite(applied)):
            applied = self._output
        try:
            check_sample(motor_angle, spring_deformation, applied)
        except SampleRejected:
            self.rejected += 1
            return self._output
        try:
            interval_ns = self._clock.advance(stamp_ns)
        except SampleRejected:  # a stamp not after the previous one
            self.rejected += 1
            return self._output
        restarted = interval_ns == RESTART
        if restarted:  # a long gap, or the clock went back: start again from this sample
            self._x = None
            self._share = 0.0
            interval_ns = self._nominal_ns
            self.passivity.reset()
        spring_force = self.params.spring_stiffness * spring_deformation
        last = self._last_spring_force
        limit_n = self.settings.spring_step_limit_n * max(1.0, interval_ns / self._nominal_ns)
        if self._x is not None and last is not None and abs(spring_force - last) > limit_n:
            # no spring moves that fast: a corrupt reading (the next sane one is used)
            self.rejected += 1
            if self._trusted and self.observer is not None:
                self.fallbacks += 1
            self._trusted = self.mode == "spring"
            self._share = 0.0
            return self._output
        self._last_spring_force = spring_force
        self._clock.accept(stamp_ns, interval_ns)
        reference = self._reference(
            motor_angle, spring_deformation, stamp_ns, applied, interval_ns, restarted
        )
        # the passivity controller's damping on the load (0 while the port is passive)
        reference += self.passivity.update(motor_angle, spring_deformation, interval_ns * 1e-9)
        self._reference_n = reference
        w = np.array([spring_force, -self.params.transmission_ratio * applied, reference])
        if self._x is None:
            self.restarts += 1
            self._x = self._equilibrium @ w
            self._ramp = 0.0
        u = float(self.loop.C[0] @ self._x + self.loop.D[0] @ w)
        ad, bd = self.discrete(interval_ns)
        self._x = ad @ self._x + bd @ w
        torque = -u / self.params.transmission_ratio
        if self._ramp < 1.0:
            torque = applied + self._ramp * (torque - applied)
            engage = self.settings.engage_s
            self._ramp = (
                1.0 if engage == 0.0 else min(1.0, self._ramp + interval_ns * 1e-9 / engage)
            )
        if not math.isfinite(torque):  # cannot happen with finite inputs; never pass it on
            self._x = None
            torque = applied
        limit = self.settings.torque_limit
        if abs(torque) > limit:
            self.saturated += 1
            torque = math.copysign(limit, torque)
        self._output = torque
        return torque

    def _reference(
        self,
        motor_angle: float,
        spring_deformation: float,
        stamp_ns: int | None,
        applied: float,
        interval_ns: int,
        restarted: bool,
    ) -> float:
        """The spring-force reference at this sample: 0, or minus the weighted reaction."""
        obs = self.observer
        if obs is None:
            return 0.0
        try:
            reaction = obs.update(motor_angle, spring_deformation, applied, stamp_ns)
            usable = not restarted
        except SampleRejected:
            reaction, usable = math.nan, False
        trusted = usable and abs(reaction) <= self.settings.reaction_limit_n  # NaN: False
        if self._trusted and not trusted:
            self.fallbacks += 1
        self._trusted = trusted
        step = interval_ns * 1e-9
        if trusted:
            self._share = min(1.0, self._share + step / self.settings.recover_s)
        else:
            self._share = max(0.0, self._share - step / self.settings.fallback_s)
        if self._share == 0.0 or not math.isfinite(reaction):
            return 0.0
        return -self._share * reaction


def passivity_settings(params: ActuatorParams, settings: ControllerSettings) -> PassivitySettings:
    """The passivity observer's and controller's settings of a zero-force controller.

    The force it may add is the torque limit's at the screw, Nm ``torque_limit``.
    """
    return PassivitySettings(
        cutoff_hz=settings.passivity_cutoff_hz,
        memory_s=settings.passivity_memory_s,
        dissipate_s=settings.passivity_dissipate_s,
        max_damping=settings.passivity_max_damping,
        tolerance_j=settings.passivity_tolerance_j,
        max_force_n=params.transmission_ratio * settings.torque_limit,
    )


def reaction_observer(
    params: ActuatorParams, settings: ControllerSettings, dt: float
) -> LinearObserver:
    """The weighted load reaction the estimate loop feeds forward (the module docstring).

    The load force observer of eqs. (24)-(26) without its Ks x_s term, its
    inertial terms scaled by ``mass_compensation`` and its damping terms by
    ``damping_compensation``: Q(s) [gm (Ml x_l'' + Ms x_s'') + gb (Bl x_l' + Bs x_s')].
    """
    tiny = 1e-12  # ActuatorParams wants positive masses; 1e-12 of them is nothing
    gm = max(settings.mass_compensation, tiny)
    gb = max(settings.damping_compensation, tiny)
    weighted = replace(
        params,
        load_mass=gm * params.load_mass,
        spring_mass=gm * params.spring_mass,
        load_damping=gb * params.load_damping,
        spring_damping=gb * params.spring_damping,
    )
    return load_force_observer(
        weighted,
        dt,
        cutoff_hz=settings.reaction_cutoff_hz,
        spring_force=False,
        reset_after_s=settings.reset_after_s,
    )


def make_controller(
    mode: str, params: ActuatorParams, dt: float = 1e-3, **settings: Any
) -> ZeroForceController:
    """A zero-force controller: ``"spring"`` (the thesis's DOB + PD on Ks x_s) or ``"estimate"``.

    ``settings`` override :class:`ControllerSettings` by name (the mode's
    defaults in :data:`MODE_DEFAULTS`).
    """
    checked = check_mode(mode)
    return ZeroForceController(params, dt, checked, controller_settings(checked, **settings))
