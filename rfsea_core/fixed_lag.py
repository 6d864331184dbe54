"""Fixed-lag smoother of the external force: the RTS smoother's accuracy with bounded memory.

The RTS smoother (:class:`rfsea_core.kalman.RtsSmoother`) needs the whole
record.  A fixed-lag smoother estimates the force at sample ``k - L`` from
the readings up to sample ``k``: it runs live, ``L`` samples behind, and
keeps ``L`` samples of state whatever the length of the stream.

Method: the Kalman filter of the state augmented with the ``L`` most recent
forces (Moore's fixed-lag smoother).  Only the force of each pending sample
j is kept, with its covariance row against the filter's current state,
``g_j = cov(d_j, x_k | y_1..k)`` (scaled units).  At each accepted sample
of the forward filter, over its transition ``A`` and with its prior
``P-`` and innovation ``nu = y - C x_pred`` (S = C P- C' + R)::

    d_j <- d_j + g_j A' C' S^-1 nu                       (the lagged gain)
    g_j <- g_j A' (I - K C)',  K = P- C' S^-1             (the cross-covariance moves on)

and the new sample enters with its posterior force and the force row of its
posterior covariance.  With ``L`` at least the record's length this is the
RTS smoother (same model, same covariances), with ``L = 0`` the causal
filter.  Per sample it costs one (L, n) x (n, n + 2) product, whether the
filter is settled or not (the (n, n + 2) factor is cached per interval while
the filter is settled).

What the forward filter did is used as it did it: the same
:class:`~rfsea_core.kalman.KalmanObserver` runs with its recorder on
(lost samples, jitter, outliers and restarts are its decisions), and the
smoother takes its recorded prediction, prior and posterior for each
accepted sample (the steady ones where it was settled), as the RTS smoother
does.  A restart ends a segment: the pending samples are emitted with what
their segment saw, as the RTS smoother smooths segments apart.  The lag
counts accepted samples: across lost samples it spans more time.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError, SampleRejected
from .kalman import FORCE, KalmanObserver, Matrix, Step
from .observers import ObserverRecord
from .validation import is_real, validated_columns


class SmoothedEstimate(NamedTuple):
    """One smoothed force estimate, N, of an earlier sample.

    ``sample`` counts the samples given since the last reset (from 0),
    ``stamp_ns`` is that sample's stamp (None without stamps).
    """

    sample: int
    stamp_ns: int | None
    force: float


def lag_samples(lag_s: Any, dt: float) -> int:
    """The lag ``lag_s`` (s, >= 0) in samples of ``dt`` seconds, rounded; ParameterError if bad."""
    if not (is_real(lag_s) and math.isfinite(lag_s) and lag_s >= 0.0):
        raise ParameterError(
            f"parameter 'lag_s' must be a finite number of seconds >= 0, got {lag_s!r}"
        )
    return int(round(lag_s / dt))


class FixedLagSmoother:
    """Fixed-lag smoother over a :class:`~rfsea_core.kalman.KalmanObserver` (see module docstring).

    Parameters
    ----------
    forward : KalmanObserver
        The causal filter; the smoother owns it (its recorder) from now on.
        ``forward.estimate`` stays the causal estimate of the last sample.
    lag : int
        L, the number of accepted samples the smoothed estimate is behind.

    :meth:`update` takes one sample and returns the smoothed estimates it
    completes (one once L samples are pending, all pending ones at a restart);
    :meth:`flush` ends the stream.  :meth:`run_detailed` is the same over
    arrays, so chunked streaming equals a batch run.
    """

    force_std = None

    def __init__(self, forward: KalmanObserver, lag: int) -> None:
        if isinstance(lag, bool) or not isinstance(lag, int) or lag < 0:
            raise ParameterError(f"parameter 'lag' must be an integer >= 0 samples, got {lag!r}")
        self.forward = forward
        self.lag = lag
        self.dt = forward.dt
        self.name = "fixed_lag"
        n = forward.design.n_states
        self._n = n
        self._steps: list[Step] = []
        forward.recorder = self._steps
        self._r = forward.design.continuous_scaled().R
        self._steady_force_row = forward.steady.posterior[FORCE].copy()
        self._settled_factors: dict[int, Matrix] = {}
        # pending samples, a ring: force, covariance row against the current state, tag
        self._forces = np.zeros(max(lag, 1))
        self._rows = np.zeros((max(lag, 1), n))
        self._samples = [0] * max(lag, 1)
        self._stamps: list[int | None] = [None] * max(lag, 1)
        self.reset()

    def reset(self) -> None:
        """Forget all samples (the forward filter too)."""
        self.forward.reset()
        self._steps.clear()
        self._oldest = 0
        self._pending = 0
        self._rows[:] = 0.0
        self._sample = 0

    @property
    def pending(self) -> int:
        """Accepted samples waiting for their smoothed estimate (at most ``lag``)."""
        return self._pending

    # -- streaming ------------------------------------------------------------------
    def update(
        self,
        motor_angle: float,
        spring_deformation: float,
        motor_torque: float,
        stamp_ns: int | None = None,
    ) -> list[SmoothedEstimate]:
        """Use one sample; the smoothed estimates it completes, oldest first.

        Raises :class:`SampleRejected` when the forward filter rejects the
        sample (nothing pending changes; the sample still counts in ``sample``).
        """
        sample = self._sample
        self._sample += 1
        steps = self._steps
        steps.clear()
        self.forward.update(motor_angle, spring_deformation, motor_torque, stamp_ns)
        (interval_ns, predicted, prior, posterior_x, posterior) = steps[-1]
        steps.clear()
        out: list[SmoothedEstimate] = []
        if interval_ns is None:  # a (re)start: the segment before is done
            out.extend(self.flush())
        elif self._pending:
            assert predicted is not None
            factor = self._factor(interval_ns, prior)
            combined = self._rows.dot(factor)
            forward = self.forward
            innovation = np.array(
                [
                    motor_angle * forward.design.scales[0] - predicted[0],
                    spring_deformation * forward.design.scales[1] - predicted[1],
                ]
            )
            self._forces += combined[:, :2].dot(innovation)
            self._rows[:] = combined[:, 2:]
        row = self._steady_force_row if posterior is None else posterior[FORCE]
        force = posterior_x[FORCE]
        if self.lag == 0:
            out.append(SmoothedEstimate(sample, stamp_ns, force))
            return out
        if self._pending == self.lag:
            slot = self._oldest
            out.append(
                SmoothedEstimate(self._samples[slot], self._stamps[slot], float(self._forces[slot]))
            )
            self._oldest = (slot + 1) % self.lag
        else:
            slot = (self._oldest + self._pending) % self.lag
            self._pending += 1
        self._forces[slot] = force
        self._rows[slot] = row
        self._samples[slot] = sample
        self._stamps[slot] = stamp_ns
        return out

    def update_many(
        self, columns: NDArray[np.float64], stamps_ns: NDArray[np.int64] | None = None
    ) -> tuple[NDArray[np.bool_], list[SmoothedEstimate]]:
        """:meth:`update` over validated ``(n, 3)`` columns (angle, deformation, torque).

        Returns the accepted mask and the smoothed estimates the samples
        completed, oldest first (a stream fed chunk by chunk, then
        :meth:`flush`, gives what one batch run gives).
        """
        size = columns.shape[0]
        accepted = np.ones(size, dtype=bool)
        completed: list[SmoothedEstimate] = []
        stamp_list = [None] * size if stamps_ns is None else stamps_ns.tolist()
        for k, ((angle, deformation, torque), stamp) in enumerate(
            zip(columns.tolist(), stamp_list)
        ):
            try:
                completed.extend(self.update(angle, deformation, torque, stamp))
            except SampleRejected:
                accepted[k] = False
        return accepted, completed

    def flush(self) -> list[SmoothedEstimate]:
        """The pending samples' estimates with what has been seen (end of stream), oldest first."""
        out = []
        for i in range(self._pending):
            slot = (self._oldest + i) % self.lag
            out.append(
                SmoothedEstimate(self._samples[slot], self._stamps[slot], float(self._forces[slot]))
            )
        self._oldest = self._pending = 0
        self._rows[:] = 0.0
        return out

    def _factor(self, interval_ns: int, prior: Matrix | None) -> Matrix:
        """[A' C' S^-1 | A' (I - K C)'] of one step, (n, n + 2); cached while settled."""
        forward = self.forward
        key, fraction = forward.grid.position(interval_ns)
        nearest = key + 1 if fraction >= 0.5 else key  # the grid point the forward pass used
        if prior is None:
            cached = self._settled_factors.get(nearest)
            if cached is not None:
                return cached
        model = forward.interval_model(nearest)
        a = model.transition.A
        p = model.steady_prior if prior is None else prior
        s_inverse = np.linalg.inv(p[:2, :2] + self._r)
        lagged_gain = a.T[:, :2].dot(s_inverse)
        factor = np.hstack([lagged_gain, a.T - lagged_gain.dot(p[:2, :])])
        if prior is None:
            self._settled_factors[nearest] = factor
        return factor

    # -- batch ----------------------------------------------------------------------
    def run(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """Smoothed external force over whole arrays, N, one value per sample; starts afresh."""
        return self.run_detailed(motor_angle, spring_deformation, motor_torque, stamps_ns).force

    def run_detailed(
        self,
        motor_angle: ArrayLike,
        spring_deformation: ArrayLike,
        motor_torque: ArrayLike,
        stamps_ns: ArrayLike | None = None,
    ) -> ObserverRecord:
        """As :meth:`run`, with the rejected samples (std NaN: not computed).

        The same :meth:`update` over every sample, then :meth:`flush`; a rejected
        sample repeats the previous smoothed value (NaN before the first), as in
        :class:`~rfsea_core.kalman.RtsSmoother`.
        """
        columns, stamps = validated_columns(
            motor_angle, spring_deformation, motor_torque, stamps_ns
        )
        self.reset()
        size = columns.shape[0]
        force = np.full(size, np.nan)
        accepted, smoothed = self.update_many(columns, stamps)
        for estimate in smoothed + self.flush():
            force[estimate.sample] = estimate.force
        last = np.maximum.accumulate(np.where(accepted, np.arange(size), -1))
        force = np.where(last >= 0, force[last.clip(min=0)], np.nan)
        return ObserverRecord(force, np.full(size, np.nan), accepted)
