"""Faults as data: what the simulated vehicle can get wrong, when, for how long and how badly.

A :class:`Fault` names a kind of :data:`KINDS`, its onset and duration on simulated time, its
magnitude (the kind's default when not given) and, for thrusters and arm joints, which one. A run's
faults form a :class:`FaultSchedule`; the parts of the simulator a fault acts on ask it, tick by
tick, what is active: the thrusters (:meth:`FaultSchedule.thruster_outputs`), the sensors
(:meth:`FaultSchedule.sensor_sample`), the sample transport to the vehicle computer
(:meth:`FaultSchedule.transport`) and the frames on the simulated CAN bus
(:meth:`FaultSchedule.can_frames_lost`). A load on the vehicle computer (``cpu_overload``) is not the
simulator's to apply: the loop test's launcher runs it beside the control node
(:mod:`rov_hil_app.jobs.cpu_load`). Nothing is a magic value in the data, and a run without faults
draws no random number the faults own, so it stays bit-identical to one without a schedule.

Faults are written ``KIND[:TARGET]@ONSET[+DURATION][*MAGNITUDE]`` on the command line
(``thruster_dead:3@8``, ``imu_bias@8+5*0.02``) or as ``[[sim.fault]]`` tables with the keys ``kind``,
``onset_s``, ``duration_s``, ``magnitude``, ``target``. ``docs/faults.md`` lists every kind with the
reaction the stack is meant to show and what the campaign measured.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import cast

import numpy as np

from rov_hil.errors import ConfigError


@dataclass(frozen=True)
class FaultKind:
    """One kind of fault: where it acts, its target, its magnitude and the safe reaction to it."""

    name: str
    acts_on: str  # "thrusters", "arm", "imu", "depth", "transport", "vehicle" (leak probes), "can" (the bus
    #               and its devices), "operator" (the loop test's scripted operator), "node" (a process of the
    #               loop test), "computer" (the vehicle computer: the launcher applies it)
    effect: str  # what the simulator does
    magnitude: float  # the default magnitude
    unit: str
    reaction: str  # what the stack is meant to do (docs/faults.md)
    targets: int = 0  # how many targets (thrusters, joints, gyro axes); 0 = none
    default_target: int = 0
    single_sample: bool = False  # a glitch: one sample, the duration does not apply
    target_names: tuple = ()  # targets named instead of numbered (``node_kill:driver``); index = position


_SENSOR_EFFECTS = {
    "dropout": ("no samples", 0.0, "-"),
    "freeze": ("the last value repeats, with fresh time stamps", 0.0, "-"),
    "bias": ("a constant offset", None, None),
    "glitch": ("one sample off by the magnitude", None, None),
    "noise": ("extra white noise of this σ", None, None),
}
_SENSOR_SIZES = {  # magnitude of bias / glitch / noise per sensor, and its unit
    "arm": ({"bias": 0.05, "glitch": 0.35, "noise": 0.01}, "rad", 6, 0),
    "imu": ({"bias": 0.02, "glitch": 1.0, "noise": 0.02}, "rad/s", 3, 2),  # on the gyro
    "depth": ({"bias": 0.10, "glitch": 1.0, "noise": 0.05}, "m", 0, 0),
}
_SENSOR_REACTIONS = {
    "dropout": "the sensor goes stale: the estimate coasts on the prediction (degraded), and goes bad past the "
               "sensor's bad timeout (thrust neutral; a depth sensor is not required by default); thrust blends "
               "back in when the sensor returns",
    "freeze": "frozen values look like a vehicle at rest: the innovation gate rejects what disagrees with the "
              "IMU, the filter re-initialises its pose after persistent rejection (thrust blends over the jump)",
    "bias": "not observable as a fault: the estimate follows the biased sensor as far as the gate lets it, "
            "re-initialising after persistent rejection; the vehicle holds station within the bias",
    "glitch": "the innovation gate rejects the sample; no thrust step",
    "noise": "the gate rejects the worst samples; the estimate and the thrust stay within their bounds",
}
_IMU_REACTIONS = {  # the IMU drives the prediction: it is never gated
    "freeze": "an IMU that repeats its sample bit for bit is a hung device (a noisy sensor never repeats): "
              "its samples are refused (counted as frozen), so it goes stale as in a dropout",
    "bias": "the bias enters the prediction; the arm's updates correct the pose (gate rejections, "
            "re-initialisations); the vehicle holds station",
    "glitch": "one prediction step off; the arm's next updates correct it; no thrust step",
    "noise": "the noise enters the prediction and the body rates the controller sees; the thrust stays "
             "within its bounds at this magnitude (0.05 rad/s gave rises of 13 N a tick)",
}


def _build_kinds() -> dict[str, FaultKind]:
    kinds = {
        "thruster_dead": FaultKind("thruster_dead", "thrusters", "no thrust; its ESC reports the failure", 0.0, "-",
                                   "the allocator drops the failed thruster and spreads its share over the others",
                                   targets=8),
        "thruster_weak": FaultKind("thruster_weak", "thrusters", "thrust × the magnitude (fouled propeller)", 0.5, "-",
                                   "not reported by an ESC: the adaptive term takes up the missing thrust",
                                   targets=8),
        "thruster_reversed": FaultKind("thruster_reversed", "thrusters", "thrust × −1 (propeller mounted backwards)",
                                       -1.0, "-", "not reported by an ESC: the residual check of the rigid-body model "
                                       "finds its thrust gain error near −2 and fails it as a dead ESC's report "
                                       "would; the allocator drops it and the others blend in", targets=8),
        "thruster_stuck": FaultKind("thruster_stuck", "thrusters", "the command of the onset is held", 0.0, "-",
                                    "not reported by an ESC: the other thrusters compensate", targets=8),
    }
    for sensor, (sizes, unit, targets, default_target) in _SENSOR_SIZES.items():
        for effect, (what, mag, u) in _SENSOR_EFFECTS.items():
            name = f"{sensor}_{effect}"
            kinds[name] = FaultKind(name, sensor, what, cast(float, sizes.get(effect, mag) if mag is None else mag),
                                    unit if u is None else u,
                                    (_IMU_REACTIONS if sensor == "imu" else {}).get(effect, _SENSOR_REACTIONS[effect]),
                                    targets=targets if effect in ("bias", "glitch") else 0,
                                    default_target=default_target, single_sample=effect == "glitch")
    kinds["zenoh_loss"] = FaultKind("zenoh_loss", "transport", "each sensor sample lost with this probability", 0.3,
                                    "-", "gaps in the sensor streams: the estimate coasts across them, "
                                    "losses are counted by sequence number")
    kinds["zenoh_delay"] = FaultKind("zenoh_delay", "transport", "sensor samples delayed by this much", 0.05, "s",
                                     "late samples are fused at their sample time within the fusion delay, "
                                     "older ones are dropped as stale; the estimate coasts")
    kinds["esc_silent"] = FaultKind("esc_silent", "can", "a DroneCAN ESC sends nothing (it still drives)", 0.0, "-",
                                    "the driver node reports the ESC failed after its status timeout; the "
                                    "allocator drops that thruster and commands it zero", targets=8)
    kinds["leak"] = FaultKind("leak", "vehicle", "a probe of the leak detector reports water", 1.0, "-",
                              "FS_LEAK: warn, or (default) SURFACE, armed, ascending; latched, arming refused "
                              "while it holds", targets=8)
    kinds["gcs_loss"] = FaultKind("gcs_loss", "operator", "the scripted operator's GCS heartbeats and sticks stop",
                                  0.0, "-", "FS_GCS: once no heartbeat for FS_GCS_TIMEOUT (5 s), its action "
                                  "(default POSHOLD: the vehicle holds station, armed); cleared by the next "
                                  "heartbeat. The pilot-input failsafe (3 s, neutral sticks) fires first")
    kinds["pilot_input_loss"] = FaultKind("pilot_input_loss", "operator", "the scripted operator's sticks stop, "
                                          "its heartbeats go on", 0.0, "-", "FS_PILOT: once no stick input for "
                                          "FS_PILOT_TIMEOUT (3 s), its action (default: neutral sticks, the "
                                          "mode is kept); cleared by the next stick input")
    kinds["node_kill"] = FaultKind("node_kill", "node", "SIGKILL of a node of the loop test at the onset "
                                   "(real time only)", 0.0, "-", "driver (--bus can): its liveliness token "
                                   "goes, every thruster is reported failed, the core commands neutral; "
                                   "the ESCs stop at their command timeout. link (--gcs): FS_GCS after "
                                   "FS_GCS_TIMEOUT", targets=2, target_names=("driver", "link"))
    kinds["can_frame_loss"] = FaultKind(
        "can_frame_loss", "can", "each CAN frame lost with this probability, both directions", 0.2, "-",
        "a transfer with a lost frame does not decode (counted by the receivers): sensor samples go missing "
        "(the estimate coasts), ESC statuses too (an ESC whose status is older than its 0.2 s timeout is "
        "reported failed and reallocated until its next one), commands too (the ESCs drive the last one "
        "until their own command timeout). The estimate's corrections after the gaps would step the thrust (25.7 N "
        "in one tick at 0.2): the core's thrust slew limit bounds them to 5 N a tick")
    kinds["can_bus_off"] = FaultKind(
        "can_bus_off", "can", "the bus carries no frame at all (bus-off controller, unplugged cable), then "
        "recovers", 0.0, "-",
        "the ESCs' command timeout stops every thruster; the driver node reports every ESC failed, the "
        "sensors go stale and the estimate bad: the core holds neutral; when the bus returns the thrust "
        "blends back in over resume_ramp_s and the vehicle returns to station")
    kinds["cpu_overload"] = FaultKind(
        "cpu_overload", "computer", "busy processes on the vehicle computer, this many per CPU (real time "
        "only: in lockstep a load only slows the wall clock)", 1.0, "-",
        "the loop threads run SCHED_FIFO above the load where the system permits: a late tick is counted as "
        "a deadline miss and the loop skips to the latest deadline (never a burst of catch-up ticks); samples "
        "that aged in the mailbox are dropped as stale; the OVERRUN failsafe of the mode machine acts on a "
        "streak of late ticks (a mode machine runs only with an operator: the campaign's load row has none)")
    return kinds


#: Every kind the simulator can inject, by name.
KINDS: dict[str, FaultKind] = _build_kinds()

#: Kinds that act on the simulated CAN bus itself, not on one of its devices.
BUS_KINDS = ("can_frame_loss", "can_bus_off")
#: cpu_overload: at most this many busy processes per CPU (a bound, so a typo cannot fork hundreds).
MAX_LOAD_PER_CPU = 4.0

_SPEC = re.compile(r"(?P<kind>[a-z_]+)(?::(?P<target>\d+|[a-z_]+))?@(?P<onset>[^+*]+)(?:\+(?P<duration>[^*]+))?"
                   r"(?:\*(?P<magnitude>.+))?")


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` (a key of :data:`KINDS`) from ``onset_s`` for ``duration_s`` [s]."""

    kind: str
    onset_s: float
    duration_s: float = math.inf
    magnitude: float | None = None  # None: the kind's default
    target: int | None = None  # thruster, arm joint or gyro axis, 0-based; None: the kind's default

    def __post_init__(self):
        k = KINDS.get(self.kind)
        if k is None:
            raise ConfigError(f"fault kind {self.kind!r} is not one of {', '.join(sorted(KINDS))}")
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ConfigError(f"fault {self.kind}: onset {self.onset_s!r} must be a finite time ≥ 0 s")
        if not self.duration_s > 0:  # inf allowed: until the end of the run
            raise ConfigError(f"fault {self.kind}: duration {self.duration_s!r} must be > 0 s")
        if self.magnitude is not None and not math.isfinite(self.magnitude):
            raise ConfigError(f"fault {self.kind}: magnitude {self.magnitude!r} must be finite")
        if self.kind == "zenoh_loss" and not 0.0 <= self.size <= 1.0:
            raise ConfigError(f"fault zenoh_loss: magnitude {self.size} is a probability, 0..1")
        if self.kind == "zenoh_delay" and not 0.0 <= self.size <= 10.0:
            raise ConfigError(f"fault zenoh_delay: magnitude {self.size} s must be in 0..10 s")
        if self.kind == "thruster_weak" and not 0.0 <= self.size <= 1.0:
            raise ConfigError(f"fault thruster_weak: magnitude {self.size} is a fraction of the thrust, 0..1")
        if self.kind == "can_frame_loss" and not 0.0 <= self.size <= 1.0:
            raise ConfigError(f"fault can_frame_loss: magnitude {self.size} is a probability, 0..1")
        if self.kind == "cpu_overload" and not 0.0 < self.size <= MAX_LOAD_PER_CPU:
            raise ConfigError(f"fault cpu_overload: magnitude {self.size} is busy processes per CPU, "
                              f"above 0 and at most {MAX_LOAD_PER_CPU:g}")
        if self.target is not None and not 0 <= self.target < max(k.targets, 1):
            raise ConfigError(f"fault {self.kind}: target {self.target} outside 0..{max(k.targets, 1) - 1}")

    @property
    def spec(self) -> FaultKind:
        return KINDS[self.kind]

    @property
    def size(self) -> float:
        """The magnitude in effect."""
        return self.spec.magnitude if self.magnitude is None else float(self.magnitude)

    @property
    def index(self) -> int:
        """The target in effect."""
        return self.spec.default_target if self.target is None else int(self.target)

    @property
    def end_s(self) -> float:
        return self.onset_s + self.duration_s

    def active(self, t: float) -> bool:
        return self.onset_s <= t < self.end_s

    def label(self) -> str:
        """The fault in the command-line form."""
        names = self.spec.target_names
        out = self.kind + (f":{names[self.index] if names else self.index}" if self.spec.targets else "")
        out += f"@{self.onset_s:g}"
        if math.isfinite(self.duration_s) and not self.spec.single_sample:
            out += f"+{self.duration_s:g}"
        return out + f"*{self.size:g}"

    def as_table(self) -> dict:
        """The ``[[sim.fault]]`` table of this fault."""
        out = {"kind": self.kind, "onset_s": self.onset_s}
        if math.isfinite(self.duration_s):
            out["duration_s"] = self.duration_s
        if self.magnitude is not None:
            out["magnitude"] = self.magnitude
        if self.target is not None:
            out["target"] = self.spec.target_names[self.target] if self.spec.target_names else self.target
        return out


