"""Property: no config file and no command line makes the stack crash or hang.

Each packaged config is mutated at random — a value replaced by another type, an extreme or a
non-finite number, a path out of its folder; a key deleted, misspelt or added — and loaded by the
loader the stack uses for it. The result must be a loaded config or a
:class:`~rov_hil.errors.ConfigError`, the one error ``rov-hil`` turns into a line and exit code 2.
Command lines are drawn from each command's own options with values of every shape, and ``main``
must end in exit code 2 (argparse's usage error, or a ``ConfigError``) or reach the run with valid
options (the run itself is replaced by a marker: running it is other tests' job).

The default suite draws 700 cases; the slow set more than ten thousand. A hang fails
the test through its timeout.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rov_hil.config import config_root, load_vehicle, parse_toml
from rov_hil.errors import ConfigError

SUITE_CASES = 100  # per target in the default suite (7 targets)
SLOW_CASES = 1500  # per target in the slow set: 10 500 in all

# --- a TOML writer for the mutated documents (tomllib only reads) --------------------------------
_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(doc: dict, prefix: tuple = ()) -> str:
    lines = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{'.'.join(_key(p) for p in (*prefix, k))}]")
            lines.append(dump_toml(v, (*prefix, k)))
    return "\n".join(lines)


# --- mutations ------------------------------------------------------------------------------
_text = st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12)
_paths = st.sampled_from(["../x", "../../etc/passwd", "/etc/passwd", "x.csv", "../t200_16v.csv", "a/../../b.toml",
                          "t200_16v", "", ".", "/", "nan", "sim_virtual", "../buses/sim_virtual.toml"])
_numbers = st.one_of(st.integers(-(2**63), 2**63 - 1), st.floats(allow_nan=True, allow_infinity=True),
                     st.sampled_from([0, -1, 1e308, -1e308, 5e-324, 1e-12, 1e12, 2**31, 0.5]))
_scalars = st.one_of(_numbers, st.booleans(), _text, _paths)
_values = st.one_of(
    _scalars,
    st.lists(_numbers, max_size=9),
    st.lists(st.lists(_numbers, max_size=4), max_size=9),
    st.lists(_scalars, max_size=4),
    st.dictionaries(st.from_regex(_BARE, fullmatch=True), _scalars, max_size=3),
)


def _slots(doc: dict, prefix: tuple = ()):
    """Every (table path, key) of a document, tables included."""
    for k, v in doc.items():
        yield prefix, k
        if isinstance(v, dict):
            yield from _slots(v, (*prefix, k))


def _table(doc: dict, path: tuple) -> dict:
    for p in path:
        doc = doc[p]
    return doc


def _typo(key: str, i: int, c: str) -> str:
    i %= len(key) + 1
    return key[:i] + c + key[i + 1:]


@st.composite
def mutated(draw, base: dict) -> dict:
    doc = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(1, 3))):
        slots = list(_slots(doc))
        if not slots:
            break
        path, key = draw(st.sampled_from(slots))
        table = _table(doc, path)
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "rename", "add"]))
        if op == "replace":
            table[key] = draw(_values)
        elif op == "delete":
            del table[key]
        elif op == "rename":
            new = _typo(key, draw(st.integers(0, 40)), draw(st.sampled_from("abcdxyz_")))
            table[new] = table.pop(key)
        else:
            table[draw(st.from_regex(_BARE, fullmatch=True))] = draw(_values)
    return doc


# --- the loaders, one per kind of config file ------------------------------------------------
def _packaged(kind: str, name: str) -> dict:
    return parse_toml(name, config_root().joinpath(kind, name).read_text())


def _load_vehicle(path):
    from rov_hil.runtime.assembly import check_vehicle

    v = load_vehicle(path)
    check_vehicle(v)
    p = v.params
    for x in (p.mass, p.volume, p.inertia, p.added_mass, p.linear_damping, p.quadratic_damping, v.thrusters.f_max):
        assert np.all(np.isfinite(x))
    assert p.mass > 0 and v.thrusters.count > 0 and v.control_rate_hz > 0


def _load_sim(path):
    from firmware_sim.truth import SimConditions

    SimConditions.load(str(path))


def _load_operator(path):
    from drivers.mavlink.operator_link import load_link_settings
    from rov_hil.supervisor import load_operator_config

    load_operator_config(path)
    load_link_settings(path)


def _load_bus(path):
    from drivers.factory import load_bus_config, make_thruster_bus

    make_thruster_bus(load_bus_config(str(path)))


def _load_vehicle_runtime(path):
    from rov_hil.runtime.node_config import load_control_config, load_driver_config, load_link_config

    load_control_config(path)
    load_driver_config(path)
    load_link_config(path)


def _load_simulator(path):
    from rov_hil.runtime.node_config import load_simulator_config

    load_simulator_config(path)


TARGETS = {
    "vehicle": (("vehicles", "bluerov2_heavy.toml"), _load_vehicle),
    "sim": (("sim", "paper.toml"), _load_sim),
    "operator": (("operator", "default.toml"), _load_operator),
    "bus": (("buses", "vehicle_socketcan.toml"), _load_bus),
    "runtime": (("runtime", "vehicle_rov1.toml"), _load_vehicle_runtime),
    "simulator": (("runtime", "firmware_sim_zenoh.toml"), _load_simulator),
}


def _check_config(target: str, cases: int, tmp_path) -> None:
    (kind, name), load = TARGETS[target]
    base = _packaged(kind, name)
    folder = tmp_path / target
    folder.mkdir()
    outcomes = {"loaded": 0, "refused": 0}

    @settings(max_examples=cases, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(mutated(base))
    def check(doc):
        f = folder / "config.toml"
        f.write_text(dump_toml(doc))
        try:
            load(f)
        except ConfigError as exc:
            assert str(exc) and "\n" not in str(exc).strip(), f"a config error is one line, got {exc!r}"
            outcomes["refused"] += 1
        else:
            outcomes["loaded"] += 1

    check()
    print(target, outcomes)
    assert outcomes["refused"] > 0, "the mutations never produced a bad config: the property is vacuous"


# --- command lines ------------------------------------------------------------------------------
class _Reached(Exception):
    """The options were valid and the command reached its run."""


_COMMANDS = ("sim", "compare", "sil", "run", "driver", "link", "firmware-sim")
_option_values = st.one_of(
    _numbers.map(str), st.sampled_from(["nan", "inf", "-inf", "1e309", "0x10", "", "-", "1_000", " 5", "--out"]),
    _text, _paths,
)


def _options_of(command: str) -> list[str]:
    from rov_hil_app.cli import build_parser

    sub = next(a for a in build_parser()._subparsers._group_actions).choices[command]
    return sorted(s for a in sub._actions for s in a.option_strings if s.startswith("--") and s != "--help")


@st.composite
def command_lines(draw, tmp_out: str) -> list[str]:
    command = draw(st.sampled_from(_COMMANDS))
    argv = [command]
    for opt in draw(st.lists(st.sampled_from(_options_of(command)), max_size=5)):
        argv.append(opt)
        if draw(st.integers(0, 9)):
            argv.append(draw(_option_values))
    if draw(st.booleans()):
        argv += ["--out", tmp_out]
    return argv


def _check_command_lines(cases: int, tmp_path, monkeypatch) -> None:
    from rov_hil_app import cli
    from rov_hil_app.jobs import compare, driver, link, run, sil, simulate

    def reached(*_a, **_k):
        raise _Reached

    for module, name in ((simulate, "run_simulation"), (compare, "run_comparison"), (sil, "run_sil")):
        monkeypatch.setattr(module, name, reached)
    for module in (run, driver, link):  # the node processes: reached once their config is loaded
        for name in ("serve_node", "serve_node_process"):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, reached)
    outcomes = {"usage": 0, "refused": 0, "reached": 0}

    @settings(max_examples=cases, deadline=None, database=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(command_lines(str(tmp_path / "out")))
    def check(argv):
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            try:
                code = cli.main(argv)
            except SystemExit as exc:
                assert exc.code == 2, (argv, exc.code, err.getvalue())
                outcomes["usage"] += 1
                return
            except _Reached:
                outcomes["reached"] += 1
                return
        assert code == 2, (argv, code, err.getvalue())
        assert "Traceback" not in err.getvalue()
        outcomes["refused"] += 1

    check()
    print(outcomes)
    assert outcomes["usage"] > 0 and outcomes["reached"] + outcomes["refused"] > 0


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_a_mutated_config_loads_or_is_refused_in_one_line(target, tmp_path):
    _check_config(target, SUITE_CASES, tmp_path)


def test_any_command_line_is_a_usage_error_or_valid(tmp_path, monkeypatch):
    _check_command_lines(SUITE_CASES, tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("target", sorted(TARGETS))
def test_many_mutated_configs(target, tmp_path):
    _check_config(target, SLOW_CASES, tmp_path)


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_many_command_lines(tmp_path, monkeypatch):
    _check_command_lines(SLOW_CASES, tmp_path, monkeypatch)
