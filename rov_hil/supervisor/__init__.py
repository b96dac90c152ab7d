"""The supervisor: operator modes, arming, failsafes and setpoint shaping, a pure state machine with time
passed in.

Each control tick the core calls :func:`step` (or :meth:`ModeMachine.update`) with a
:class:`TickInputs` and gets back a :class:`ModeDecision`: armed or not, the active mode, whether the
tick is open loop (operator wrench, no feedback), closed loop (a pose reference on the held axes) or
off (disarmed: zero thrust), and the events of the tick. Nothing here does I/O or reads a clock.

Modes carry ArduSub's ``custom_mode`` numbers so a ground station shows them by name:

=========  ==  =============================================================================
MANUAL     19  sticks → body wrench scaled by ``max_force_N`` / ``max_moment_Nm``, no feedback
STABILIZE   0  roll/pitch levelled, heading held (yaw stick moves the heading setpoint),
               X, Y, Z open loop from the sticks
ALT_HOLD    2  STABILIZE plus depth held (z stick moves the depth setpoint)
POSHOLD    16  all six axes held; sticks move the setpoint smoothly (rate and accel limited)
GUIDED      4  external pose setpoint (MAVLink SET_POSITION_TARGET_LOCAL_NED or Zenoh), shaped
AUTO        3  scenario trajectory (the core's reference generator, started at mode entry)
SURFACE     9  controlled ascent to ``surface_z_m`` at ``surface_rate_m_s``, position held
=========  ==  =============================================================================

Setpoint shaping. Every held axis keeps a setpoint position ``p`` and velocity ``v``. An axis that is
not held tracks the estimate (``p = η``, ``v = η̇``), so a mode switch or arming starts the new
reference exactly where the vehicle is and moves as fast as it moves: no reference step, no thrust
step from the reference. A stick commands a setpoint *velocity*; ``v`` follows it with the
acceleration limit, ``p`` integrates ``v``, and while a stick is deflected ``p`` is kept within a
leash of the estimate. When a stick group returns to centre, ``p`` and ``v`` are captured from the
estimate (where the vehicle is, moving as it moves) and ``v`` brakes to zero at the ``brake_*``
deceleration: the vehicle stops where it was released plus the stopping distance v²/(2 a_brake)
(2.25 cm from 0.3 m/s at 2 m/s²) and never goes back to where it was before the move (the bounce-back on
stick release that ArduSub users report).

Failsafes (bits in :class:`Failsafe`, published in ``ControlStatus.failsafe``), each with a timeout
and an :class:`Action`; defaults modelled on ArduSub (FS_GCS 5 s, FS_PILOT_INPUT 3 s):

- GCS: no heartbeat from an allow-listed GCS for ``timeout_s`` (armed only once a GCS was seen,
  as ArduSub does: a vehicle driven only by the local CLI has no GCS to lose);
- PILOT_INPUT: armed in a manual mode (MANUAL, STABILIZE, ALT_HOLD, POSHOLD) and no operator input
  for ``timeout_s``; the sticks are forced to neutral while it lasts whatever the action;
- ESTIMATOR: estimate bad (``Estimate.health == 2``) for ``timeout_s`` (a degraded estimate, coasting
  on its prediction, is still flown on);
- THRUSTER: a thruster unhealthy for ``timeout_s`` (the allocator already drops its column);
- OVERRUN: ``overrun_streak`` consecutive late ticks ≥ ``streak_ticks``;
- LEAK: the leak detector (``LeakStatus``) reported water, ArduSub's FS_LEAK_ENABLE (warn, or
  enter SURFACE and stay armed). It fires on the first wet reading and is latched: it stays set
  when the probe dries (the water is still in the hull) until the failsafe is disabled
  (``none`` / FS_LEAK_ENABLE = 0). A silent or absent detector is not a leak. While it holds the
  vehicle in SURFACE, another failsafe's hold-mode action does not stop the ascent.

An action runs once on the rising edge of its bit and only while armed; the bit stays set while the
condition lasts. A mode change forced by a failsafe to a mode that needs the estimate while the
estimate is bad becomes a disarm. Arming is refused while the estimate is not ok, while a
failsafe whose action is not ``none``/``warn`` is active, while the sticks are off centre, from a
source that is not allow-listed, and in a mode outside ``arming_modes``.

Modules: :mod:`~rov_hil.supervisor.types` (modes, failsafe bits, actions, tick inputs and decisions),
:mod:`~rov_hil.supervisor.config` (settings and their loading), :mod:`~rov_hil.supervisor.arming`
(request checks), :mod:`~rov_hil.supervisor.failsafe` (which failsafes hold),
:mod:`~rov_hil.supervisor.setpoint` (shaping), :mod:`~rov_hil.supervisor.machine` (the step and
:class:`ModeMachine`), :mod:`~rov_hil.supervisor.parameters` (the live parameter table).
"""

from rov_hil.supervisor.arming import check_request
from rov_hil.supervisor.config import (
    FailsafeRule,
    FailsafeSettings,
    LeakRule,
    ModeSettings,
    OperatorConfig,
    OverrunRule,
    load_operator_config,
    mode_settings_from,
)
from rov_hil.supervisor.machine import ModeMachine, initial_state, step
from rov_hil.supervisor.parameters import mode_parameters
from rov_hil.supervisor.setpoint import approach_velocity, open_loop_wrench, rate_limited_step, shape_sticks
from rov_hil.supervisor.types import (
    ALLOWED_ACTIONS,
    CLOSED_LOOP,
    FAILSAFE_ORDER,
    HELD_AXES,
    LEAK_ENABLE_CODES,
    NEEDS_ESTIMATE,
    OFF,
    OPEN_LOOP,
    Action,
    Failsafe,
    Mode,
    ModeDecision,
    ModeState,
    TickInputs,
)

__all__ = [
    "ALLOWED_ACTIONS", "CLOSED_LOOP", "FAILSAFE_ORDER", "HELD_AXES", "NEEDS_ESTIMATE", "OFF", "OPEN_LOOP",
    "Action", "Failsafe", "FailsafeRule", "FailsafeSettings", "LEAK_ENABLE_CODES", "LeakRule", "Mode", "ModeDecision", "ModeMachine",
    "ModeSettings", "ModeState", "OperatorConfig", "OverrunRule", "TickInputs", "approach_velocity",
    "check_request", "initial_state", "load_operator_config", "mode_parameters", "mode_settings_from",
    "open_loop_wrench", "rate_limited_step", "shape_sticks", "step",
]