def parse_fault(text: str) -> Fault:
    """``KIND[:TARGET]@ONSET[+DURATION][*MAGNITUDE]`` → :class:`Fault` (:class:`ConfigError` if malformed)."""
    m = _SPEC.fullmatch(text.strip())
    if m is None:
        raise ConfigError(f"fault {text!r}: write KIND[:TARGET]@ONSET[+DURATION][*MAGNITUDE], e.g. imu_bias@8+5*0.02")

    def num(key):
        v = m.group(key)
        if v is None:
            return None
        try:
            return float(v)
        except ValueError:
            raise ConfigError(f"fault {text!r}: {key} {v!r} is not a number") from None

    duration = num("duration")
    return Fault(m.group("kind"), num("onset"), math.inf if duration is None else duration, num("magnitude"),
                 target_index(m.group("kind"), m.group("target")))


def target_index(kind: str, target) -> int | None:
    """A fault's target as its index: a number, or one of the kind's ``target_names`` (``driver``)."""
    if target is None or isinstance(target, int):
        return target
    if str(target).isdigit():
        return int(target)
    if kind not in KINDS:
        raise ConfigError(f"fault kind {kind!r} is not one of {', '.join(sorted(KINDS))}")
    names = KINDS[kind].target_names
    if target not in names:
        raise ConfigError(f"fault {kind}: target {target!r} is not one of {', '.join(names) or 'its numbered targets'}")
    return names.index(target)


