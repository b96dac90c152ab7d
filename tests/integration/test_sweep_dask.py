"""``rov-hil sweep --scheduler``: the same runs on a real Dask cluster on loopback give the same rows.

The cluster is what a user would have: ``dask scheduler`` and ``dask worker`` as processes of their
own (started by pid, stopped and reaped at the end), on 127.0.0.1 only, no dashboards.
"""

import json
import os
import subprocess
import sys
import time

import psutil
import pytest

from polling import wait_until
from rov_hil_app.cli import main
from rov_hil_app.jobs.simulate import SimOptions
from rov_hil_app.jobs.sweep import PLACEMENT, SweepSettings, read_rows, run_sweep

#: [s] a cluster process that does not start or stop within this fails the test
BOUND_S = 60.0


def _stop(procs) -> None:
    """Terminate by pid (the nanny stops its worker), kill what is left, reap everything."""
    children = []
    for p in procs:
        try:
            children += psutil.Process(p.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            pass
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(15)
    for c in children:  # a worker process its nanny did not take down
        try:
            c.kill()
            c.wait(15)
        except psutil.NoSuchProcess:
            pass


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """(scheduler address, worker nanny's pid) of a one-worker, one-thread cluster on loopback."""
    d = tmp_path_factory.mktemp("dask")
    env = dict(os.environ)  # PYTHONPATH included: the worker imports this tree's code
    dask = [sys.executable, "-m", "dask"]
    procs = []
    try:
        procs.append(subprocess.Popen(
            [*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--no-show",
             "--scheduler-file", str(d / "scheduler.json")],
            stdout=open(d / "scheduler.log", "w"), stderr=subprocess.STDOUT, env=env, cwd=d))
        assert wait_until(lambda: (d / "scheduler.json").exists() and (d / "scheduler.json").stat().st_size > 0,
                          BOUND_S, 0.05), (d / "scheduler.log").read_text()
        time.sleep(0.1)  # the file is written in one go; let it close
        address = json.loads((d / "scheduler.json").read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(
            [*dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1",
             "--local-directory", str(d / "worker")],
            stdout=open(d / "worker.log", "w"), stderr=subprocess.STDOUT, env=env, cwd=d))
        from distributed import Client

        with Client(address, timeout=BOUND_S, set_as_default=False) as client:
            client.wait_for_workers(1, timeout=BOUND_S)
            pids = set(client.run(os.getpid).values())
        yield address, procs[1].pid, pids
    finally:
        _stop(procs)


def test_the_same_sweep_on_a_dask_cluster_gives_the_same_rows_and_ran_on_its_worker(cluster, tmp_path):
    address, nanny, worker_pids = cluster
    base = SimOptions(scenario="circle", duration=1.5)  # the sensors and the Kalman filter in every run
    settings = SweepSettings(base=base, controllers=("asmc", "smc"), seed0=4, runs=1, workers=1)
    local = run_sweep(settings, tmp_path / "local", plots=False, progress=lambda s: None)
    lines = []
    remote = run_sweep(SweepSettings(**{**settings.__dict__, "scheduler": address}), tmp_path / "dask",
                       plots=False, progress=lines.append)
    assert address in lines[0] and len(lines) == 3
    a, b = read_rows(tmp_path / "local" / "runs.csv"), read_rows(tmp_path / "dask" / "runs.csv")
    assert len(a) == 2 and all(r["error"] == "" for r in a + b)

    def measured(rows):
        return [{k: v for k, v in r.items() if k not in PLACEMENT} for r in rows]

    assert measured(a) == measured(b)  # bit for bit: the CSV holds every float's shortest exact text
    # the runs ran in the cluster's worker process (a child of the worker's nanny), not here
    ran = {int(r["worker"].rpartition(":")[2]) for r in b}
    assert ran <= worker_pids and os.getpid() not in ran
    assert all(nanny in [p.pid for p in psutil.Process(pid).parents()] for pid in ran)
    assert remote.summary["executor"] == address and local.summary["executor"] == "local"


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    code = main(["sweep", "--scenario", "circle", "--runs", "1", "--duration", "0.1", "--scheduler",
                 f"tcp://127.0.0.1:{port}", "--connect-timeout", "0.5", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"127.0.0.1:{port}" in err[0] and "cannot reach" in err[0]
