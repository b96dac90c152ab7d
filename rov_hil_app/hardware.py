"""Registry of hardware backends, imported lazily by name (python-can's ``BACKENDS`` pattern).

The jobs ask it for the backend a config names, so a missing vendor SDK (or an absent simulator)
never breaks the command line's import. It is part of the application layer: the core never
names a backend's package.
"""

from __future__ import annotations

import importlib

#: name → "module:factory" returning a hardware object (configure/activate/read/write/...): the
#: in-process simulator (``rov-hil sim``), the Zenoh contract (the control node beside a driver
#: node or a simulated vehicle), a bus driver in the control node's process (the one-process
#: vehicle, ``[driver] in_process = true``; it joins the Zenoh hardware for the operator keys).
#: ``tests/contract/test_hardware_contract.py`` runs one test body over all of them.
HARDWARE_BACKENDS: dict[str, str] = {
    "inprocess": "firmware_sim.inprocess:create",
    "zenoh": "rov_hil.runtime.zenoh_hardware:ZenohHardware",
    "bus": "drivers.bus_hardware:BusDriverHardware",
}


def load_backend(name: str):
    """Return the factory registered under ``name``.

    Raises
    ------
    ValueError
        If the name is unknown; ImportError propagates with the module's own message.
    """
    try:
        target = HARDWARE_BACKENDS[name]
    except KeyError:
        raise ValueError(f"unknown hardware backend {name!r}; known: {', '.join(sorted(HARDWARE_BACKENDS))}") from None
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)