def as_faults(faults) -> tuple[Fault, ...]:
    """Faults given as :class:`Fault` objects or their ``[[sim.fault]]`` tables, as objects."""
    return tuple(f if isinstance(f, Fault) else faults_from_tables([f], "fault")[0] for f in faults)


def check_faults_for(faults, bus: str | None, loop_test: bool = True, realtime: bool | None = None):
    """``faults``, if the run can inject them: device and bus faults need the simulated bus they live
    on, the scripted operator's and node kills a loop test (``loop_test``: not ``rov-hil sim``), a load
    on the vehicle computer a run on wall clocks (``realtime``; None: the caller does not run the
    vehicle computer, the launcher checks it)."""
    faults = as_faults(faults)
    for f in faults:
        if f.spec.acts_on == "can" and bus != "can":
            raise ConfigError(f"fault {f.label()}: a fault of the DroneCAN bus or its devices needs the simulated "
                              "CAN bus (rov-hil sil --bus can)")
        if f.spec.acts_on in ("operator", "node") and not loop_test:
            raise ConfigError(f"fault {f.label()}: acts on the loop test's {f.spec.acts_on} (use rov-hil sil)")
        if f.spec.acts_on == "computer" and realtime is False:
            raise ConfigError(f"fault {f.label()}: a load on the vehicle computer needs rov-hil sil --realtime "
                              "(in lockstep, or in one process, it would only slow the wall clock)")
    return faults


