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


def controller_list(text: str) -> tuple[str, ...]:
    """An :mod:`argparse` type: comma-separated controller names, each known, none twice."""
    from rov_hil.control.factory import CONTROLLERS  # noqa: PLC0415

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names or any(n not in CONTROLLERS for n in names):
        raise argparse.ArgumentTypeError(f"{text!r}: name controllers from {', '.join(CONTROLLERS)}, comma-separated")
    if len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(f"{text!r}: a controller is named twice")
    return names


def span(lo: float, hi: float):
    """An :mod:`argparse`-style parser of ``LO:HI``: two numbers within [lo, hi], LO ≤ HI."""
    one = number(lo, hi)

    def parse(text: str):
        a, sep, b = text.partition(":")
        if not sep:
            raise argparse.ArgumentTypeError(f"{text!r} is not LO:HI")
        low, high = one(a), one(b)
        if low > high:
            raise argparse.ArgumentTypeError(f"{text!r}: LO must be ≤ HI")
        return (low, high)

    return parse


#: the keys of ``--vary KEY=VALUE`` (the fields of :class:`firmware_sim.variation.Variation`) and
#: their parsers; docs/sweep.md explains each
VARY_KEYS = {
    "mass": number(0.0, 0.5),
    "inertia": number(0.0, 0.5),
    "added_mass": number(0.0, 0.5),
    "damping": number(0.0, 0.5),
    "disturbance": number(0.0, 10.0),
    "frequency_rad_s": span(0.0, 100.0),
    "noise": number(0.0, 1.0),
    "bias": number(0.0, 1.0),
    "start_m": number(0.0, 5.0),
    "start_tilt_deg": number(0.0, 30.0),
    "start_yaw_deg": number(0.0, 180.0),
    "thrusters_dead": number(0, 8, integer=True),
    "dead_onset_s": span(0.0, MAX_DURATION_S),
}


def vary(text: str) -> list[tuple[str, object]]:
    """An :mod:`argparse` type: one ``--vary KEY=VALUE[,KEY=VALUE...]`` as (field, value) pairs.

    ``none`` (as an item) drops every spread given before it, the sweep's defaults included.
    """
    out: list[tuple[str, object]] = []
    for item in (s.strip() for s in text.split(",")):
        if item == "none":
            out.append(("none", None))
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or key not in VARY_KEYS:
            raise argparse.ArgumentTypeError(
                f"--vary item {item!r}: write KEY=VALUE with KEY one of {', '.join(VARY_KEYS)} (or none)")
        try:
            out.append((key, VARY_KEYS[key](value.strip())))
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"--vary {key}: {exc}") from None
    return out


def variation(specs, base=None):
    """The :class:`~firmware_sim.variation.Variation` of ``base`` (default: none) with the parsed
    ``--vary`` items applied in order (later ones win)."""
    from dataclasses import replace  # noqa: PLC0415

    from firmware_sim.variation import Variation  # noqa: PLC0415

    out = Variation() if base is None else base
    for items in specs:
        for key, value in items:
            out = Variation() if key == "none" else replace(out, **{key: value})
    return out


def vary_spec(v) -> str:
    """The ``--vary`` text of a variation: its fields that differ from no variation ("" for none)."""
    from dataclasses import fields  # noqa: PLC0415

    from firmware_sim.variation import Variation  # noqa: PLC0415

    nominal = Variation()
    items = []
    for f in fields(v):
        value = getattr(v, f.name)
        if value == getattr(nominal, f.name):
            continue
        text = ":".join(repr(float(x)) for x in value) if isinstance(value, tuple) else (
            str(value) if isinstance(value, int) else repr(float(value)))
        items.append(f"{f.name}={text}")
    return ",".join(items)


def live_address(text: str) -> str:
    """An :mod:`argparse` type: ``--foxglove [HOST:]PORT`` (checked; kept as given for the children)."""
    from rov_hil.runtime.live_view import parse_address  # noqa: PLC0415

    try:
        parse_address(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_live_argument(parser) -> None:
    """``--foxglove [HOST:]PORT``: the live view of a run with a loop (:mod:`rov_hil.runtime.live_view`)."""
    parser.add_argument("--foxglove", type=live_address, default=None, metavar="[HOST:]PORT",
                        help="serve a Foxglove live view (WebSocket) of the control node on this address, "
                             "127.0.0.1 unless a host is given (needs foxglove-sdk: the 'live' extra)")
