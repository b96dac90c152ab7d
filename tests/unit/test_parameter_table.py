"""The tunable-parameter rule and the table as it travels on the contract (rov_hil.contract.parameters)."""

import math

import pytest

from rov_hil.contract.messages import ControlEvent, ParamSet, ParamValue, decode
from rov_hil.contract.parameters import (ParameterTable, TunableParameter, decode_table, encode_table,
                                         is_failsafe_parameter, set_parameter)
from rov_hil.errors import ContractError


def test_set_parameter_applies_in_range_and_refuses_the_rest():
    applied = []
    p = TunableParameter("K", 1.0, 0.0, 2.0, applied.append)
    assert set_parameter(p, 1.5) is None and p.value == 1.5 and applied == [1.5]
    for bad, why in ((math.nan, "finite"), (math.inf, "finite"), (2.5, "outside"), (-0.1, "outside")):
        assert why in set_parameter(p, bad)
    assert p.value == 1.5 and applied == [1.5]  # unchanged by refusals

    def picky(v):
        raise ValueError("must be an integer")

    q = TunableParameter("N", 1.0, 0.0, 5.0, picky)
    assert set_parameter(q, 2.5) == "must be an integer" and q.value == 1.0


def test_table_answers_sets_and_travels_as_payloads():
    table = ParameterTable([TunableParameter("A", 1.0, 0.0, 2.0), TunableParameter("B_LONG_NAME_16CH", 3.0, 3.0, 4.0)])
    ok = table.set(ParamSet(name="A", value=1.25), t=7.0)
    assert (ok.accepted, ok.value, ok.t_sample, ok.reason) == (1, 1.25, 7.0, "")
    bad = table.set(ParamSet(name="A", value=9.0), t=7.5)
    assert bad.accepted == 0 and bad.value == 1.25 and "outside" in bad.reason
    unknown = table.set(ParamSet(name="Z", value=0.0), t=8.0)
    assert unknown.accepted == 0 and unknown.reason == "unknown parameter" and table.refused == 2
    back = decode_table(encode_table(table.describe()))
    assert [(v.name, v.value, v.min, v.max) for v in back] == [("A", 1.25, 0.0, 2.0), ("B_LONG_NAME_16CH", 3.0, 3.0, 4.0)]
    with pytest.raises(ContractError, match="whole number"):
        decode_table(encode_table(table.describe())[:-1])


@pytest.mark.parametrize("entries", [
    [TunableParameter("", 0.0, 0.0, 1.0)],
    [TunableParameter("X" * 17, 0.0, 0.0, 1.0)],
    [TunableParameter("A", 0.0, 0.0, 1.0), TunableParameter("A", 0.0, 0.0, 1.0)],
    [TunableParameter("A", 2.0, 0.0, 1.0)],
])
def test_bad_tables_are_refused(entries):
    with pytest.raises(ValueError):
        ParameterTable(entries)


def test_text_fields_are_utf8_cut_at_a_character_boundary():
    e = decode(ControlEvent(text="failsafe gcs: poshold").encode())
    assert e.text == "failsafe gcs: poshold"
    long = decode(ControlEvent(text="ü" * 40).encode()).text  # 80 bytes into 50
    assert long == "ü" * 25
    v = decode(ParamValue(name="ASMC_KPD_X", value=1.0, min=0.0, max=2.0, reason="x" * 100).encode())
    assert v.name == "ASMC_KPD_X" and v.reason == "x" * 48
    assert ControlEvent.size() == ControlEvent(text="").size()  # fixed size, whatever the text


def test_the_failsafe_parameters_are_exactly_those_that_change_the_failsafes():
    """The link's read-only policy finds them by name: every entry that changes ``machine.failsafe``
    is a failsafe parameter, and no other is."""
    from rov_hil.supervisor import ModeMachine, mode_parameters

    machine = ModeMachine()
    failsafe = []
    for p in mode_parameters(machine):
        before = machine.failsafe
        p.apply(p.value)  # the value in force: a new settings object, nothing else changes
        if machine.failsafe is not before:
            failsafe.append(p.name)
        assert is_failsafe_parameter(p.name) == (machine.failsafe is not before), p.name
    assert len(failsafe) == 11 and {"FS_GCS_ENABLE", "FS_LEAK_ENABLE"} <= set(failsafe) and not is_failsafe_parameter("PILOT_GAIN")