def needs_operator_script(faults, operator_link: bool = False) -> bool:
    """Whether the faults need the loop test's scripted operator: those acting on it always, a leak
    (whose failsafe is the mode machine's) unless an operator link (``--gcs``) is in the run."""
    return any(f.spec.acts_on == "operator" or (f.spec.acts_on == "vehicle" and not operator_link)
               for f in as_faults(faults))


def check_node_kill(fault: Fault, *, realtime: bool, bus: str | None, one_process: bool, gcs: bool) -> None:
    """A node kill needs that node in the run, and real time: the kill comes at a wall-clock onset
    (a lockstep run's time would stop with a dead driver, which carries its ticks)."""
    node = fault.spec.target_names[fault.index]
    if not realtime:
        raise ConfigError(f"fault {fault.label()}: a node kill needs --realtime (it is timed on the wall clock)")
    if node == "driver" and (not bus or one_process):
        raise ConfigError(f"fault {fault.label()}: the driver node runs only with --bus can|mavlink "
                          "(without --one-process)")
    if node == "link" and not gcs:
        raise ConfigError(f"fault {fault.label()}: the link node runs only with --gcs URL")


def faults_from_tables(entries, label: str) -> tuple[Fault, ...]:
    """The ``[[sim.fault]]`` tables of a config, checked (unknown keys refused)."""
    from rov_hil.config import Section  # noqa: PLC0415

    if not isinstance(entries, list):
        raise ConfigError(f"{label}: sim.fault must be an array of tables ([[sim.fault]]), got {entries!r}")
    out = []
    for i, entry in enumerate(entries):
        s = Section(entry, f"sim.fault[{i}]", label)
        kind = s.string("kind")
        fault = Fault(kind, s.number("onset_s", lo=0.0),
                      s.number("duration_s", lo=0.0, strict_lo=True) if s.has("duration_s") else math.inf,
                      s.number("magnitude") if s.has("magnitude") else None,
                      (target_index(kind, s.raw("target")) if isinstance(s.raw("target"), str)
                       else s.integer("target", lo=0)) if s.has("target") else None)
        s.check_keys()
        out.append(fault)
    return tuple(out)


