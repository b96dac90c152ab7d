"""The vehicle's install has no matplotlib (the 'plots' extra): the core packages import and
``rov-hil sim`` runs without it, writing everything but the figures and saying how to get them."""

import json
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import importlib.abc, json, sys

    class NoMatplotlib(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == "matplotlib" or name.startswith("matplotlib."):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
            return None

    sys.meta_path.insert(0, NoMatplotlib())
    import drivers, firmware_sim, rov_hil, rov_hil_app.cli  # noqa: E401
    from rov_hil_app.report import plots
    code = rov_hil_app.cli.main(["sim", "--scenario", "circle", "--duration", "0.5", "--out", sys.argv[1]])
    print(json.dumps({"code": code, "available": plots.available(),
                      "loaded": sorted(m for m in sys.modules if m.split(".")[0] == "matplotlib")}))
""")


def test_the_core_imports_and_sim_runs_without_matplotlib(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout.strip().splitlines()[-1])
    assert result == {"code": 0, "available": False, "loaded": []}
    assert "figures need matplotlib: pip install 'rov_hil[plots]'" in p.stderr
    assert "figures need matplotlib: pip install 'rov_hil[plots]'" in p.stdout  # the summary's last line too
    summary = json.loads((out / "summary.json").read_text())
    assert summary["files"] == ["timeseries.csv", "timeseries.schema.json", "summary.json", "flight.mcap"]
    assert summary["loop"]["flight_log"]["written"] == summary["ticks"] and (out / "flight.mcap").stat().st_size > 0
    assert summary["figures"].startswith("not written: figures need matplotlib")
    assert not list(out.glob("*.png")) and (out / "timeseries.csv").stat().st_size > 0
