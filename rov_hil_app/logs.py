"""Where the stack's log records go: the command line's ``-v`` / ``-q`` and ``--log-file``.

The libraries only log (``logging.getLogger(__name__)``); this module, called once by
:func:`rov_hil_app.cli.main`, decides the level and the handlers: one on stderr (level and message,
no timestamps: a terminal or the loop test's per-node log adds its own context) and, for the
vehicle's processes, a plain file with timestamps.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

#: the level of ``rov-hil`` without -v / -q; each -v one step more, each -q one step less
LEVELS = (logging.ERROR, logging.WARNING, logging.INFO, logging.DEBUG)
DEFAULT = 1  # WARNING: warnings and errors only
FILE_FORMAT = "%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s"
FILE_DATEFMT = "%Y-%m-%dT%H:%M:%S"


class StderrHandler(logging.StreamHandler):
    """A stream handler on whatever ``sys.stderr`` is when a record is written (not when made)."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property
    def stream(self):  # noqa: D102
        return sys.stderr

    @stream.setter
    def stream(self, _value) -> None:
        pass


def level(verbose: int = 0, quiet: int = 0) -> int:
    """The logging level of ``-v`` × ``verbose`` and ``-q`` × ``quiet`` (clamped to ERROR .. DEBUG)."""
    return LEVELS[max(0, min(len(LEVELS) - 1, DEFAULT + verbose - quiet))]


def flags(lvl: int | None = None) -> list[str]:
    """The ``-v`` / ``-q`` flags that give a child process ``lvl`` (default: this process's level)."""
    lvl = logging.getLogger().getEffectiveLevel() if lvl is None else lvl
    i = LEVELS.index(lvl) if lvl in LEVELS else DEFAULT
    return [] if i == DEFAULT else ["-" + ("v" * (i - DEFAULT) if i > DEFAULT else "q" * (DEFAULT - i))]


def configure(verbose: int = 0, quiet: int = 0, log_file: str | Path | None = None) -> int:
    """Set the root logger's level and handlers (replacing the ones this function added before).

    Returns the level. ``log_file`` is opened for appending (its folder created), so a restarted
    vehicle process keeps its earlier lines.

    Raises
    ------
    OSError
        The log file cannot be opened (the command line reports it as a one-line error).
    """
    lvl = level(verbose, quiet)
    root = logging.getLogger()
    for h in [h for h in root.handlers if getattr(h, "_rov_hil", False)]:
        root.removeHandler(h)
        h.close()
    handlers: list[logging.Handler] = [StderrHandler()]
    handlers[0].setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    if log_file is not None:
        path = Path(log_file)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fh = logging.FileHandler(path, encoding="utf-8")
        except OSError as exc:
            raise OSError(f"--log-file {path}: {exc.strerror or exc}") from None
        fh.setFormatter(logging.Formatter(FILE_FORMAT, FILE_DATEFMT))
        handlers.append(fh)
    for h in handlers:
        h._rov_hil = True  # type: ignore[attr-defined]  # marks the handlers this module owns
        root.addHandler(h)
    root.setLevel(lvl)
    return lvl
