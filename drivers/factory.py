"""Choose and build a thruster bus driver from a ``[bus]`` config table.

Backends are imported lazily (python-can's ``BACKENDS`` pattern): a missing vendor library never
breaks importing the others.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from rov_hil.config import load_bus_table
from rov_hil.errors import ConfigError

#: ``kind`` of a ``[bus]`` table → ``module:class`` of its driver.
BACKENDS: dict[str, str] = {
    "can": "drivers.can.driver:DroneCanDriver",
    "mavlink": "drivers.mavlink.thruster_io:MavlinkThrusterIO",
}


def _table(section: Any) -> dict:
    """Accept a plain mapping or a :class:`rov_hil.config.Section`."""
    data = getattr(section, "data", section)
    if not isinstance(data, Mapping):
        raise ConfigError(f"bus config must be a table, got {type(section).__name__}")
    return dict(data)


def make_thruster_bus(config_section: Any):
    """Build the thruster bus driver a ``[bus]`` config table names.

    Parameters
    ----------
    config_section : mapping or rov_hil.config.Section
        The ``[bus]`` table of a file in ``config/buses/``; ``kind`` selects the backend
        (``"can"``: :class:`drivers.can.driver.DroneCanDriver`, ``"mavlink"``:
        :class:`drivers.mavlink.thruster_io.MavlinkThrusterIO`); the sub-table of the same name
        holds its settings.

    Returns
    -------
    driver
        Not yet configured: call ``configure()`` and ``activate()``.

    Raises
    ------
    rov_hil.errors.ConfigError
        Unknown ``kind`` or an invalid setting (the message names the dotted key).
    """
    table = _table(config_section)
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in BACKENDS:
        raise ConfigError(f"bus.kind: {kind!r} is not one of {', '.join(sorted(BACKENDS))}")
    module_name, class_name = BACKENDS[kind].split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    return cls.from_config(table)


def load_bus_config(name_or_path: str) -> dict:
    """The ``[bus]`` table of a packaged bus config (``config/buses/<name>.toml``) or of a TOML file."""
    return load_bus_table(name_or_path)[0]
