"""Bad input on the command line gets one line and exit code 2; a failed acceptance check exits 1."""

import pytest

from rov_hil_app.cli import main
from rov_hil_app.jobs.simulate import acceptance_exit_code


@pytest.mark.parametrize("args", [
    ["--rate", "0"], ["--rate", "-200"], ["--rate", "0.001"], ["--rate", "1e9"], ["--rate", "nan"],
    ["--rate", "inf"], ["--rate", "fast"],
    ["--duration", "-1"], ["--duration", "nan"], ["--duration", "inf"], ["--duration", "1e9"],
    ["--seed", "-1"], ["--seed", "1.5"], ["--seed", str(2**40)],
])
@pytest.mark.parametrize("command", ["sim", "sil", "compare"])
def test_out_of_range_numbers_are_a_usage_error(command, args, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main([command, *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "error: argument" in err and args[0] in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()  # nothing ran


@pytest.mark.parametrize("command", ["run", "driver", "link", "firmware-sim"])
@pytest.mark.parametrize("duration", ["-1", "nan", "1e9"])
def test_a_node_process_refuses_a_bad_duration(command, duration, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--config", "no-such-file.toml", "--duration", duration])
    assert exc.value.code == 2 and "error: argument --duration" in capsys.readouterr().err


def test_an_output_folder_that_cannot_be_made_is_one_line_and_exit_2(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["sim", "--duration", "0.05", "--no-plots", "--out", str(blocker / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rov-hil: ") and "file" in err[0]


def test_exit_code_follows_the_acceptance_checks():
    assert acceptance_exit_code({"a": {"pass": True}, "b": {"pass": None}}) == 0  # None: window not reached
    assert acceptance_exit_code({"a": {"pass": True}, "b": {"pass": False}}) == 1
    assert acceptance_exit_code({}) == 0


def test_sim_exits_1_when_the_paper_scenario_fails(tmp_path, capsys):
    # PID on the 20 s circle misses the Core bounds (peak 31.5 cm after 10 s, bound 5 cm)
    code = main(["sim", "--scenario", "circle", "--controller", "pid", "--duration", "20", "--no-plots",
                 "--out", str(tmp_path / "pid")])
    assert code == 1 and "[FAIL] position_within_5cm_after_10s" in capsys.readouterr().out


@pytest.mark.parametrize("args", [
    ["--esc-timeout", "0"], ["--esc-timeout", "nan"], ["--trigger-timeout", "-1"], ["--phase", "inf"],
    ["--spin", "-0.1"], ["--gil-switch-interval", "1e9"], ["--fifo-priority", "100"], ["--fifo-priority", "x"],
    ["--timeout", "0"], ["--timeout", "nan"],
])
def test_every_number_of_sil_is_range_checked(args, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["sil", *args, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and f"error: argument {args[0]}" in capsys.readouterr().err


def test_a_taken_ground_station_port_is_one_line_and_exit_2(tmp_path, capsys):
    """The link node, a child of ``sil``, cannot listen: its one-line refusal, and exit code 2."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        code = main(["sil", "--realtime", "--duration", "1", "--no-plots", "--gcs", f"udpin:127.0.0.1:{port}",
                     "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "Address already in use" in err[0] and "Traceback" not in err[0]


def test_every_option_of_every_command_has_help_text():
    import argparse

    from rov_hil_app.cli import build_parser

    ap = build_parser()
    (sub,) = [a for a in ap._actions if isinstance(a, argparse._SubParsersAction)]
    missing = [(name, a.option_strings[0]) for name, p in sub.choices.items() for a in p._actions
               if a.option_strings and not isinstance(a, argparse._HelpAction) and not a.help]
    assert not missing, missing
    assert all(c.help for c in sub._choices_actions)  # and every command a line of its own
