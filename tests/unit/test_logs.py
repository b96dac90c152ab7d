"""``rov-hil -v / -q`` set the level the libraries log at; ``--log-file`` adds a timestamped file."""

import logging
import re

import pytest

from rov_hil_app import logs
from rov_hil_app.cli import build_parser, main


@pytest.fixture(autouse=True)
def restore_root_logger():
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    yield
    for h in [h for h in root.handlers if h not in handlers]:
        root.removeHandler(h)
        h.close()
    root.setLevel(level)


@pytest.mark.parametrize("verbose, quiet, level, flags", [
    (0, 0, logging.WARNING, []), (1, 0, logging.INFO, ["-v"]), (2, 0, logging.DEBUG, ["-vv"]),
    (5, 0, logging.DEBUG, ["-vv"]), (0, 1, logging.ERROR, ["-q"]), (0, 3, logging.ERROR, ["-q"]),
    (1, 1, logging.WARNING, []),
])
def test_each_v_one_level_more_each_q_one_less_and_a_child_gets_the_same(verbose, quiet, level, flags):
    assert logs.level(verbose, quiet) == level
    assert logs.flags(level) == flags


def _sim(tmp_path, *global_options):
    return main([*global_options, "sim", "--scenario", "circle", "--duration", "0.2", "--no-plots",
                 "--out", str(tmp_path)])


def test_v_shows_the_libraries_info_records_and_q_hides_warnings(tmp_path, capsys):
    assert _sim(tmp_path, "-v") == 0
    err = capsys.readouterr().err
    assert re.search(r"^INFO rov_hil\.runtime\.node: control node sim/\S+: 41 ticks, stopped: ticks$", err, re.M)
    assert _sim(tmp_path) == 0
    assert "INFO" not in capsys.readouterr().err  # default: warnings and errors only
    assert _sim(tmp_path, "-q") == 0 and logging.getLogger().level == logging.ERROR
    logging.getLogger("rov_hil.runtime.realtime").warning("a warning -q hides")
    assert "a warning -q hides" not in capsys.readouterr().err


def test_log_file_has_timestamps_and_is_appended(tmp_path):
    path = tmp_path / "logs" / "node.log"
    logs.configure(1, 0, path)
    logging.getLogger("drivers.failures").info("first")
    logs.configure(1, 0, path)  # a restarted process appends
    logging.getLogger("drivers.failures").warning("second")
    lines = path.read_text().splitlines()
    assert len(lines) == 2
    assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{3} INFO drivers\.failures: first", lines[0])
    assert lines[1].endswith("WARNING drivers.failures: second")


@pytest.mark.parametrize("command", ["run", "driver", "link"])
def test_the_vehicle_processes_take_a_log_file(command):
    a = build_parser().parse_args(["-v", command, "--config", "x.toml", "--log-file", "node.log"])
    assert a.log_file == "node.log" and a.verbose == 1


def test_a_log_file_that_cannot_be_opened_is_one_line_and_exit_2(tmp_path, capsys):
    (tmp_path / "file").write_text("")
    code = main(["run", "--config", str(tmp_path / "none.toml"), "--log-file", str(tmp_path / "file" / "x.log")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("rov-hil: ") and "x.log" in err[0]
