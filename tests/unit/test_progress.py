"""The status line of long runs: simulated time, real-time factor and ETA; silent off a terminal."""

import io

from rov_hil_app.cli import main
from rov_hil_app.progress import TICK_STRIDE, Progress


class FakeWall:
    """A wall clock the test moves; counts how often it was read."""

    def __init__(self):
        self.now, self.reads = 100.0, 0

    def __call__(self):
        self.reads += 1
        return self.now


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_it_writes_nothing_and_adds_no_loop_hook():
    out = io.StringIO()
    p = Progress("sim", 10.0, stream=out)
    assert p.enabled is False
    p.update(5.0, force=True)
    p.close()
    assert out.getvalue() == ""


def test_the_line_gives_simulated_time_real_time_factor_and_eta():
    wall = FakeWall()
    out = io.StringIO()
    p = Progress("sim circle", 60.0, stream=out, enabled=True, wall=wall)
    wall.now += 2.0  # 2 s of wall time for 10 s simulated: 5× real time, 50 s left → 10 s
    p.update(10.0)
    line = out.getvalue().strip()
    assert line == "sim circle: 10.0/60.0 s simulated (17 %), 5.0× real time; elapsed 0m02s, ETA 0m10s"


def test_redraws_at_most_once_per_interval_and_in_place_on_a_terminal():
    wall = FakeWall()
    out = Tty()
    p = Progress("sim", 100.0, stream=out, wall=wall, interval_s=0.25)
    assert p.enabled is True  # a terminal: on by itself
    for k in range(100):  # 100 updates in 0.99 s of wall time: 4 redraws (t = 0, 0.25, 0.5, 0.75)
        p.update(float(k))
        wall.now += 0.01
    assert out.getvalue().count("\r") == 4 and "\n" not in out.getvalue()
    p.close()
    assert out.getvalue().endswith("\n") and out.getvalue().count("\r") == 5


def test_the_tick_hook_reads_the_wall_clock_once_per_stride():
    wall = FakeWall()
    p = Progress("sim", 10.0, stream=io.StringIO(), enabled=True, wall=wall)
    hook = p.tick_hook(200.0, offset_s=5.0)
    reads = wall.reads
    for k in range(10 * TICK_STRIDE):
        hook(k, k / 200.0, None, None)
    assert wall.reads - reads == 10
    assert p.done_s == 5.0 + 9 * TICK_STRIDE / 200.0


def test_sim_shows_progress_when_asked_and_not_by_itself_off_a_terminal(tmp_path, capsys):
    args = ["sim", "--scenario", "circle", "--duration", "0.5", "--no-plots", "--out", str(tmp_path)]
    assert main(["--progress"] + args) == 0
    err = capsys.readouterr().err
    assert "sim circle · asmc: 0.5/0.5 s simulated (100 %)" in err and "ETA" in err
    assert main(args) == 0
    assert "simulated" not in capsys.readouterr().err
