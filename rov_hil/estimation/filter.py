"""The estimator the control loop calls once per tick: asynchronous multi-rate fusion.

Samples arrive in batches, each carrying the time it was sampled (``t_sample``), late by their
sensor's latency. The filter therefore runs on a *fusion horizon* a fixed ``fusion_delay_s`` behind
the step time (the delayed-horizon scheme of PX4's EKF2): every aiding sample with
t_sample ≤ t − delay is fused in time order at its own time stamp, the IMU samples in between drive
the prediction, and the output is then predicted from the horizon to the step time with the IMU
samples that are already in. A sample older than the horizon it would have to join is counted late
and dropped.

Prediction input over an interval [a, b] is the mean of the IMU signal, taken as piecewise linear
between its samples (held before the first and after the last), so intervals need not line up with
IMU samples. The covariance is predicted at each update and at least every
``covariance_interval_s``; the mean follows with one midpoint step per interval.

Where numba imports, the IMU buffer lives in arrays (:class:`ImuArrayBuffer`) and its means and the
output at the step time run compiled (:mod:`rov_hil.estimation.filter_kernels`, the same formulas
in the same order); :class:`ImuBuffer` and :meth:`KalmanEstimator._output` are their oracle and
their fallback.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from typing import Any, cast
from dataclasses import replace

import numpy as np

from rov_hil.arm import ArmGeometry
from rov_hil.contract.messages import ArmJoints, DepthSample, Estimate, ImuSample, SimTruth
from rov_hil.errors import ConfigError, SingularityError
from rov_hil.estimation import chi_square
from rov_hil.estimation.health import HEALTH_BAD, SENSOR_FLAGS, HealthMonitor, SensorHealth, Timeouts
from rov_hil.estimation.measurements import ArmPoseModel, DepthModel, pose_residual
from rov_hil.estimation.process import N_STATE, ProcessNoise, state_derivative
from rov_hil.estimation.specs import SensorSpecs
from rov_hil.estimation.state import UNKNOWN_SIGMA, EstimateState
from rov_hil.estimation.tuning import EstimatorTuning
from rov_hil.jit import kernels
from rov_hil.kinematics import wrap

_ZERO6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _load_kernels():
    """The compiled IMU means and output (:mod:`rov_hil.estimation.filter_kernels`), imported when built (numba)."""
    from rov_hil.estimation import filter_kernels  # noqa: PLC0415

    return filter_kernels


# six-component tuple arithmetic, unrolled (this runs several times per filter step)
def _lerp(a: tuple, b: tuple, w: float) -> tuple:
    return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]),
            a[3] + w * (b[3] - a[3]), a[4] + w * (b[4] - a[4]), a[5] + w * (b[5] - a[5]))


def _trapezoid(i: tuple, a: tuple, b: tuple, h: float) -> tuple:
    """i + h (a + b), the running integral over one piece of width 2h."""
    return (i[0] + h * (a[0] + b[0]), i[1] + h * (a[1] + b[1]), i[2] + h * (a[2] + b[2]),
            i[3] + h * (a[3] + b[3]), i[4] + h * (a[4] + b[4]), i[5] + h * (a[5] + b[5]))


def _scale(a: tuple, k: float) -> tuple:
    return (a[0] * k, a[1] * k, a[2] * k, a[3] * k, a[4] * k, a[5] * k)


def _running_integral(ts: list[float], vs: list[tuple]) -> list[tuple]:
    """I_k = ∫ u dt from ts[0] to ts[k] of the piecewise-linear signal (trapezoids: exact for it)."""
    integral = [_ZERO6] if ts else []
    for k in range(1, len(ts)):
        integral.append(_trapezoid(integral[-1], vs[k - 1], vs[k], 0.5 * (ts[k] - ts[k - 1])))
    return integral


class ImuBuffer:
    """Time-ordered IMU samples with the mean of the piecewise-linear signal over any interval.

    A running integral I_k = ∫ u dt up to each sample (trapezoids, exact for the piecewise-linear
    signal) makes every mean an O(log n) difference: mean(a, b) = (I(b) − I(a)) / (b − a).
    """

    def __init__(self):
        self.t: list[float] = []
        self.v: list[tuple] = []  # (gx, gy, gz, ax, ay, az)
        self.integral: list[tuple] = []  # I_k, relative to the first kept sample

    def add(self, t: float, value: tuple) -> None:
        if not self.t or t > self.t[-1]:
            if self.t:
                self.integral.append(_trapezoid(self.integral[-1], self.v[-1], value, 0.5 * (t - self.t[-1])))
            else:
                self.integral.append(_ZERO6)
            self.t.append(t)
            self.v.append(value)
            return
        i = bisect.bisect_left(self.t, t)
        if i < len(self.t) and self.t[i] == t:
            return  # duplicate time stamp: keep the first
        self.t.insert(i, t)
        self.v.insert(i, value)
        self._rebuild()

    def _rebuild(self) -> None:
        self.integral = _running_integral(self.t, self.v)

    #: samples kept before pruning is worth its cost
    KEEP = 64

    def prune(self, t: float) -> None:
        """Forget samples before t, keeping the last one before t (it bounds the interpolation).

        Runs only once the buffer holds more than :attr:`KEEP` samples, so its cost is spread thin.
        """
        if len(self.t) <= self.KEEP:
            return
        i = bisect.bisect_right(self.t, t) - 1
        if i > 0:
            del self.t[:i]
            del self.v[:i]
            b = self.integral[i]
            self.integral = [(r[0] - b[0], r[1] - b[1], r[2] - b[2], r[3] - b[3], r[4] - b[4], r[5] - b[5])
                             for r in self.integral[i:]]

    def at(self, t: float) -> tuple:
        """The signal at t (linear between samples, held outside them)."""
        ts = self.t
        if not ts:
            return _ZERO6
        i = bisect.bisect_right(ts, t)
        if i == 0:
            return self.v[0]
        if i == len(ts):
            return self.v[-1]
        return _lerp(self.v[i - 1], self.v[i], (t - ts[i - 1]) / (ts[i] - ts[i - 1]))

    def _integral_at(self, t: float) -> tuple:
        ts, vs = self.t, self.v
        i = bisect.bisect_right(ts, t) - 1
        if i < 0:  # before the first sample: held value
            return _scale(vs[0], t - ts[0])
        vi = vs[i]
        # the signal at t, as :meth:`at` gives it (this index found once for both)
        u = _lerp(vi, vs[i + 1], (t - ts[i]) / (ts[i + 1] - ts[i])) if i + 1 < len(ts) else vi
        return _trapezoid(self.integral[i], vi, u, 0.5 * (t - ts[i]))

    def mean(self, a: float, b: float) -> tuple:
        """(1/(b−a)) ∫ u dt over [a, b] (class docstring); the value at a for an empty interval."""
        if b <= a or not self.t:
            return self.at(a)
        x, y = self._integral_at(a), self._integral_at(b)
        k = 1.0 / (b - a)
        return ((y[0] - x[0]) * k, (y[1] - x[1]) * k, (y[2] - x[2]) * k,
                (y[3] - x[3]) * k, (y[4] - x[4]) * k, (y[5] - x[5]) * k)

    @property
    def latest(self) -> tuple | None:
        return self.v[-1] if self.v else None

    @property
    def newest(self) -> float:
        """[s] time of the newest sample (−inf while empty)."""
        return self.t[-1] if self.t else -math.inf

    def clear(self) -> None:
        self.t.clear()
        self.v.clear()
        self.integral = []


class ImuArrayBuffer:
    """:class:`ImuBuffer` on preallocated arrays, read by the compiled kernels: the same numbers.

    Rows 0..n−1 of ``T``, ``V`` and ``I`` hold the times, the samples and the running integrals, so
    :func:`~rov_hil.estimation.filter_kernels.imu_mean` and ``estimate_output`` take them as they
    are. An in-order sample appends a row whose integral is :class:`ImuBuffer`'s (the trapezoid on
    the Python floats of the row before); a sample out of order (rare) goes through the readable
    insertion and :func:`_running_integral`.
    """

    KEEP = ImuBuffer.KEEP

    def __init__(self, kernel_module, capacity: int = 256):
        self._k = kernel_module
        self.T = np.empty(capacity)
        self.V = np.empty((capacity, 6))
        self.I = np.empty((capacity, 6))
        self.n = 0
        self._t_last, self._v_last, self._i_last = -math.inf, _ZERO6, _ZERO6  # row n − 1 as Python floats

    def add(self, t: float, value: tuple) -> None:
        n = self.n
        if n == 0 or t > self._t_last:
            if n == len(self.T):
                self._resize(2 * n)
            integral = _trapezoid(self._i_last, self._v_last, value, 0.5 * (t - self._t_last)) if n else _ZERO6
            self.T[n], self.V[n], self.I[n] = t, value, integral
            self.n = n + 1
            self._t_last, self._v_last, self._i_last = t, value, integral
            return
        ts, vs = self.T[:n].tolist(), [tuple(r) for r in self.V[:n].tolist()]
        i = bisect.bisect_left(ts, t)
        if i < n and ts[i] == t:
            return  # duplicate time stamp: keep the first
        ts.insert(i, t)
        vs.insert(i, value)
        self._load(ts, vs, _running_integral(ts, vs))

    def _resize(self, capacity: int) -> None:
        n = self.n
        T, V, I = np.empty(capacity), np.empty((capacity, 6)), np.empty((capacity, 6))
        T[:n], V[:n], I[:n] = self.T[:n], self.V[:n], self.I[:n]
        self.T, self.V, self.I = T, V, I

    def _load(self, ts: list[float], vs: list[tuple], integral: list[tuple]) -> None:
        n = len(ts)
        if n > len(self.T):
            self._resize(2 * n)
        self.n = n
        self.T[:n], self.V[:n], self.I[:n] = ts, vs, integral
        self._t_last, self._v_last, self._i_last = ts[-1], vs[-1], integral[-1]

    def prune(self, t: float) -> None:
        """:meth:`ImuBuffer.prune`: forget samples before t but the last one before it."""
        n = self.n
        if n <= self.KEEP:
            return
        i = int(np.searchsorted(self.T[:n], t, side="right")) - 1  # bisect_right − 1
        if i > 0:
            m = n - i
            self.T[:m] = self.T[i:n]
            self.V[:m] = self.V[i:n]
            self.I[:m] = self.I[i:n] - self.I[i]  # the integrals relative to the new first sample
            self.n = m
            self._i_last = tuple(self.I[m - 1].tolist())

    def mean(self, a: float, b: float) -> np.ndarray:
        """:meth:`ImuBuffer.mean` by :func:`rov_hil.estimation.filter_kernels.imu_mean`."""
        return self._k.imu_mean(self.T, self.V, self.I, self.n, a, b)

    @property
    def latest(self) -> tuple | None:
        return self._v_last if self.n else None

    @property
    def newest(self) -> float:
        """[s] time of the newest sample (−inf while empty)."""
        return self._t_last if self.n else -math.inf

    def clear(self) -> None:
        self.n = 0
        self._t_last, self._v_last, self._i_last = -math.inf, _ZERO6, _ZERO6


class KalmanEstimator:
    """Arm + IMU (+ depth) estimator on an EKF or UKF core (module docstring).

    Parameters
    ----------
    geometry : ArmGeometry
    specs : SensorSpecs
    tuning : EstimatorTuning
    core : EkfCore or UkfCore
        The filter core (:mod:`rov_hil.estimation.backends`).

    Notes
    -----
    Until :meth:`reset` is called the filter starts itself from the first arm sample (pose from FK,
    zero velocity and biases, the initial covariance of the tuning) and reports BAD before that.
    """

    def __init__(self, geometry: ArmGeometry, specs: SensorSpecs, tuning: EstimatorTuning, core):
        self.geometry, self.specs, self.tuning, self.core = geometry, specs, tuning, core
        latencies = {"arm": specs.arm.latency_s, "imu": specs.imu.latency_s}
        if specs.depth.enabled:
            latencies["depth"] = specs.depth.latency_s
        worst = max(latencies, key=lambda k: latencies[k])
        if tuning.fusion_delay_s < latencies[worst]:
            raise ConfigError(
                f"estimator.fusion_delay_s = {tuning.fusion_delay_s} s is shorter than "
                f"sensors.{worst}.latency_s = {latencies[worst]} s: its samples would all arrive too late"
            )
        self.kind = core.name
        self.arm_model = ArmPoseModel(geometry, specs.arm)
        self.depth_model = DepthModel(specs.depth)
        self.gate = {
            "arm": chi_square.quantile(tuning.gate_probability, 6),
            "depth": chi_square.quantile(tuning.gate_probability, 1),
        }
        tu = tuning
        sensors = {
            "arm": SensorHealth(Timeouts(tu.arm_stale_s, tu.arm_bad_s), True),
            "imu": SensorHealth(Timeouts(tu.imu_stale_s, tu.imu_bad_s), True),
        }
        if specs.depth.enabled:
            sensors["depth"] = SensorHealth(Timeouts(tu.depth_stale_s, tu.depth_bad_s), specs.depth.required)
        self.health = HealthMonitor(sensors, tu.position_sigma_bad_m)
        gb = tu.gyro_bias_sigma_rad_s if tu.gyro_bias_sigma_rad_s is not None else specs.imu.gyro_bias_sigma
        ab = tu.accel_bias_sigma_m_s2 if tu.accel_bias_sigma_m_s2 is not None else specs.imu.accel_bias_sigma
        sig = np.repeat([tu.position_sigma_m, tu.attitude_sigma_rad, tu.velocity_sigma_m_s, gb, ab], 3)
        self.P0 = np.diag(sig**2)
        # the compiled output and IMU means (rov_hil.estimation.filter_kernels), or None
        self._kernels: Any = kernels(_load_kernels)
        self._imu: ImuBuffer | ImuArrayBuffer = ImuBuffer()
        if self._kernels is not None:  # numba loads a kernel on its first call: here, not on a tick
            self._imu = buf = ImuArrayBuffer(self._kernels)
            self._kernels.estimate_output(np.zeros(N_STATE), np.eye(N_STATE), True, 0.0, 0.005, buf.T, buf.V, buf.I,
                                          0, 9.81, 0.0)
            buf.mean(0.0, 0.005)
        self._imu_previous: tuple | None = None  # the IMU sample before, to recognise a frozen one
        self._imu_noisy = specs.imu.gyro_noise_density > 0 and specs.imu.accel_noise_density > 0
        self._coast_noise = replace(core.noise, accel=max(core.noise.accel, tu.coast_accel_sigma_m_s2),
                                    gyro=max(core.noise.gyro, tu.coast_gyro_sigma_rad_s))
        self._gyro_sigma = specs.imu.gyro_noise_density * math.sqrt(specs.imu.rate_hz)  # [rad/s] per sample
        self._events: list[tuple[float, int, str, Any]] = []  # (t_sample, order, kind, payload)
        self._order = 0
        self.reacquisitions = 0
        self.singularities = 0  # predictions refused at pitch ±90°: the filter restarted from the arm
        self.last_nis: dict[str, float] = {}
        self._last_state: EstimateState | None = None
        self.reset()

    # --- lifecycle ------------------------------------------------------------------------
    def reset(self, eta0=None, nu0=None, t0: float | None = None) -> None:
        """Restore the initial state: mean from (η₀, ν₀), covariance P₀, empty buffers, health cleared.

        Parameters
        ----------
        eta0, nu0 : (6,) arrays, optional
            Initial pose and body velocity (the angular part of ν₀ is not a state: the gyro gives it).
            Without η₀ the filter waits for the first arm sample to start itself.
        t0 : float, optional
            [s] time (η₀, ν₀) refer to; default: the fusion horizon of the first step.
        """
        x = np.zeros(N_STATE)
        if eta0 is not None:
            x[:6] = np.asarray(eta0, dtype=float)
        if nu0 is not None:
            x[6:9] = np.asarray(nu0, dtype=float)[:3]
        self.core.set_state(x, self.P0)
        self._initialised = eta0 is not None
        self._t_f = t0
        self._imu.clear()
        self._imu_previous = None
        self._events.clear()
        self.health.reset()
        self.reacquisitions = 0
        self.singularities = 0  # predictions refused at pitch ±90°: the filter restarted from the arm
        self.last_nis.clear()
        self._last_state = None

    # --- the tick -------------------------------------------------------------------------
    def step(self, t: float, arm: Sequence[ArmJoints] = (), imu: Sequence[ImuSample] = (),
             depth: Sequence[DepthSample] = (), truth: SimTruth | None = None) -> EstimateState:
        """Fuse everything that arrived since the last tick and return the estimate at time t.

        ``truth`` is accepted for interface compatibility with :class:`TruthEstimator` and ignored.
        A sensor that is late or silent makes the estimate DEGRADED while the prediction coasts, BAD
        past its bad timeout (:mod:`rov_hil.estimation.health`).
        """
        hs = self.health.sensors
        if imu:
            h_imu, t_f = hs["imu"], self._t_f
            for s in imu:
                if t_f is not None and s.t_sample < t_f:
                    h_imu.late += 1
                    continue
                value = tuple(s.gyro.tolist() + s.accel.tolist())
                if not math.isfinite(sum(value)):  # one NaN/inf makes the sum non-finite
                    h_imu.invalid += 1
                    continue
                # a noisy IMU never repeats a sample bit for bit: a repeat is a hung driver or device
                # re-sending its last one, not a measurement (the IMU goes stale, the estimate coasts)
                repeat, self._imu_previous = value == self._imu_previous and self._imu_noisy, value
                if repeat:
                    h_imu.frozen += 1
                    continue
                ts = float(s.t_sample)
                self._imu.add(ts, value)
                h_imu.accept(ts)
        batches: tuple[tuple[str, Sequence[ArmJoints | DepthSample]], ...] = (("arm", arm), ("depth", depth))
        for kind, batch in batches:
            if kind not in hs:
                continue
            for p in batch:
                if self._t_f is not None and p.t_sample < self._t_f:
                    hs[kind].late += 1
                    continue
                values = cast(ArmJoints, p).joints.tolist() if kind == "arm" else [cast(DepthSample, p).depth]
                if not math.isfinite(sum(values)):  # one NaN/inf makes the sum non-finite
                    hs[kind].invalid += 1
                    continue
                self._order += 1
                bisect.insort(self._events, (float(p.t_sample), self._order, kind, p))

        # + 1 ns: a sample exactly one fusion delay old is due now, whatever the rounding of t − delay
        horizon = t - self.tuning.fusion_delay_s + 1e-9
        if not self._initialised:
            self._start_from_arm(horizon)
            if not self._initialised:  # nothing to start from yet: keep the buffers bounded
                self._events = [e for e in self._events if e[0] > horizon]
                self._imu.prune(horizon)
        if self._initialised:
            if self._t_f is None:
                first = [self._events[0][0]] if self._events else []
                self._t_f = min([horizon] + first)
            try:
                while self._events and self._events[0][0] <= horizon:
                    ts, _, kind, payload = self._events.pop(0)
                    if ts < self._t_f:
                        hs[kind].late += 1
                        continue
                    self._predict_to(ts)
                    self._fuse(kind, payload, ts)
                if horizon - self._t_f >= self.tuning.covariance_interval_s:
                    self._predict_to(horizon)
            except SingularityError:
                # pitch at ±90°: the Euler-angle state is undefined there (the vehicle has tumbled). The
                # estimate is bad (thrusters neutral) until an arm pose starts the filter again
                self.singularities += 1
                self._initialised = False
                self._t_f = None
            else:
                self._imu.prune(self._t_f)
        state = self._output(t)
        self._last_state = state
        return state

    def _start_from_arm(self, horizon: float) -> None:
        arm_events = [e for e in self._events if e[2] == "arm" and e[0] <= horizon]
        if not arm_events:
            return
        ts, _, _, payload = arm_events[-1]
        try:
            meas = self.arm_model.measurement(np.asarray(payload.joints, dtype=float), ts)
        except (SingularityError, ValueError):
            self.health.sensors["arm"].invalid += 1
            return
        x = np.zeros(N_STATE)
        x[:6] = meas.z
        self.core.set_state(x, self.P0)
        self._t_f = ts
        self._events = [e for e in self._events if e[0] > ts]
        self.health.sensors["arm"].accept(ts)
        self._initialised = True

    #: most prediction pieces per call: after a long gap (a paused loop) the pieces grow instead
    MAX_PIECES = 100

    def _predict_to(self, t_new: float) -> None:
        """Mean and covariance from the filter time to t_new, in pieces ≤ covariance_interval_s
        (longer, at most :attr:`MAX_PIECES` of them, after a gap).

        A piece past the newest IMU sample predicts on the held IMU signal with the coasting
        process noise (tuning ``coast_*``): the input is unknown there, and P must say so.
        """
        assert self._t_f is not None  # started: the filter has a time
        dt_max = max(self.tuning.covariance_interval_s, (t_new - self._t_f) / self.MAX_PIECES)
        while t_new - self._t_f > 1e-12:
            newest = self._imu.newest
            t1 = min(t_new, self._t_f + dt_max)
            if self._t_f < newest < t1:
                t1 = newest  # split at the newest sample: measured input before it, held after
            u = self._imu.mean(self._t_f, t1)
            self.core.predict(u[:3], u[3:], t1 - self._t_f, None if t1 <= newest else self._coast_noise)
            self._t_f = t1

    def _fuse(self, kind: str, payload, ts: float) -> None:
        h = self.health.sensors[kind]
        if kind == "arm":
            try:
                meas = self.arm_model.measurement(payload.joints, ts)
            except (SingularityError, ValueError):
                h.invalid += 1
                return
            # the residual wraps the angles, so ψ stays continuous inside the state
            ok, d2 = self.core.update_pose(meas, self.gate["arm"])
            if not ok and h.rejected_in_row + 1 >= self.tuning.reacquire_after_rejections:
                self._reacquire(meas)
                ok = True
        else:
            meas = self.depth_model.measurement(float(payload.depth), ts)
            ok, d2 = self.core.update(meas, self.depth_model.hx, self.depth_model.H, np.subtract,
                                      self.gate["depth"])
        self.last_nis[kind] = d2
        if ok:
            h.accept(ts)
        else:
            h.reject()

    def _reacquire(self, meas) -> None:
        """Re-initialise the pose from the arm after persistent rejection (tuning docstring)."""
        x = np.array(self.core.x, dtype=float)
        P = np.array(self.core.P, dtype=float)
        y = pose_residual(meas.z, x[:6])
        x[:6] = x[:6] + y
        P[:6, :] = 0.0
        P[:, :6] = 0.0
        P[:6, :6] = self.P0[:6, :6]
        self.core.set_state(x, P)
        self.reacquisitions += 1

    def _output(self, t: float) -> EstimateState:
        if self._kernels is not None:
            return self._output_compiled(t)
        x = self.core.x
        var = self.core.P.diagonal().tolist()
        xl = x.tolist()
        finite = math.isfinite(sum(xl) + sum(var))  # one NaN/inf makes the sum non-finite
        pos_sigma = math.sqrt(max(var[0], var[1], var[2], 0.0)) if finite else math.inf
        health, flags = self.health.evaluate(t, self._initialised, finite, pos_sigma)
        ages = np.array(self.health.ages)
        if not self._initialised or not finite:
            unknown = np.full(6, UNKNOWN_SIGMA)
            return EstimateState(np.zeros(6), np.zeros(6), unknown, HEALTH_BAD, flags, t, unknown, ages)
        t_f = self._t_f if self._t_f is not None else t
        if t > t_f:
            # output predictor, horizon → t with the IMU samples already in: one Euler step
            # x + ẋ Δ (over Δ ≲ 25 ms the neglected ½ ẍ Δ² is below 0.1 mm)
            u = self._imu.mean(t_f, t)
            try:
                xd = state_derivative(xl, (u[0] - xl[9], u[1] - xl[10], u[2] - xl[11]),
                                      (u[3] - xl[12], u[4] - xl[13], u[5] - xl[14]), self.core.g)
            except SingularityError:
                health, xd = HEALTH_BAD, [0.0] * 9
            dt = t - t_f
            xl = [a + dt * b for a, b in zip(xl, xd)] + xl[9:]
        latest = self._imu.latest or _ZERO6
        sd = [math.sqrt(v) if v > 0.0 else 0.0 for v in var[:9]]  # σ of p, Θ, v
        g = self._gyro_sigma
        out = np.array(xl[:3] + [wrap(xl[3]), wrap(xl[4]), wrap(xl[5])]  # η̂
                       + xl[6:9] + [latest[0] - xl[9], latest[1] - xl[10], latest[2] - xl[11]]  # ν̂
                       + sd + [g, g, g])  # σ_η, σ_ν
        return EstimateState(out[0:6], out[6:12], out[12:18], int(health), int(flags), float(t), out[18:24], ages)

    def _output_compiled(self, t: float) -> EstimateState:
        """:meth:`_output` by :func:`rov_hil.estimation.filter_kernels.estimate_output` (the same numbers)."""
        t_f = self._t_f if self._t_f is not None else t
        imu = cast(ImuArrayBuffer, self._imu)
        out, status, finite, pos_sigma = self._kernels.estimate_output(
            self.core.x, self.core.P, self._initialised and t > t_f, t_f, t, imu.T, imu.V, imu.I, imu.n,
            self.core.g, self._gyro_sigma)
        health, flags = self.health.evaluate(t, self._initialised, finite, pos_sigma)
        ages = np.array(self.health.ages)
        if not self._initialised or not finite:
            unknown = np.full(6, UNKNOWN_SIGMA)
            return EstimateState(np.zeros(6), np.zeros(6), unknown, HEALTH_BAD, flags, t, unknown, ages)
        if status != 0:  # ẋ at pitch ±90°: x held, the estimate bad
            health = HEALTH_BAD
        return EstimateState(out[0:6], out[6:12], out[12:18], int(health), int(flags), float(t), out[18:24], ages)

    # --- accessors ------------------------------------------------------------------------
    def posterior(self) -> tuple[float | None, np.ndarray, np.ndarray]:
        """(time, mean, covariance) of the filter at its fusion horizon (for consistency tests)."""
        return self._t_f, np.array(self.core.x, dtype=float), np.array(self.core.P, dtype=float)

    def to_message(self, seq: int, t: float) -> Estimate:
        """The last estimate as a contract payload, published at t."""
        if self._last_state is None:
            flags = sum(SENSOR_FLAGS[k] for k in self.health.sensors)
            return EstimateState(np.zeros(6), np.zeros(6), np.full(6, UNKNOWN_SIGMA), HEALTH_BAD, flags,
                                 t).to_message(seq, t)
        return self._last_state.to_message(seq, t)

    @property
    def counters(self) -> dict[str, dict[str, int]]:
        """Per sensor: accepted, rejected, late, invalid and frozen samples."""
        return {
            k: {"accepted": s.accepted, "rejected": s.rejected, "late": s.late, "invalid": s.invalid,
                "frozen": s.frozen}
            for k, s in self.health.sensors.items()
        }


def process_noise(specs: SensorSpecs) -> ProcessNoise:
    """The process noise densities of the IMU spec."""
    i = specs.imu
    return ProcessNoise(i.gyro_noise_density, i.accel_noise_density, i.gyro_bias_walk, i.accel_bias_walk)
