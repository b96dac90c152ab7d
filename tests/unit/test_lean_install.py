"""The vehicle's install has no matplotlib (the 'plots' extra) and no filterpy (the 'ukf' extra): the
core packages import and ``rov-hil sim`` runs without them, writing everything but the figures and
saying how to get them; the UKF says what it needs."""

import json
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import importlib.abc, json, sys

    class NotInstalled(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name.split(".")[0] in ("matplotlib", "filterpy"):
                raise ModuleNotFoundError(f"No module named {name!r} (blocked)", name=name)
            return None

    sys.meta_path.insert(0, NotInstalled())
    import drivers, firmware_sim, rov_hil, rov_hil_app.cli  # noqa: E401
    from rov_hil_app.report import plots
    from rov_hil.config import load_vehicle
    from rov_hil.estimation import make_estimator
    code = rov_hil_app.cli.main(["sim", "--scenario", "circle", "--duration", "0.5", "--out", sys.argv[1]])
    stats = "scipy.stats" in sys.modules  # the gates' χ² quantiles come from scipy.special: a faster start
    try:
        make_estimator(load_vehicle(), "ukf")
        ukf = "built"
    except Exception as exc:
        ukf = f"{type(exc).__name__}: {exc}"
    print(json.dumps({"code": code, "available": plots.available(), "ukf": ukf, "scipy.stats": stats,
                      "loaded": sorted(m for m in sys.modules if m.split(".")[0] in ("matplotlib", "filterpy"))}))
""")


def test_the_core_imports_and_sim_runs_without_matplotlib_and_filterpy(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(out)], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    result = json.loads(p.stdout.strip().splitlines()[-1])
    assert result == {"code": 0, "available": False, "loaded": [], "scipy.stats": False,
                      "ukf": "ConfigError: estimator 'ukf' needs filterpy: pip install 'rov_hil[ukf]'"}
    assert "figures need matplotlib: pip install 'rov_hil[plots]'" in p.stderr
    assert "figures need matplotlib: pip install 'rov_hil[plots]'" in p.stdout  # the summary's last line too
    summary = json.loads((out / "summary.json").read_text())
    assert summary["files"] == ["timeseries.csv", "timeseries.schema.json", "summary.json", "flight.mcap"]
    assert summary["loop"]["flight_log"]["written"] == summary["ticks"] and (out / "flight.mcap").stat().st_size > 0
    assert summary["figures"].startswith("not written: figures need matplotlib")
    assert not list(out.glob("*.png")) and (out / "timeseries.csv").stat().st_size > 0


def _install_closure(requirements: list[str]) -> set[str]:
    """Every distribution ``pip install`` of these requirements pulls (no extras), read from the
    installed distributions' metadata; a requirement that is not installed fails the test."""
    from importlib import metadata

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    seen: set[str] = set()
    todo = list(requirements)
    while todo:
        req = Requirement(todo.pop())
        if req.marker is not None and not req.marker.evaluate({"extra": ""}):
            continue  # an extra's requirement, or another platform's
        name = canonicalize_name(req.name)
        if name in seen:
            continue
        seen.add(name)
        try:
            todo += metadata.requires(req.name) or []
        except metadata.PackageNotFoundError:
            raise AssertionError(f"{req.name} (required by the install) is not installed here") from None
    return seen


def test_the_vehicle_install_pulls_no_plotting_or_gui_stack():
    import tomllib
    from pathlib import Path

    project = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())["project"]
    closure = _install_closure(project["dependencies"])
    assert {"numpy", "python-can", "pymavlink", "eclipse-zenoh", "dronecan"} <= closure  # the walk works
    assert not closure & {"matplotlib", "pyqt5", "pyside6", "wxpython", "opencv-python", "vtk", "tk"}
    assert "filterpy" not in closure  # it requires matplotlib: the 'ukf' extra
    assert _install_closure(["filterpy"]) >= {"matplotlib"}  # why (the check would see it)


def test_every_import_of_the_product_is_a_declared_requirement():
    """Each third-party module the product's packages import (anywhere in a file: lazy imports too)
    belongs to a distribution pyproject declares, in the core or in an extra."""
    import ast
    import tomllib
    from importlib import metadata
    from pathlib import Path

    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    root = Path(__file__).parents[2]
    project = tomllib.loads((root / "pyproject.toml").read_text())["project"]
    declared = {canonicalize_name(Requirement(r).name) for r in project["dependencies"]}
    for extra in project["optional-dependencies"].values():
        declared |= {canonicalize_name(Requirement(r).name) for r in extra}
    ours = {"rov_hil", "rov_hil_app", "drivers", "firmware_sim"}
    provided = metadata.packages_distributions()
    imported: dict[str, str] = {}
    for package in sorted(ours):
        for path in sorted((root / package).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in ours and top not in sys.stdlib_module_names:
                        imported.setdefault(top, str(path.relative_to(root)))
    assert {"numpy", "can", "pymavlink", "zenoh", "dronecan", "mcap"} <= set(imported)  # the walk works
    undeclared = {}
    for top, where in imported.items():
        dists = {canonicalize_name(d) for d in provided.get(top, [])}
        if not dists & declared:
            undeclared[top] = (where, sorted(dists))
    assert not undeclared, f"imported but not declared in pyproject.toml: {undeclared}"
