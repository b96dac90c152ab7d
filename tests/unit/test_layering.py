"""Import directions between the packages, checked on the source (a cheap import-linter).

``rov_hil`` is the core; ``drivers`` and ``firmware_sim`` use only its contract side;
``rov_hil_app`` (the command line and the jobs) may import everything and nothing imports it. An
import by string is an edge too: ``import_module("x")``, ``__import__("x")`` and registry entries
of the form ``"package.module:attr"`` are read as imports of ``x`` / ``package.module``.
"""

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ("rov_hil", "rov_hil_app", "drivers", "firmware_sim")
#: a string naming a module of the project ("firmware_sim.inprocess:create", "drivers.factory")
_MODULE_STRING = re.compile(r"^(?:%s)(?:\.[A-Za-z_]\w*)+(?::[A-Za-z_]\w*)?$" % "|".join(PACKAGES))

# what drivers/ and firmware_sim/ may use of rov_hil: the contract, config (sensor datasheets
# included), math helpers and the transport building blocks — never the estimator or controllers
ALLOWED_FROM_CORE = (
    "rov_hil.contract", "rov_hil.config", "rov_hil.errors", "rov_hil.kinematics", "rov_hil.model",
    "rov_hil.arm", "rov_hil.estimation.specs", "rov_hil.allocation.thruster_map", "rov_hil.allocation.effectiveness",
    "rov_hil.runtime.inputs", "rov_hil.runtime.zenoh_session", "rov_hil.runtime.mailbox",
    "rov_hil.runtime.clock", "rov_hil.runtime.lifecycle", "rov_hil.runtime.liveliness", "rov_hil.runtime.lockstep",
    "rov_hil.runtime.loop_stats", "rov_hil.jit",
)


def source_imports(text: str, name: str = "<source>"):
    """Every module a source imports: statements, ``import_module``/``__import__`` calls, module strings."""
    tree = ast.parse(text, name)
    docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                  if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
                  and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant):
            fn = node.func
            called = fn.attr if isinstance(fn, ast.Attribute) else getattr(fn, "id", "")
            if called in ("import_module", "__import__") and isinstance(node.args[0].value, str):
                yield node.args[0].value
        elif (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
              and _MODULE_STRING.match(node.value)):
            yield node.value.partition(":")[0]


def imports(pkg):
    for f in (ROOT / pkg).rglob("*.py"):
        for m in source_imports(f.read_text(), str(f)):
            yield f, m


def top(m: str) -> str:
    return m.split(".")[0]


def test_string_imports_count_as_edges():
    text = 'import importlib\nB = {"sim": "firmware_sim.inprocess:create"}\nimportlib.import_module("drivers.factory")\n'
    assert set(source_imports(text)) == {"importlib", "firmware_sim.inprocess", "drivers.factory"}
    assert list(source_imports('"""firmware_sim.node is named in a docstring only."""\n')) == []


def test_core_imports_neither_drivers_nor_simulator_nor_the_application():
    bad = [(str(f.relative_to(ROOT)), m) for f, m in imports("rov_hil")
           if top(m) in ("drivers", "firmware_sim", "rov_hil_app")]
    assert not bad, bad


def test_drivers_and_simulator_use_only_the_contract_side_of_the_core():
    for pkg in ("drivers", "firmware_sim"):
        bad = [(str(f.relative_to(ROOT)), m) for f, m in imports(pkg)
               if top(m) in ("rov_hil", "rov_hil_app") and not m.startswith(ALLOWED_FROM_CORE)]
        assert not bad, bad


def test_drivers_do_not_import_the_simulator():
    bad = [(str(f.relative_to(ROOT)), m) for f, m in imports("drivers") if top(m) == "firmware_sim"]
    assert not bad, bad
