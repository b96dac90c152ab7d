"""Simulated sensors: passive-arm encoders, IMU and depth, each at its own rate, and the leak detector.

The simulator calls :meth:`SensorSuite.sample` after every plant step with the true state; the suite
returns the contract payloads (:class:`~rov_hil.contract.messages.ArmJoints`,
:class:`~rov_hil.contract.messages.ImuSample`, :class:`~rov_hil.contract.messages.DepthSample`) whose
publication time has come. Each sensor samples on its own grid t_k = phase + k / rate; between two
calls the true state is interpolated linearly (angles along the shorter way), so the plant step need
not match any sensor rate. A sample carries ``t_sample`` = its grid time and is published
``latency_s`` later (``t_publish``).

Models (noise numbers from ``[sensors.*]``, see :mod:`rov_hil.estimation.specs`):

* arm: q = IK(η) (warm-started), q_m = wrap(Δ · round((q + n_q) / Δ)), Δ = 2π / 2**bits, n_q ~ N(0, σ_q²);
* IMU: ω_m = ω + b_g + n_g, f_m = v̇ + ω × v − Rᵀ g_n + b_a + n_a, g_n = [0, 0, g];
  per-sample white noise σ = N √f_s, biases b ← b + K √Δt · N(0, 1) from a turn-on value N(0, σ_b²);
* depth: d = (p + R r_s)_z − z_surface + n_d.

The leak detector (:class:`LeakDetectorSim`) is no estimator input: it reads water probes on its own
grid, dry until a fault (:meth:`LeakDetectorSim.set_wet`) wets a probe, and needs no truth or noise.

Noise is drawn from one numpy Generator per sensor, spawned from the seed, so a fault on one sensor
or a change of one rate leaves the others' noise sequences unchanged. Faults come from the run's
:class:`~firmware_sim.faults.FaultSchedule` (dropout, freeze, bias, glitch, noise burst per sensor),
never from special values in data; a sample is measured first, so the noise streams advance whether
or not a fault suppresses or changes it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from firmware_sim.faults import Fault, FaultSchedule
from rov_hil.arm import ArmGeometry, ArmIK
from rov_hil.contract.messages import ArmJoints, DepthSample, ImuSample, LeakStatus
from rov_hil.errors import SingularityError
from rov_hil.estimation.specs import ArmEncoderSpec, DepthSpec, ImuSpec, LeakSpec, SensorSpecs
from rov_hil.kinematics import wrap_angle

SENSORS = ("arm", "imu", "depth")
NOISE_BLOCK = 64  # IMU samples whose noise one generator call draws (ImuSim._normals)


# --- pure measurement functions -------------------------------------------------------------
def specific_force(eta, nu, nu_dot, g: float) -> np.ndarray:
    """f = v̇ + ω × v − Rᵀ g_n with g_n = [0, 0, g], body frame [m/s²].

    Rᵀ g_n = g [−sin θ, cos θ sin φ, cos θ cos φ] (the third row of R, Fossen 2021 eq. 2.18).
    """
    return np.array(_specific_force(eta, nu, nu_dot, g))


def _specific_force(eta, nu, nu_dot, g: float) -> tuple[float, float, float]:
    """:func:`specific_force` as three Python floats (the IMU's per-sample path)."""
    phi, theta = float(eta[3]), float(eta[4])
    u, v, w, p, q, r = map(float, nu[:6])
    ud, vd, wd = float(nu_dot[0]), float(nu_dot[1]), float(nu_dot[2])
    ct = math.cos(theta)
    return (ud + (q * w - r * v) + g * math.sin(theta),
            vd + (r * u - p * w) - g * ct * math.sin(phi),
            wd + (p * v - q * u) - g * ct * math.cos(phi))


def quantize_angles(q, step: float) -> np.ndarray:
    """Absolute-encoder reading: nearest count (mid-tread), wrapped to (−π, π]."""
    return np.asarray(wrap_angle(step * np.round(np.asarray(q, dtype=float) / step)), dtype=float)


def _quantize_list(q, step: float) -> list[float]:
    """:func:`quantize_angles` on Python floats, with the same operations in the same order:
    round half to even (as ``np.round``), then a − 2π·⌊(a + π)/2π⌋ (Python's ``%`` on floats is
    numpy's ``np.mod``), −π mapped to π."""
    two_pi = 2.0 * math.pi
    out = []
    for x in q:
        a = (step * round(x / step) + math.pi) % two_pi - math.pi
        out.append(math.pi if a == -math.pi else a)
    return out


def sensor_depth(eta, position_b, surface_z: float) -> float:
    """Depth of a sensor at body position r_s: (p + R r_s)_z − z_surface [m].

    The z row of R is [−sin θ, cos θ sin φ, cos θ cos φ] (Fossen 2021 eq. 2.18).
    """
    phi, theta = float(eta[3]), float(eta[4])
    x, y, z = map(float, position_b)
    ct = math.cos(theta)
    return float(eta[2]) - math.sin(theta) * x + ct * math.sin(phi) * y + ct * math.cos(phi) * z - surface_z


# --- scheduling and truth interpolation -----------------------------------------------------
class _Grid:
    """Sample instants t_k = phase + k / rate, counted by integer k (no drift)."""

    def __init__(self, rate_hz: float, phase_s: float):
        self.period = 1.0 / rate_hz
        self.phase = phase_s
        self.k = 0

    @property
    def next(self) -> float:
        return self.phase + self.k * self.period

    def skip_before(self, t: float) -> None:
        if self.next < t - 1e-12:
            self.k = max(self.k, math.ceil((t - self.phase) / self.period - 1e-9))


class _Truth(NamedTuple):
    """The true state at t (sequences of floats: lists on the simulator's path, arrays in tests)."""

    t: float
    eta: Sequence[float]
    nu: Sequence[float]
    nu_dot: Sequence[float]


def _floats(x) -> list[float]:
    """A state vector as a list of Python floats (the sensors' per-sample path works on floats)."""
    if type(x) is list:
        return x
    return x.tolist() if isinstance(x, np.ndarray) and x.dtype == np.float64 else np.asarray(x, dtype=float).tolist()


def _interpolate(a: _Truth, b: _Truth, t: float) -> _Truth:
    if b.t <= a.t or t >= b.t - 1e-9:  # on (or within rounding of) the call time: no interpolation
        return b
    w = (t - a.t) / (b.t - a.t)
    ae, be = a.eta, b.eta
    two_pi = 2.0 * math.pi
    eta = [ae[0] + w * (be[0] - ae[0]), ae[1] + w * (be[1] - ae[1]), ae[2] + w * (be[2] - ae[2])]
    eta += [x + w * math.remainder(y - x, two_pi) for x, y in zip(ae[3:], be[3:])]  # the shorter way round
    return _Truth(t, eta, [x + w * (y - x) for x, y in zip(a.nu, b.nu)],
                  [x + w * (y - x) for x, y in zip(a.nu_dot, b.nu_dot)])


# --- the sensors ----------------------------------------------------------------------------
class ArmEncoderSim:
    """Six absolute joint encoders read together (module docstring)."""

    def __init__(self, geometry: ArmGeometry, spec: ArmEncoderSpec, rng: np.random.Generator):
        self.spec, self.rng = spec, rng
        self.ik = ArmIK(geometry)
        self.ik_failures = 0

    def angles(self, truth: _Truth) -> np.ndarray | None:
        """Joint angles with electrical noise, before quantization; None outside the arm's workspace."""
        noise = self.rng.normal(0.0, self.spec.noise_rad, 6)
        try:
            q = self.ik.solve(truth.eta)
        except SingularityError:
            self.ik_failures += 1
            self.ik.reset()
            return None
        return q + noise

    def quantize(self, angles: np.ndarray) -> np.ndarray:
        """What the encoders report for ``angles``."""
        return np.array(_quantize_list(np.asarray(angles).tolist(), self.spec.step_rad))

    def measure(self, truth: _Truth) -> np.ndarray | None:
        """Encoder angles for the true pose, or None if the pose is outside the arm's workspace."""
        q = self.angles(truth)
        return None if q is None else self.quantize(q)


class ImuSim:
    """Gyro and accelerometer with white noise and bias random walks (module docstring)."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator, g: float):
        self.spec, self.rng, self.g = spec, rng, g
        # biases [b_g (3), b_a (3)] as Python floats: at six values numpy's per-call cost dominates
        self._bias = np.concatenate(
            [rng.normal(0.0, spec.gyro_bias_sigma, 3), rng.normal(0.0, spec.accel_bias_sigma, 3)]
        ).tolist()
        dt = 1.0 / spec.rate_hz
        sg = spec.gyro_noise_density * math.sqrt(spec.rate_hz)  # σ = N √f_s
        sa = spec.accel_noise_density * math.sqrt(spec.rate_hz)
        self._white = np.repeat([sg, sa], 3).tolist()
        self._walk = (np.repeat([spec.gyro_bias_walk, spec.accel_bias_walk], 3) * math.sqrt(dt)).tolist()  # K √Δt
        self._draws: list[list[float]] = []  # the next samples' 12 normal draws each, newest last

    @property
    def gyro_bias(self) -> np.ndarray:
        """[rad/s] the gyro bias the next sample will carry."""
        return np.array(self._bias[:3])

    @property
    def accel_bias(self) -> np.ndarray:
        """[m/s²] the accelerometer bias the next sample will carry."""
        return np.array(self._bias[3:])

    def _normals(self) -> list[float]:
        """The 12 standard normal draws of one sample: [white noise (6), bias steps (6)].

        Drawn from the generator :data:`NOISE_BLOCK` samples at a time: one call of
        ``standard_normal((k, 12))`` gives the same numbers in the same order as k calls of
        ``standard_normal(12)`` (numpy fills an array draw by draw), at a fraction of the calls.
        """
        if not self._draws:
            self._draws = self.rng.standard_normal((NOISE_BLOCK, 12)).tolist()[::-1]
        return self._draws.pop()

    def measure(self, truth: _Truth) -> tuple[np.ndarray, np.ndarray]:
        n = self._normals()
        nu = truth.nu
        clean = (float(nu[3]), float(nu[4]), float(nu[5])) + _specific_force(truth.eta, nu, truth.nu_dot, self.g)
        # m = [ω; f] + b + σ n,  b ← b + K √Δt n'
        m = [(x + b) + s * k for x, b, s, k in zip(clean, self._bias, self._white, n)]
        self._bias = [b + s * k for b, s, k in zip(self._bias, self._walk, n[6:])]
        return np.array(m[:3]), np.array(m[3:])


class DepthSim:
    """Pressure sensor giving depth with white noise (module docstring)."""

    def __init__(self, spec: DepthSpec, rng: np.random.Generator):
        self.spec, self.rng = spec, rng

    def measure(self, truth: _Truth) -> float:
        noise = float(self.rng.normal(0.0, self.spec.noise_m))
        return sensor_depth(truth.eta, self.spec.position_m, self.spec.surface_z_m) + noise


class LeakDetectorSim:
    """Water probes inside the hull, read together on their grid and published when read.

    A sample reports the probes wet at the moment it is taken: :meth:`set_wet` between two samples
    shows from the next one on. Eight probes at most (``LeakStatus.wet_mask``).
    """

    PROBES = 8

    def __init__(self, spec: LeakSpec):
        self.spec = spec
        self._grid = _Grid(spec.rate_hz, spec.phase_s)
        self._started = False
        self.wet_mask = 0
        self.seq = 0

    def set_wet(self, wet: bool, probe: int = 0) -> None:
        """Probe ``probe`` (0-based) reports water (``wet``) or not, from the next sample on."""
        if not 0 <= int(probe) < self.PROBES:
            raise ValueError(f"leak probe index {probe} outside 0..{self.PROBES - 1}")
        bit = 1 << int(probe)
        self.wet_mask = (self.wet_mask | bit) if wet else (self.wet_mask & ~bit)

    def sample(self, t: float) -> list[LeakStatus]:
        """The samples due in (t_prev, t] (all of them before the first call's t are skipped)."""
        if not self._started:
            self._grid.skip_before(t)
            self._started = True
        out = []
        while self._grid.next <= t + 1e-12:
            ts = self._grid.next
            self._grid.k += 1
            self.seq += 1
            out.append(LeakStatus(seq=self.seq, t_sample=ts, t_publish=ts, wet_mask=self.wet_mask))
        return out


class SensorSuite:
    """All sensors of one simulated vehicle, seeded.

    Parameters
    ----------
    vehicle_config : rov_hil.config.VehicleConfig, optional
        Supplies ``[arm]``, ``[sensors.*]`` and gravity (defaults where absent).
    seed : int
        Seeds the sensor noise (one spawned stream per sensor).
    geometry, specs : optional
        Override the arm geometry / sensor specs of the config.
    g : float, optional
        [m/s²] gravity; default the vehicle's.
    faults : FaultSchedule, optional
        The run's faults; the sensor faults act here (:meth:`FaultSchedule.sensor_sample`).
    """

    def __init__(self, vehicle_config=None, seed: int = 0, *, geometry: ArmGeometry | None = None,
                 specs: SensorSpecs | None = None, g: float | None = None, faults: FaultSchedule | None = None):
        self.specs = specs if specs is not None else SensorSpecs.from_config(vehicle_config)
        geometry = geometry if geometry is not None else ArmGeometry.from_config(vehicle_config)
        if g is None:
            g = vehicle_config.params.g if vehicle_config is not None else 9.81
        streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(SENSORS))]
        self.arm = ArmEncoderSim(geometry, self.specs.arm, streams[0])
        self.imu = ImuSim(self.specs.imu, streams[1], g)
        self.depth = DepthSim(self.specs.depth, streams[2]) if self.specs.depth.enabled else None
        self._grids = {"arm": _Grid(self.specs.arm.rate_hz, self.specs.arm.phase_s),
                       "imu": _Grid(self.specs.imu.rate_hz, self.specs.imu.phase_s)}
        if self.depth is not None:
            self._grids["depth"] = _Grid(self.specs.depth.rate_hz, self.specs.depth.phase_s)
        self._takers = [(grid, getattr(self, f"_take_{name}")) for name, grid in self._grids.items()]
        self._latency = {"arm": self.specs.arm.latency_s, "imu": self.specs.imu.latency_s,
                         "depth": self.specs.depth.latency_s}
        self._seq = {k: 0 for k in SENSORS}
        self._prev: _Truth | None = None
        self._queue: list[tuple[float, int, object]] = []  # (t_publish, order, payload)
        self._order = 0
        self.faults = faults if faults is not None else FaultSchedule()
        self.dropped = {k: 0 for k in SENSORS}  # samples suppressed by a dropout fault

    # --- fault injection (shorthands for the schedule) -------------------------------------
    def dropout(self, sensor: str, t_start: float, t_end: float) -> None:
        """No samples from ``sensor`` with t_sample in [t_start, t_end) (noise streams still advance)."""
        if sensor not in SENSORS:
            raise ValueError(f"dropout: unknown sensor {sensor!r}; known: {', '.join(SENSORS)}")
        if not t_end > t_start:
            raise ValueError(f"dropout: t_end = {t_end} must be after t_start = {t_start}")
        self.faults.add(Fault(f"{sensor}_dropout", float(t_start), float(t_end) - float(t_start)))

    def glitch_joint(self, joint: int, t: float, offset_rad: float) -> None:
        """Add ``offset_rad`` to joint ``joint`` (0-based) of the first arm sample with t_sample ≥ t."""
        if not 0 <= int(joint) < 6:
            raise ValueError(f"glitch_joint: joint index {joint} outside 0..5")
        self.faults.add(Fault("arm_glitch", float(t), magnitude=float(offset_rad), target=int(joint)))

    def clear_faults(self) -> None:
        """No faults from now on (a fresh, empty schedule)."""
        self.faults = FaultSchedule()

    # --- the simulator's call -------------------------------------------------------------
    def sample(self, t: float, eta, nu, nu_dot) -> list:
        """Take every sample due in (t_prev, t] and return those published by t (oldest first).

        Parameters
        ----------
        t : float
            [s] simulation time of the true state.
        eta, nu, nu_dot : (6,) arrays or lists of floats
            True pose, body velocity and its time derivative at t.
        """
        now = _Truth(float(t), _floats(eta), _floats(nu), _floats(nu_dot))
        if self._prev is None:
            for grid in self._grids.values():
                grid.skip_before(now.t)
            self._prev = now
        due = now.t + 1e-12  # a grid time within rounding of t is due now
        for grid, take in self._takers:
            while (ts := grid.next) <= due:
                grid.k += 1
                take(ts, _interpolate(self._prev, now, ts))
        self._prev = now
        out = []
        queue = self._queue
        while queue and queue[0][0] <= due:
            out.append(queue.pop(0)[2])
        return out

    # measure first, so the noise streams advance whether or not a fault suppresses the sample
    def _take_arm(self, ts: float, truth: _Truth) -> None:
        q = self.arm.angles(truth)
        if q is None:
            return
        if self.faults.on("arm") and (q := self.faults.sensor_sample("arm", ts, q)) is None:
            self.dropped["arm"] += 1
            return
        seq, tp = self._stamp("arm", ts)
        self._enqueue(tp, ArmJoints(seq=seq, t_sample=ts, t_publish=tp, joints=self.arm.quantize(q)))

    def _take_imu(self, ts: float, truth: _Truth) -> None:
        gyro, accel = self.imu.measure(truth)
        if self.faults.on("imu"):
            m = self.faults.sensor_sample("imu", ts, np.concatenate([gyro, accel]))
            if m is None:
                self.dropped["imu"] += 1
                return
            gyro, accel = m[:3], m[3:]
        seq, tp = self._stamp("imu", ts)
        self._enqueue(tp, ImuSample(seq=seq, t_sample=ts, t_publish=tp, gyro=gyro, accel=accel))

    def _take_depth(self, ts: float, truth: _Truth) -> None:
        assert self.depth is not None  # sampled only when configured
        depth = self.depth.measure(truth)
        if self.faults.on("depth"):
            d = self.faults.sensor_sample("depth", ts, np.array([depth]))
            if d is None:
                self.dropped["depth"] += 1
                return
            depth = float(d[0])
        seq, tp = self._stamp("depth", ts)
        self._enqueue(tp, DepthSample(seq=seq, t_sample=ts, t_publish=tp, depth=depth))

    def _stamp(self, name: str, ts: float) -> tuple[int, float]:
        """The next sequence number of ``name`` and the publication time of its sample taken at ``ts``."""
        seq = self._seq[name] = self._seq[name] + 1
        return seq, ts + self._latency[name]

    def _enqueue(self, tp: float, payload) -> None:
        """Queue a sample for delivery at ``tp``, the queue kept ordered by publication time
        (latencies differ between sensors)."""
        self._order += 1
        queue = self._queue
        i = len(queue)
        while i > 0 and queue[i - 1][0] > tp:
            i -= 1
        queue.insert(i, (tp, self._order, payload))
