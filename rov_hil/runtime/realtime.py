"""Optional real-time niceties for the loop thread: SCHED_FIFO priority, CPU pinning, locked memory.

Each is asked for in the config (``[runtime.realtime]``) and applied where the operating system permits
(Linux, with ``CAP_SYS_NICE`` / ``CAP_IPC_LOCK`` or an rtprio/memlock limit, as on a vehicle computer
set up for it). Nothing here raises at run time: what could not be applied is listed in the
:class:`RealtimeReport` with the reason, for the node to log and put in ``summary.json``.

Scheduling and affinity are per thread on Linux: :func:`apply_realtime` changes the thread that
calls it, so the loop calls it from its own thread before the first tick. Without a process-wide
priority, Zenoh's threads, the flight recorder and the interpreter's other threads keep normal
priority; the loop, which sleeps between ticks, never starves them.

:func:`apply_process` is the process-wide counterpart: called first thing in a node process, before
Zenoh or the recorder start a thread, it confines every thread to the given CPUs and gives every thread
a SCHED_FIFO priority (new threads inherit their creator's affinity and scheduling). On a busy host
that is what keeps a late sample from stopping the loop: a Zenoh callback or the recorder that holds
the interpreter lock can no longer be preempted by ordinary work while the loop waits for the lock.
The loop thread and the recorder's writer then set their own levels. The node configs use three:
Zenoh's I/O threads (the process level) above the loop, so a sample reaches the mailbox and a
command leaves without waiting for a tick to end; the flight recorder below it, so a chunk flush
never delays a tick (``docs/deployment.md`` has the measurements). The loop test also gives the
control node and the simulated vehicle one CPU each: on a small host the simulator's integration
otherwise competes for the CPU on which the control node's tick should wake.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import logging
import os
from dataclasses import dataclass
from pathlib import Path

from rov_hil.config import Section
from rov_hil.errors import ConfigError

log = logging.getLogger(__name__)

_MCL_CURRENT = 1


@dataclass(frozen=True)
class RealtimeSettings:
    """What to ask of the operating system.

    Attributes
    ----------
    fifo_priority : int, optional
        SCHED_FIFO priority 1..99 of the loop thread (None: normal scheduling).
    cpus : tuple of int, optional
        CPUs the loop thread may run on (None: any).
    lock_memory : bool
        ``mlockall(MCL_CURRENT)`` when the loop starts: what the process has mapped by then (code,
        interpreter, buffers) is never paged out. Not ``MCL_FUTURE``: with it, any mapping a thread
        makes later (a library's work buffer) is faulted in whole at once while that thread holds
        the interpreter lock, which stalled the first control ticks by 20-60 ms.
    """

    fifo_priority: int | None = None
    cpus: tuple[int, ...] | None = None
    lock_memory: bool = False

    def __post_init__(self):
        p = self.fifo_priority
        if p is not None and (isinstance(p, bool) or not isinstance(p, int) or not 1 <= p <= 99):
            raise ConfigError(f"runtime.realtime.fifo_priority {self.fifo_priority!r} must be an integer 1..99")
        if self.cpus is not None:
            cpus = tuple(self.cpus)
            if not cpus or not all(isinstance(c, int) and c >= 0 for c in cpus):
                raise ConfigError(f"runtime.realtime.cpus {self.cpus!r} must be a non-empty list of CPU numbers ≥ 0")
            object.__setattr__(self, "cpus", cpus)

    @property
    def requested(self) -> bool:
        return self.fifo_priority is not None or self.cpus is not None or self.lock_memory

    @classmethod
    def from_section(cls, section: Section) -> "RealtimeSettings":
        """Read ``fifo_priority``, ``cpus`` and ``lock_memory`` (all optional)."""
        section.check_keys({"fifo_priority", "cpus", "lock_memory"})
        prio = section.raw("fifo_priority", None)
        cpus = section.raw("cpus", None)
        if cpus is not None and not isinstance(cpus, list):
            raise ConfigError(f"{section.label}: {section.path}.cpus must be a list, got {cpus!r}")
        return cls(prio, None if cpus is None else tuple(cpus), section.boolean("lock_memory", False))


@dataclass(frozen=True)
class RtBudget:
    """The kernel's real-time budget: the SCHED_FIFO threads of a CPU may run ``runtime_us`` of
    every ``period_us`` (``sched_rt_runtime_us``, ``sched_rt_period_us``; −1 = unlimited)."""

    runtime_us: int
    period_us: int

    @property
    def share(self) -> float | None:
        """runtime / period, None when unlimited."""
        return self.runtime_us / self.period_us if self.runtime_us >= 0 and self.period_us > 0 else None

    def as_dict(self) -> dict:
        return {"runtime_us": self.runtime_us, "period_us": self.period_us, "share": self.share}

    def text(self) -> str:
        """The budget as the summaries print it."""
        if self.share is None:
            return "kernel real-time budget unlimited (a runaway real-time thread can hold its CPU)"
        return f"kernel real-time budget {100 * self.share:.0f} % of every {self.period_us / 1e6:g} s"


@dataclass(frozen=True)
class RealtimeReport:
    """What was applied, and what was refused with its reason.

    ``rt_budget`` is the kernel's real-time budget where a SCHED_FIFO priority was granted
    (:func:`kernel_rt_budget`): past it the kernel stops every real-time thread of the CPU for the
    rest of the period, the loop's too.
    """

    applied: tuple[str, ...] = ()
    refused: tuple[str, ...] = ()
    rt_budget: RtBudget | None = None

    @property
    def ok(self) -> bool:
        return not self.refused

    def as_dict(self) -> dict:
        return {"applied": list(self.applied), "refused": list(self.refused),
                **({"rt_budget": self.rt_budget.as_dict()} if self.rt_budget is not None else {})}


def kernel_rt_budget(proc: str | Path = "/proc/sys/kernel") -> RtBudget | None:
    """The kernel's real-time budget (Linux), or None where it cannot be read."""
    try:
        return RtBudget(int(Path(proc, "sched_rt_runtime_us").read_text()),
                        int(Path(proc, "sched_rt_period_us").read_text()))
    except (OSError, ValueError):
        return None


class _OsApi:
    """The system calls used, in one place (tests substitute them)."""

    def __init__(self):
        self.sched_setscheduler = getattr(os, "sched_setscheduler", None)
        self.sched_setaffinity = getattr(os, "sched_setaffinity", None)
        self.sched_param = getattr(os, "sched_param", None)
        self.SCHED_FIFO = getattr(os, "SCHED_FIFO", None)
        self.rt_budget = kernel_rt_budget

    def mlockall(self, flags: int) -> None:
        name = ctypes.util.find_library("c")
        if name is None:
            raise OSError(errno.ENOSYS, "no C library to call mlockall")
        libc = ctypes.CDLL(name, use_errno=True)
        if libc.mlockall(flags) != 0:
            e = ctypes.get_errno()
            raise OSError(e, os.strerror(e))


def _reason(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.errno is not None:
        return f"{errno.errorcode.get(exc.errno, exc.errno)}: {exc.strerror}"
    return f"{type(exc).__name__}: {exc}"


def apply_process(cpus=(), fifo_priority: int | None = None, *, api: _OsApi | None = None) -> RealtimeReport:
    """Confine the calling thread, and every thread it starts later, to ``cpus`` and give them
    SCHED_FIFO ``fifo_priority``; never raises.

    Call it before any other thread exists (Zenoh's, the recorder's) to cover the whole process.
    Empty ``cpus`` and no priority change nothing and report nothing.
    """
    if not cpus and fifo_priority is None:
        return RealtimeReport()
    return apply_realtime(RealtimeSettings(fifo_priority, tuple(cpus) if cpus else None), api=api)


def apply_realtime(settings: RealtimeSettings, *, api: _OsApi | None = None) -> RealtimeReport:
    """Apply what ``settings`` asks to the calling thread; never raises for a refusal.

    Returns
    -------
    RealtimeReport
        ``applied`` and ``refused`` entries such as ``"SCHED_FIFO 80"`` or
        ``"SCHED_FIFO 80: EPERM: Operation not permitted"``.
    """
    api = api or _OsApi()
    applied: list[str] = []
    refused: list[str] = []
    budget = None
    if settings.cpus is not None:
        what = f"CPU affinity {list(settings.cpus)}"
        if api.sched_setaffinity is None:
            refused.append(f"{what}: not supported on this platform")
        else:
            try:
                api.sched_setaffinity(0, set(settings.cpus))
                applied.append(what)
            except (OSError, ValueError) as exc:
                refused.append(f"{what}: {_reason(exc)}")
    if settings.fifo_priority is not None:
        what = f"SCHED_FIFO {settings.fifo_priority}"
        if api.sched_setscheduler is None or api.SCHED_FIFO is None:
            refused.append(f"{what}: not supported on this platform")
        else:
            try:
                api.sched_setscheduler(0, api.SCHED_FIFO, api.sched_param(settings.fifo_priority))
                applied.append(what)
                budget = api.rt_budget()
            except (OSError, ValueError) as exc:
                refused.append(f"{what}: {_reason(exc)}")
    if settings.lock_memory:
        what = "mlockall"
        try:
            api.mlockall(_MCL_CURRENT)
            applied.append(what)
        except OSError as exc:
            refused.append(f"{what}: {_reason(exc)}")
    for what in refused:
        log.warning("real-time setting not granted: %s", what)
    if applied:
        log.info("real-time settings granted: %s", ", ".join(applied))
    return RealtimeReport(tuple(applied), tuple(refused), budget)
