"""A ground station in the live control loop: the operator core, its link, a real-time runner.

Two pieces, for a ground station flying the in-process simulated vehicle:

- :func:`make_operator_session` — a core with a mode machine wrapped with the MAVLink operator link
  (:class:`drivers.mavlink.operator_session.OperatorSession`), serving the parameter table
  :func:`operator_parameters` (failsafe settings and the live controller gains). A loop that calls
  ``core.update`` each tick (the control node) takes the session in the core's place.
- :class:`RealtimeGcsRun` / :func:`run_realtime_with_gcs` — the session and the in-process simulated
  vehicle in the control node's loop (:class:`~rov_hil.runtime.node.ControlNode`) on a
  :class:`~rov_hil.runtime.clock.WallClock` (absolute deadlines), bounded in time, stoppable,
  recording the true pose, the commands, the mode and the arming per tick.

The core never imports ``drivers`` statically (``tests/unit/test_layering.py``): the link
is loaded by name when a session is made, the CLI-level plugin pattern of
:mod:`rov_hil_app.hardware`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from rov_hil import __version__
from rov_hil.config import VehicleConfig
from rov_hil.errors import ConfigError

_NO_STICKS = np.full(4, np.nan)


# --- the core and its parameter table ---------------------------------------------------------
def operator_parameters(core) -> list:
    """The parameter table served over MAVLink: the supervisor's settings + the controller gains.

    A PARAM_SET of a gain calls the controller's ``set_gains`` at once (its state is kept); the
    ranges of :mod:`rov_hil.control.parameters` are enforced by the link.
    """
    from rov_hil.control.parameters import TABLES, controller_parameters  # noqa: PLC0415
    from rov_hil.supervisor import mode_parameters  # noqa: PLC0415

    if core.modes is None:
        raise ConfigError("operator parameters need a control core with a mode machine (core.modes is None)")
    table = mode_parameters(core.modes)
    if getattr(core.controller, "name", None) in TABLES:
        table += controller_parameters(core.controller)
    return table


def make_operator_session(core, gcs_url: str | None = None, operator_config: str = "default",
                          wall_clock: Callable[[], float] | None = None):
    """Wrap ``core`` with an opened operator link on ``gcs_url``; returns the ``OperatorSession``.

    Parameters
    ----------
    core : ControlCore
        With a mode machine (:func:`rov_hil.runtime.assembly.build_core` with an operator config, as a node config with
        ``control.operator``). A core without one gets the mode machine of ``operator_config``
        installed (AUTO then holds the pose of mode entry unless the core has a
        ``trajectory_factory``).
    gcs_url : str, optional
        pymavlink-style connection string (``udpin:127.0.0.1:14550``, ``udpout:HOST:PORT``,
        ``tcpin:...``); None: ``[operator] url`` of the config.
    operator_config : str or path
        ``[operator]`` (ids, signing key file, rates) of this config is used for the link.
    wall_clock : callable() -> float, optional
        [s] Unix time for MAVLink 2 signing timestamps (default ``time.time``).

    Raises
    ------
    ConfigError
        Bad operator settings or URL (broadcast and multicast refused). ``OSError`` if the
        address cannot be bound.
    """
    if core.modes is None:
        from rov_hil.supervisor import ModeMachine, load_operator_config  # noqa: PLC0415

        core.modes = ModeMachine.from_config(load_operator_config(operator_config))
    from drivers.mavlink import operator_link as link_mod  # noqa: PLC0415
    from drivers.mavlink import operator_session as session_mod  # noqa: PLC0415
    settings = link_mod.load_link_settings(operator_config, url=gcs_url)
    kw: dict[str, Any] = {} if wall_clock is None else {"wall_clock": wall_clock}
    link = link_mod.OperatorLink(settings, parameters=operator_parameters(core), software_version=__version__, **kw)
    return session_mod.OperatorSession(core, link).open()


# --- the real-time in-process runner ------------------------------------------------------------
@dataclass
class GcsRunResult:
    """Time series of a real-time run with a ground station, one row per tick.

    Attributes
    ----------
    t : (N,) array
        [s] tick time (its deadline; 0 at the first deadline).
    eta : (N, 6) array
        [m, rad] true pose at the tick (before the tick's command is applied).
    normalized : (N, n) array
        [-] thruster commands −1..1 (zero when not armed).
    force : (N, n) array
        [N] allocated thruster forces.
    tau : (N, 6) array
        [N, N·m] body wrench the core asked for.
    armed : (N,) int array
        [-] ``ThrusterCommand.armed``: thrust allowed this tick.
    mode : (N,) int array
        [-] ArduSub custom-mode number after the tick.
    failsafe : (N,) int array
        [-] failsafe bits (``rov_hil.supervisor.Failsafe``).
    requests : (N,) int array
        [-] operator requests the link delivered to this tick.
    lateness : (N,) array
        [s] how late the tick started after its deadline.
    gcs_heartbeat_t : (N,) array
        [s] tick time at which the newest allow-listed GCS heartbeat arrived (NaN: none yet).
    sticks : (N, 4) array
        [-] the newest operator stick input of the tick, x y z r (NaN: none arrived).
    events : list of (t, str)
        The core's events (mode changes, failsafes, denials).
    """

    t: np.ndarray
    eta: np.ndarray
    normalized: np.ndarray
    force: np.ndarray
    tau: np.ndarray
    armed: np.ndarray
    mode: np.ndarray
    failsafe: np.ndarray
    requests: np.ndarray
    lateness: np.ndarray
    gcs_heartbeat_t: np.ndarray
    sticks: np.ndarray
    events: list = field(default_factory=list)
    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    stop_reason: str = ""
    link_drops: dict = field(default_factory=dict)
    link_stats: dict = field(default_factory=dict)


class _KeepingUp:
    """The in-process vehicle, integrated up to the wall clock's time after a late tick.

    The control node's clock never runs catch-up ticks (it skips deadlines); this write integrates
    the plant from where it stopped to the end of the tick's period, at most ``max_steps`` periods,
    so simulated time keeps up with the wall clock.
    """

    def __init__(self, hardware, max_steps: int):
        self.hardware = hardware
        self.max_steps = max(1, int(max_steps))
        self._t_end: float | None = None  # [s] where the plant's integration stopped

    def __getattr__(self, name):  # configure, activate, read, deactivate, shutdown, fault injection
        if name == "hardware":
            raise AttributeError(name)
        return getattr(self.hardware, name)

    def write(self, t: float, dt: float, command) -> None:
        span = dt if self._t_end is None else min(max(t + dt - self._t_end, dt), self.max_steps * dt)
        self.hardware.write(t, span, command)
        self._t_end = t + dt


class RealtimeGcsRun:
    """The operator session and the in-process simulated vehicle in the control node's loop.

    ``read → session.update → write`` once per period on absolute deadlines
    (:class:`~rov_hil.runtime.node.ControlNode` on a :class:`~rov_hil.runtime.clock.WallClock`). A
    late tick does not cause catch-up ticks (the clock skips); the plant then integrates the skipped
    time with the tick's command, so simulated time keeps up with the wall clock (at most
    ``max_plant_step`` periods per tick).

    Parameters
    ----------
    vehicle : VehicleConfig
    gcs_url : str
        Where the operator link listens or sends (``udpin:127.0.0.1:14550`` …).
    seed : int
        Seeds the simulated vehicle (model error, disturbance, sensor noise).
    controller : {"asmc", "smc", "pid"}
    scenario : str
        What AUTO follows from mode entry (``rov_hil.control.reference.make_reference``).
    estimator : str
        ``"truth"`` (the simulator's truth, no sensors) or a filter of
        Kalman filter of :func:`rov_hil.estimation.make_estimator` (with the simulated sensors).
    operator_config : str or path
        Modes, failsafes and link settings (``config/operator/<name>.toml``).
    conditions : str
        Simulation conditions (``config/sim/<name>.toml``).
    rate_hz : float, optional
        Control rate (default the vehicle's).
    max_plant_step : int
        Most periods the plant integrates in one tick after the loop was late.
    """

    def __init__(self, vehicle: VehicleConfig, gcs_url: str, *, seed: int = 0, controller: str = "asmc",
                 scenario: str = "station-keeping", estimator: str = "truth", operator_config: str = "default",
                 conditions: str = "paper", rate_hz: float | None = None, adaptation_sign: int = +1,
                 max_plant_step: int = 10):
        from rov_hil.runtime.assembly import CoreSpec, build_core  # noqa: PLC0415
        from rov_hil_app.hardware import load_backend  # noqa: PLC0415

        self.vehicle = vehicle
        self.rate_hz = float(rate_hz or vehicle.control_rate_hz)
        if not self.rate_hz > 0:
            raise ConfigError(f"control rate {self.rate_hz!r} Hz must be > 0")
        self.dt = 1.0 / self.rate_hz
        self.max_plant_step = max(1, int(max_plant_step))
        sensors = None if estimator == "truth" else "default"
        self.hardware = load_backend("inprocess")(vehicle, conditions=conditions, seed=seed, sensors=sensors)
        core = build_core(CoreSpec(controller=controller, adaptation_sign=adaptation_sign, scenario=scenario,
                                   estimator=estimator, operator=operator_config, truth_stale_s=10 * self.dt), vehicle)
        self.session = make_operator_session(core, gcs_url, operator_config)
        self.core = core
        self._lock = threading.Lock()
        self._rows: list[tuple] = []
        self._events: list[tuple[float, str]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._clock: Any = None  # the wall clock of the running loop
        self._node: Any = None  # its ControlNode
        self.stop_reason = ""

    # --- lifecycle ---------------------------------------------------------------------------
    @property
    def link(self):
        """The operator link (``local_address``, ``drops``, ``stats``, ``parameters``)."""
        return self.session.link

    def __enter__(self) -> "RealtimeGcsRun":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the loop (if running), neutral thrusters, close the link. Idempotent."""
        self.stop(raise_error=False)
        self.hardware.deactivate()
        self.session.close()

    def stop(self, timeout: float = 5.0, raise_error: bool = True) -> None:
        """Ask the loop to stop and wait for its thread (bounded); re-raise an error of the loop."""
        self._stop.set()
        if self._node is not None:
            self._node.request_stop()
        if self._thread is not None:
            self._thread.join(timeout)
            if self._thread.is_alive():
                raise TimeoutError(f"control loop thread did not stop within {timeout} s")
            self._thread = None
        if raise_error:
            self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            err, self._error = self._error, None
            raise RuntimeError(f"control loop failed: {err!r}") from err

    # --- running -----------------------------------------------------------------------------
    def run(self, duration: float, stop: threading.Event | None = None,
            on_tick: Callable[[object], None] | None = None) -> GcsRunResult:
        """Run in the calling thread for ``duration`` [s] of wall time, or until stopped.

        ``stop`` (or :meth:`stop` from another thread) ends the run after the current tick;
        ``on_tick(out)`` is called with each tick's ``TickOutput``.
        """
        from rov_hil.runtime.clock import WallClock  # noqa: PLC0415
        from rov_hil.runtime.node import ControlNode  # noqa: PLC0415

        if not np.isfinite(duration) or duration <= 0:
            raise ConfigError(f"duration {duration!r} s must be a finite number > 0")
        n_ticks = int(np.ceil(duration * self.rate_hz))
        epoch = time.monotonic_ns() + 2_000_000  # t = 0 a moment from now
        clock = WallClock(self.dt, epoch_ns=epoch)
        self._clock = clock

        def record(tick, inputs, out):
            if stop is not None and stop.is_set():
                node.request_stop()  # after this tick
            poll = self.session.last_poll
            row = (tick.t, inputs.truth.eta.copy(), np.asarray(out.command.normalized, dtype=float).copy(),
                   np.asarray(out.command.force, dtype=float).copy(), np.asarray(out.status.tau, dtype=float).copy(),
                   int(out.command.armed), int(out.status.mode), int(out.status.failsafe),
                   0 if poll is None else len(poll.requests), max(0.0, tick.lateness),
                   np.nan if poll is None or poll.gcs_heartbeat_t is None else poll.gcs_heartbeat_t,
                   np.asarray(poll.inputs[-1].axes, dtype=float).copy() if poll is not None and poll.inputs else _NO_STICKS)
            with self._lock:
                self._rows.append(row)
                self._events.extend((tick.t, e) for e in out.events)
            if on_tick is not None:
                on_tick(out)

        node = ControlNode(self.session, _KeepingUp(self.hardware, self.max_plant_step), period=self.dt,
                           vehicle_id="sim", max_ticks=n_ticks, on_update=record)
        self._node = node
        if self._stop.is_set() or (stop is not None and stop.is_set()):
            node.request_stop()
        node.configure()
        try:
            node.activate()
            report = node.run(clock, start_at_ns=epoch)
        finally:
            node.shutdown()
        self.stop_reason = {"ticks": "duration", "stop_requested": "stopped"}.get(report.stop_reason,
                                                                                  report.stop_reason)
        return self.result()

    def start(self, duration: float) -> "RealtimeGcsRun":
        """Run in a background thread (for tests and embedding); see :meth:`wait_for`, :meth:`stop`."""
        if self._thread is not None:
            raise RuntimeError("already running")
        self._stop.clear()

        def target():
            try:
                self.run(duration)
            except BaseException as exc:  # noqa: BLE001 — handed to the caller by stop()/wait_for()
                self._error = exc

        self._thread = threading.Thread(target=target, name="control-loop", daemon=True)
        self._thread.start()
        return self

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait_for(self, pred: Callable[["RealtimeGcsRun"], bool], timeout: float, poll: float = 0.005) -> bool:
        """Wait (bounded by ``timeout`` [s]) until ``pred(self)`` holds; False on timeout or loop end."""
        deadline = time.monotonic() + timeout
        while True:
            self._raise()
            if pred(self):
                return True
            if time.monotonic() >= deadline or (self._thread is not None and not self._thread.is_alive()):
                self._raise()
                return bool(pred(self))
            time.sleep(poll)

    def sleep(self, seconds: float) -> None:
        """Let the loop run for ``seconds`` of wall time (re-raises a loop error)."""
        self.wait_for(lambda r: False, seconds)

    # --- what was recorded --------------------------------------------------------------------
    @property
    def ticks(self) -> int:
        with self._lock:
            return len(self._rows)

    @property
    def latest(self) -> tuple | None:
        """The last row: (t, eta, normalized, force, tau, armed, mode, failsafe, requests, lateness,
        gcs_heartbeat_t, sticks); the columns of :class:`GcsRunResult`."""
        with self._lock:
            return self._rows[-1] if self._rows else None

    def events(self) -> list[tuple[float, str]]:
        with self._lock:
            return list(self._events)

    def result(self) -> GcsRunResult:
        """The time series so far (a copy)."""
        with self._lock:
            rows = list(self._rows)
            events = list(self._events)
        n = self.vehicle.thrusters.count

        def col(i, width=None, dtype=float):
            if not rows:
                return np.zeros((0,) if width is None else (0, width), dtype=dtype)
            return np.array([r[i] for r in rows], dtype=dtype)

        clock = self._clock
        return GcsRunResult(
            t=col(0), eta=col(1, 6), normalized=col(2, n), force=col(3, n), tau=col(4, 6),
            armed=col(5, dtype=int), mode=col(6, dtype=int), failsafe=col(7, dtype=int), requests=col(8, dtype=int),
            lateness=col(9), gcs_heartbeat_t=col(10), sticks=col(11, 4), events=events, ticks=len(rows),
            overruns=0 if clock is None else clock.overruns, skipped=0 if clock is None else clock.skipped,
            stop_reason=self.stop_reason, link_drops=dict(self.link.drops), link_stats=dict(self.link.stats))


def run_realtime_with_gcs(vehicle: VehicleConfig, gcs_url: str, duration: float, seed: int = 0, *,
                          stop: threading.Event | None = None, on_tick: Callable | None = None,
                          **options) -> GcsRunResult:
    """Fly the in-process simulated vehicle from a ground station in real time for ``duration`` [s].

    The vehicle starts disarmed in the operator config's initial mode; only the GCS arms it.
    ``options`` are those of :class:`RealtimeGcsRun` (controller, scenario, estimator,
    operator_config, conditions, rate_hz). Blocks the calling thread; ``stop`` ends it early.
    The thrusters are neutral and the link is closed on return, also on an error.
    """
    with RealtimeGcsRun(vehicle, gcs_url, seed=seed, **options) as run:
        return run.run(duration, stop=stop, on_tick=on_tick)
