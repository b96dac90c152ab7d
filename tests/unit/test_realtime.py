"""Real-time niceties: applied where permitted, refusals reported with their reason, never raised."""

import errno
import subprocess
import sys

import pytest

from rov_hil.config import Section, parse_toml
from rov_hil.errors import ConfigError
from rov_hil.runtime.realtime import RealtimeReport, RealtimeSettings, RtBudget, apply_realtime, kernel_rt_budget


class FakeOs:
    SCHED_FIFO = 1

    def __init__(self, deny=()):
        self.deny = set(deny)
        self.calls = []

    def sched_param(self, prio):
        return ("param", prio)

    def _call(self, name, *args):
        self.calls.append((name, *args))
        if name in self.deny:
            raise PermissionError(errno.EPERM, "Operation not permitted")

    def sched_setscheduler(self, pid, policy, param):
        self._call("sched_setscheduler", pid, policy, param)

    def sched_setaffinity(self, pid, cpus):
        self._call("sched_setaffinity", pid, cpus)

    def mlockall(self, flags):
        self._call("mlockall", flags)

    def rt_budget(self):
        return RtBudget(950000, 1000000)


def test_everything_applied_when_permitted():
    api = FakeOs()
    rep = apply_realtime(RealtimeSettings(fifo_priority=80, cpus=(1,), lock_memory=True), api=api)
    assert rep.ok and rep.applied == ("CPU affinity [1]", "SCHED_FIFO 80", "mlockall")
    assert ("sched_setscheduler", 0, 1, ("param", 80)) in api.calls
    assert ("mlockall", 1) in api.calls  # MCL_CURRENT only (RealtimeSettings.lock_memory)


def test_a_granted_fifo_priority_reports_the_kernels_real_time_budget(tmp_path):
    rep = apply_realtime(RealtimeSettings(fifo_priority=80), api=FakeOs())
    assert rep.as_dict()["rt_budget"] == {"runtime_us": 950000, "period_us": 1000000, "share": 0.95}
    assert rep.rt_budget.text() == "kernel real-time budget 95 % of every 1 s"
    refused = apply_realtime(RealtimeSettings(fifo_priority=80), api=FakeOs(deny={"sched_setscheduler"}))
    assert refused.rt_budget is None and "rt_budget" not in refused.as_dict()  # no real-time thread: no budget
    assert apply_realtime(RealtimeSettings(cpus=(0,)), api=FakeOs()).rt_budget is None
    (tmp_path / "sched_rt_runtime_us").write_text("-1\n")
    (tmp_path / "sched_rt_period_us").write_text("1000000\n")
    unlimited = kernel_rt_budget(tmp_path)
    assert unlimited == RtBudget(-1, 1000000) and unlimited.share is None and "unlimited" in unlimited.text()
    (tmp_path / "sched_rt_runtime_us").write_text("800000\n")
    assert kernel_rt_budget(tmp_path).share == 0.8
    (tmp_path / "sched_rt_period_us").write_text("x\n")
    assert kernel_rt_budget(tmp_path) is None and kernel_rt_budget(tmp_path / "absent") is None


def test_refusals_are_reported_not_raised():
    api = FakeOs(deny={"sched_setscheduler", "mlockall"})
    rep = apply_realtime(RealtimeSettings(fifo_priority=80, cpus=(0,), lock_memory=True), api=api)
    assert not rep.ok
    assert rep.applied == ("CPU affinity [0]",)
    assert rep.refused == ("SCHED_FIFO 80: EPERM: Operation not permitted", "mlockall: EPERM: Operation not permitted")
    assert rep.as_dict()["refused"][0].startswith("SCHED_FIFO 80")


def test_nothing_requested_nothing_done():
    api = FakeOs()
    assert apply_realtime(RealtimeSettings(), api=api) == RealtimeReport()
    assert api.calls == []


def test_settings_are_validated_from_config():
    sec = Section(parse_toml("t.toml", "[rt]\nfifo_priority = 70\ncpus = [1]\n"), "", "t.toml").section("rt")
    assert RealtimeSettings.from_section(sec) == RealtimeSettings(70, (1,), False)
    with pytest.raises(ConfigError, match="fifo_priority 0"):
        RealtimeSettings(fifo_priority=0)
    with pytest.raises(ConfigError, match="cpus"):
        RealtimeSettings(cpus=())
    bad = Section(parse_toml("t.toml", "[rt]\npriority = 70\n"), "", "t.toml").section("rt")
    with pytest.raises(ConfigError, match="unknown key"):
        RealtimeSettings.from_section(bad)


def test_real_affinity_in_a_child_process():
    """Pinning for real, in a short-lived child so this process keeps its own affinity."""
    code = (
        "import os\n"
        "from rov_hil.runtime.realtime import RealtimeSettings, apply_realtime\n"
        "cpu = min(os.sched_getaffinity(0))\n"
        "rep = apply_realtime(RealtimeSettings(cpus=(cpu,)))\n"
        "print(rep.ok, os.sched_getaffinity(0) == {cpu})\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True"]
