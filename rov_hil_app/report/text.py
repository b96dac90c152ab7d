"""Plain-text pieces of the run reports: times in milliseconds, JSON of numpy values, acceptance lines."""

from __future__ import annotations

import math

import numpy as np


def ms(v) -> str:
    """[s] → milliseconds with three decimals; "n/a" for None or NaN."""
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{1000 * v:.3f}"


def json_default(o):
    """``json.dumps(default=...)`` for numpy arrays and scalars (and anything else as its str)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def acceptance_lines(checks: dict) -> list[str]:
    """One terminal line per acceptance check: verdict, name, measured value against its bound."""
    lines = []
    for name, c in checks.items():
        verdict = "n/a " if c["pass"] is None else ("PASS" if c["pass"] else "FAIL")
        measured = next((v for k, v in c.items() if k.startswith("measured")), None)
        bound = next((v for k, v in c.items() if k.startswith("bound")), None)
        extra = "".join(f", {k.replace('_', ' ')} {v}" for k, v in c.items()
                        if not k.startswith(("measured", "bound", "pass")))
        value = "" if measured is None else f": {measured:.4g} (bound {bound:.4g}{extra})"
        lines.append(f"  [{verdict}] {name}{value}")
    return lines
