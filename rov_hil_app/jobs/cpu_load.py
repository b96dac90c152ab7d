"""A loaded vehicle computer: the ``cpu_overload`` fault of the loop test, applied beside the control node.

The simulator cannot load the computer the control node runs on, so the launcher of
``rov-hil sil --realtime`` does (:class:`rov_hil_app.jobs.sil.SilLauncher`): at the common start it
starts ``magnitude`` busy processes per CPU (normal scheduling, no CPU affinity: what else runs on a
vehicle computer — video, a ground-station bridge), each of which sleeps until the fault's onset on
the run's time base (``t = 0`` at the epoch, on the system-wide monotonic clock), spins until its
end and exits by itself. Their pids are kept; :meth:`CpuLoad.reap` stops by pid whatever still runs
and waits for every one. A spin is bounded even if the launcher dies: it never outlives the fault's
end, and never :data:`BOUND_S` after its own start.

Only on wall clocks: in lockstep the loop waits for the simulator, so a load only slows the run
(``firmware_sim.faults.check_faults_for`` refuses it there).
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
from dataclasses import dataclass, field

BOUND_S = 900.0  # [s] a worker exits this long after its start whatever its fault says
#: A worker: sleep until the onset, spin to the end (monotonic ns, the launcher's epoch), exit.
_WORKER = """import sys, time
start, end = int(sys.argv[1]), int(sys.argv[2])
end = min(end, time.monotonic_ns() + int(float(sys.argv[3]) * 1e9))
if start > time.monotonic_ns():
    time.sleep((start - time.monotonic_ns()) / 1e9)
while time.monotonic_ns() < end:
    pass
"""


def worker_count(magnitude: float, cpus: int) -> int:
    """Busy processes for ``magnitude`` per CPU on ``cpus`` CPUs (at least one)."""
    return max(1, int(math.ceil(magnitude * cpus - 1e-9)))


@dataclass
class CpuLoad:
    """The busy workers of a run's ``cpu_overload`` faults (module docstring)."""

    python: str = sys.executable
    procs: list = field(default_factory=list)
    windows: list = field(default_factory=list)  # (onset [s], end [s], workers) per fault

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def start(self, faults, epoch_ns: int, duration_s: float) -> None:
        """Start the workers of every ``cpu_overload`` fault in ``faults``; ``duration_s`` ends an
        open-ended fault at the end of the run."""
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        for f in faults:
            if f.kind != "cpu_overload":
                continue
            end_s = min(f.end_s, duration_s)
            if end_s <= f.onset_s:
                continue
            n = worker_count(f.size, cpus)
            argv = [self.python, "-c", _WORKER, str(epoch_ns + int(f.onset_s * 1e9)),
                    str(epoch_ns + int(end_s * 1e9)), str(BOUND_S)]
            self.procs += [subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
                           for _ in range(n)]
            self.windows.append((f.onset_s, end_s, n))

    def reap(self) -> None:
        """Stop by pid every worker still running, and wait for each."""
        for p in self.procs:
            if p.poll() is None:
                os.kill(p.pid, signal.SIGKILL)
        for p in self.procs:
            p.wait(timeout=10)

    def report(self) -> dict:
        """What was loaded: per fault its window and workers, and how each worker ended."""
        return {"windows": [list(w) for w in self.windows], "workers": len(self.procs),
                "returncodes": [p.returncode for p in self.procs]}
