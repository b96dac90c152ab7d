"""The packages type-check clean: ``python -m mypy`` with the settings of pyproject.toml's
``[tool.mypy]`` (rov_hil, drivers, firmware_sim, rov_hil_app; third-party modules without type
information are named there)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_mypy_finds_no_errors_in_the_packages(tmp_path):
    pytest.importorskip("mypy")  # the 'test' extra
    p = subprocess.run([sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache")], cwd=ROOT,
                       capture_output=True, text=True, timeout=240)
    errors = [line for line in p.stdout.splitlines() if ": error:" in line]
    assert p.returncode == 0 and not errors, "\n".join(errors[:40]) or p.stdout + p.stderr
    assert "Success: no issues found" in p.stdout
