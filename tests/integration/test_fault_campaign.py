"""The fault campaign on the loop test (``rov-hil faults``): every kind's row, its reaction and outcome."""

import csv
import json

import pytest

from rov_hil_app.cli import main
from rov_hil_app.jobs.faults import CAMPAIGN_KINDS, UNHANDLED, CampaignSettings, run_campaign


def test_a_short_campaign_writes_the_table_and_a_row_reproduces_alone(tmp_path, capsys):
    """One kind, a dead thruster (reported, reallocated), and the reference. The row of a run alone
    with ``rov-hil sil --fault`` has the same numbers."""
    code = main(["faults", "--kinds", "thruster_dead", "--duration", "8", "--onset", "4",
                 "--out", str(tmp_path / "c")])
    out = capsys.readouterr().out
    rows = list(csv.DictReader(open(tmp_path / "c" / "faults.csv")))
    assert [r["fault"] for r in rows] == ["none", "thruster_dead:1@4*0"]
    assert code == (0 if all(r["passed"] == "True" for r in rows) else 1)
    dead = rows[1]
    assert "reallocated ×1" in dead["reaction"] and float(dead["detected_after_s"]) <= 0.01
    for r in rows:
        assert r["data_lost"] == "0" and r["spikes"] == "0" and r["armed_at_end"] == "True"
    assert "| `thruster_dead:1@4*0` |" in (tmp_path / "c" / "faults.md").read_text() and "faults.md" in out
    camp = json.loads((tmp_path / "c" / "campaign.json").read_text())
    assert camp["settings"]["onset_s"] == 4.0 and len(camp["rows"]) == 2
    # one row alone: the same fault on the command line of the loop test
    assert main(["sil", "--scenario", "station-keeping", "--duration", "8", "--fault", "thruster_dead:1@4",
                 "--no-plots", "--out", str(tmp_path / "alone")]) in (0, 1)
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())
    camp_run = json.loads((tmp_path / "c" / "thruster_dead" / "summary.json").read_text())
    assert alone["metrics"] == camp_run["metrics"]


def test_an_unknown_kind_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["faults", "--kinds", "thruster_dead,gremlins", "--out", str(tmp_path / "c")]) == 2
    assert "gremlins" in capsys.readouterr().err and not (tmp_path / "c").exists()


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_the_whole_campaign(tmp_path):
    """Every kind in the loop test: each row has no thrust spike, loses nothing from the log and
    passes its bounds, except the kinds the stack does not handle (docs/faults.md has the measured
    table); those must still fail, or the list is out of date. The rows on wall clocks (the load,
    and the reference on wall clocks beside it) are not held to the verdict: on a shared host the
    host's own stalls decide it (docs/faults.md); they must still lose nothing and end armed."""
    assert {"can_frame_loss", "can_bus_off", "cpu_overload"} <= set(CAMPAIGN_KINDS)
    rows = run_campaign(CAMPAIGN_KINDS, CampaignSettings(), tmp_path)
    assert len(rows) == len(CAMPAIGN_KINDS) + 2 >= 27  # with the reference on wall clocks
    for r in rows:
        assert r["data_lost"] == 0, r
        if r["fault"].startswith(("cpu_overload", "none (real time)")):
            assert r["armed_at_end"], r
            continue
        assert r["passed"] != r["fault"].startswith(UNHANDLED), r
    by_kind = {r["fault"].split("@")[0].split(":")[0]: r for r in rows}
    off = by_kind["can_bus_off"]  # every ESC reported failed, the estimate bad: neutral, then back
    assert "thruster status 00000000" in off["reaction"] and "estimate bad: neutral" in off["reaction"], off