@dataclass
class FaultSchedule:
    """The faults of one run, asked on simulated time by the parts of the simulator they act on.

    Parameters
    ----------
    faults : sequence of Fault
    seed : int
        Seeds the faults' own random draws (extra noise, sample loss: one stream; CAN frame loss: one
        per direction), spawned apart from every other stream of the simulator.
    """

    faults: tuple[Fault, ...] = ()
    seed: int = 0
    applied: dict = field(default_factory=dict)  # kind → samples / ticks it changed
    _rng: np.random.Generator | None = None
    _bus_rngs: dict = field(default_factory=dict)  # direction → the frame losses' own stream
    _held: dict = field(default_factory=dict)  # (kind, index) → the value a stuck / frozen target holds
    _glitched: set = field(default_factory=set)  # glitches that have fired
    _delayed: list = field(default_factory=list)  # transport: samples held back by a delay

    def __post_init__(self):
        self.faults = tuple(self.faults)
        self._by_layer = {}
        for f in self.faults:
            self._by_layer.setdefault(f.spec.acts_on, []).append(f)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def on(self, layer: str) -> bool:
        """Whether any fault acts on ``layer`` at all (a cheap test before the per-tick work)."""
        return layer in self._by_layer

    def _count(self, kind: str, n: int = 1) -> None:
        self.applied[kind] = self.applied.get(kind, 0) + n

    def _random(self) -> np.random.Generator:
        if self._rng is None:
            self._rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0x0FA017]))
        return self._rng

    def add(self, fault: Fault) -> None:
        """Schedule one more fault."""
        self.faults = (*self.faults, fault)
        self._by_layer.setdefault(fault.spec.acts_on, []).append(fault)

    # --- thrusters -----------------------------------------------------------------------------
    def thruster_outputs(self, t: float, outputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """What the thrusters are driven with at ``t``, and their thrust factors (1 = healthy).

        ``outputs`` are the ESCs' normalized outputs. A stuck thruster holds the output of its onset;
        dead, weak and reversed ones scale the thrust.
        """
        factors = np.ones(len(outputs))
        if "thrusters" not in self._by_layer:
            return outputs, factors
        outputs = np.array(outputs, dtype=float)
        for f in self._by_layer["thrusters"]:
            i = f.index
            if not f.active(t):
                continue
            self._count(f.kind)
            if f.kind == "thruster_stuck":
                outputs[i] = self._held.setdefault((f.kind, i, f.onset_s), float(outputs[i]))
            else:
                factors[i] *= f.size
        return outputs, factors

    def reported_failed(self, t: float) -> int:
        """Bit mask of thrusters whose ESC reports a failure at ``t`` (a dead thruster's)."""
        mask = 0
        for f in self._by_layer.get("thrusters", ()):
            if f.kind == "thruster_dead" and f.active(t):
                mask |= 1 << f.index
        return mask

    def silent_escs(self, t: float) -> dict[int, bool]:
        """ESCs a fault concerns, and whether each is silent at ``t`` (the simulated CAN bus asks)."""
        out: dict[int, bool] = {}
        for f in self._by_layer.get("can", ()):
            if f.kind == "esc_silent":
                out[f.index] = out.get(f.index, False) or f.active(t)
        return out

    def on_bus(self) -> bool:
        """Whether any fault acts on the simulated CAN bus itself (frame loss, bus-off)."""
        return any(f.kind in BUS_KINDS for f in self._by_layer.get("can", ()))

    def can_frames_lost(self, t: float, n: int, to_host: bool) -> np.ndarray | None:
        """Which of ``n`` frames put on the simulated CAN bus at ``t`` never arrive (None: all arrive).

        A bus-off eats every frame; frame loss each one with its probability, drawn only while such
        a fault is active (a run without one draws nothing), from a stream of its own per direction
        (``to_host``: the devices' frames; else the host's). Each direction's frames come in an
        order lockstep makes the same every run, but how the host's frames split over the
        simulator's reads, and so how the two directions' draws interleave, depends on the wall
        clock: one stream for both lost other frames in each run.
        """
        active = [f for f in self._by_layer.get("can", ()) if f.kind in BUS_KINDS and f.active(t)]
        if not active or n <= 0:
            return None
        if any(f.kind == "can_bus_off" for f in active):
            self._count("can_bus_off", n)
            return np.ones(n, dtype=bool)
        p = max(f.size for f in active)  # overlapping losses: the worst of them, as zenoh_loss
        rng = self._bus_rngs.get(to_host)
        if rng is None:
            rng = self._bus_rngs[to_host] = np.random.default_rng(
                np.random.SeedSequence([self.seed, 0x0FA017, 1 + int(to_host)]))
        lost = rng.random(n) < p
        self._count("can_frame_loss", int(lost.sum()))
        return lost

    def wet_probes(self, t: float) -> dict[int, bool]:
        """Leak probes a fault concerns, and whether each is wet at ``t``."""
        out: dict[int, bool] = {}
        for f in self._by_layer.get("vehicle", ()):
            out[f.index] = out.get(f.index, False) or f.active(t)
        return out

    # --- sensors -------------------------------------------------------------------------------
    def sensor_sample(self, sensor: str, t: float, values: np.ndarray) -> np.ndarray | None:
        """The sensor's values at sample time ``t`` after its faults (None: no sample).

        ``values`` is the clean measurement: the arm's six joint angles (before quantization), the
        IMU's gyro and accelerometer (six; bias, glitch and noise act on the gyro, a freeze on both)
        or the depth as a 1-vector.
        """
        faults = self._by_layer.get(sensor)
        if not faults:
            return values
        out = np.array(values, dtype=float)
        for f in faults:
            effect = f.kind.split("_", 1)[1]
            if effect == "glitch":
                key = (f.kind, f.index, f.onset_s)
                if t >= f.onset_s and key not in self._glitched:
                    self._glitched.add(key)
                    out[f.index] += f.size
                    self._count(f.kind)
                continue
            if not f.active(t):
                continue
            self._count(f.kind)
            if effect == "dropout":
                return None
            if effect == "freeze":
                out = self._held.setdefault((f.kind, f.onset_s), self._held.get((sensor, "last"), out)).copy()
            elif effect == "bias":
                out[f.index] += f.size
            elif effect == "noise":
                part = slice(0, 3) if sensor == "imu" else slice(None)
                out[part] = out[part] + self._random().normal(0.0, f.size, out[part].shape)
        self._held[(sensor, "last")] = out.copy()
        return out

    # --- transport -----------------------------------------------------------------------------
    def transport(self, t: float, samples: list) -> list:
        """The sensor samples that reach the vehicle computer by ``t``: lost and delayed ones held back."""
        faults = self._by_layer.get("transport")
        if not faults:
            return samples
        out = []
        for p in samples:
            lost = delayed = 0.0
            for f in faults:
                if f.active(p.t_sample):
                    if f.kind == "zenoh_loss":
                        lost = max(lost, f.size)
                    else:
                        delayed = max(delayed, f.size)
            if lost and self._random().random() < lost:
                self._count("zenoh_loss")
                continue
            if delayed:
                self._count("zenoh_delay")
                self._delayed.append((p.t_publish + delayed, p))
            else:
                out.append(p)
        due = [p for tp, p in self._delayed if tp <= t + 1e-12]
        self._delayed = [(tp, p) for tp, p in self._delayed if tp > t + 1e-12]
        return due + out

    # --- the scripted operator (loop tests) ----------------------------------------------------
    def operator_silent(self, t: float) -> tuple[bool, bool]:
        """Whether the scripted operator's (heartbeats, sticks) are cut at ``t``: a lost GCS link cuts
        both, a lost pilot input only the sticks (:mod:`firmware_sim.operator_script`)."""
        heartbeat = sticks = False
        for f in self._by_layer.get("operator", ()):
            if f.active(t):
                sticks = True
                heartbeat = heartbeat or f.kind == "gcs_loss"
        return heartbeat, sticks
