"""Import directions between the packages, checked on the source (a cheap import-linter)."""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[2]

# what drivers/ and firmware_sim/ may use of rov_hil: the contract, config (sensor datasheets
# included), math helpers and the transport building blocks — never the estimator or controllers
ALLOWED_FROM_CORE = (
    "rov_hil.contract", "rov_hil.config", "rov_hil.errors", "rov_hil.kinematics", "rov_hil.model",
    "rov_hil.arm", "rov_hil.estimation.specs", "rov_hil.allocation.thruster_map", "rov_hil.allocation.effectiveness",
    "rov_hil.runtime.inputs", "rov_hil.runtime.zenoh_session", "rov_hil.runtime.mailbox",
    "rov_hil.runtime.clock", "rov_hil.runtime.liveliness", "rov_hil.runtime.lockstep", "rov_hil.runtime.loop_stats",
)


def imports(pkg):
    for f in (ROOT / pkg).rglob("*.py"):
        tree = ast.parse(f.read_text(), str(f))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    yield f, a.name
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                yield f, node.module


def test_core_imports_neither_drivers_nor_simulator():
    bad = [(str(f.relative_to(ROOT)), m) for f, m in imports("rov_hil") if m.split(".")[0] in ("drivers", "firmware_sim")]
    assert not bad, bad


def test_drivers_and_simulator_use_only_the_contract_side_of_the_core():
    for pkg in ("drivers", "firmware_sim"):
        bad = [(str(f.relative_to(ROOT)), m) for f, m in imports(pkg)
               if m.startswith("rov_hil") and not m.startswith(ALLOWED_FROM_CORE)]
        assert not bad, bad


def test_drivers_do_not_import_the_simulator():
    bad = [(str(f.relative_to(ROOT)), m) for f, m in imports("drivers") if m.split(".")[0] == "firmware_sim"]
    assert not bad, bad
