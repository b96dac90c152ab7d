"""Shared fixtures. Every random generator in the tests is seeded.

Loop tests start real processes; these fixtures own them, so that every child is stopped by its
pid and reaped whatever the test does:

* ``sil_run(opts, out=None)`` starts the processes of one loop test (:class:`~rov_hil_app.jobs.sil.SilLauncher`);
* ``rov_hil_cli(*args)`` starts ``rov-hil ARGS`` as a child process (e.g. a loop test a ground
  station flies), killed by pid at the end if it still runs;
* ``busy_cpus(n)`` starts ``n`` processes that spin on a CPU each (a loaded host), bounded in time;
* ``mavutil`` is pymavlink's mavutil speaking MAVLink 2, for ground stations (``mavlink_gcs.Gcs``).
"""

import subprocess
import sys

import numpy as np
import pytest

from rov_hil.config import load_vehicle
from rov_hil.model import VehicleModel

#: [s] a busy process stops by itself after this long even if nothing ends it
BUSY_BOUND_S = 900.0


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Build one run's components before any test: on a fresh checkout that compiles the numba kernels
    (rov_hil.jit) once, here, and writes their cache, which every node process a test starts then
    loads; otherwise each of a loop test's processes would compile them all at once while its start
    timeouts run."""
    from rov_hil_app.jobs.simulate import SimOptions, run_simulation

    run_simulation(SimOptions(scenario="circle", duration=0.0))


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle("bluerov2_heavy")


@pytest.fixture(scope="session")
def model(vehicle):
    return VehicleModel(vehicle.params)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def sil_run(tmp_path):
    """Start a loop test: ``run = sil_run(SilOptions(...))`` returns the started launcher."""
    from rov_hil_app.jobs.sil import SilLauncher

    runs = []

    def start(opts, out=None):
        run = SilLauncher(opts, out if out is not None else tmp_path / f"sil{len(runs)}")
        runs.append(run)
        run.start()
        return run

    yield start
    for run in runs:
        run.reap()


@pytest.fixture
def rov_hil_cli():
    """``proc = rov_hil_cli("sil", "--realtime", ...)``: the command line as a child process."""
    procs = []

    def start(*args):
        proc = subprocess.Popen([sys.executable, "-m", "rov_hil_app", *map(str, args)], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
        procs.append(proc)
        return proc

    yield start
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(30)
        if not p.stdout.closed:
            p.stdout.close()


@pytest.fixture
def busy_cpus():
    """``busy_cpus(n)``: n processes that each keep a CPU busy until the test ends (by pid)."""
    procs = []

    def start(n: int):
        code = f"import time\nend = time.monotonic() + {BUSY_BOUND_S}\nwhile time.monotonic() < end:\n    pass\n"
        procs.extend(subprocess.Popen([sys.executable, "-c", code]) for _ in range(n))
        return [p.pid for p in procs]

    yield start
    for p in procs:
        p.kill()
    for p in procs:
        p.wait(10)


@pytest.fixture
def mavutil():
    """pymavlink's mavutil speaking MAVLink 2 (``MAVLINK20``, the documented switch), restored after."""
    from pymavlink import mavutil as mu

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAVLINK20", "1")
        mu.set_dialect("ardupilotmega")
        yield mu
    mu.set_dialect("ardupilotmega")
