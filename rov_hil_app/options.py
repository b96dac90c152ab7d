"""Types of the command-line options every ``rov-hil`` command shares: numbers checked on parsing."""

from __future__ import annotations

import argparse
import math

MAX_DURATION_S = 86_400.0  # [s] a day: the longest run an option may ask for
MAX_RATE_HZ = 10_000.0  # [Hz] the highest control rate an option may ask for


def number(lo: float | None = None, hi: float | None = None, *, integer: bool = False):
    """An :mod:`argparse` type: a finite number within [lo, hi].

    A bad value is a usage error: argparse prints one line and the command exits with code 2.
    """

    def parse(text: str):
        try:
            v = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{text!r} is not finite")
        if lo is not None and v < lo:
            raise argparse.ArgumentTypeError(f"{text} must be ≥ {lo:g}")
        if hi is not None and v > hi:
            raise argparse.ArgumentTypeError(f"{text} must be ≤ {hi:g}")
        return v

    return parse


def fault(text: str):
    """An :mod:`argparse` type: one ``--fault KIND[:TARGET]@ONSET[+DURATION][*MAGNITUDE]``."""
    from firmware_sim.faults import parse_fault  # noqa: PLC0415
    from rov_hil.errors import ConfigError  # noqa: PLC0415

    try:
        return parse_fault(text)
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
