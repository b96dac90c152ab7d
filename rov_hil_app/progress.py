"""A long job's progress on one status line: simulated time, real-time factor, ETA.

One reporter for every command that runs longer than a few seconds (``sim``, ``compare``, ``sweep``,
``sil``). It writes to stderr, rewriting its line in place (``\\r``) on a terminal, and stays silent
when stderr is not a terminal (logs, pipes, tests) unless asked (``rov-hil --progress``). The loop
pays nothing measurable: the per-tick hook looks at the wall clock only every :data:`TICK_STRIDE`
ticks and redraws at most every :attr:`Progress.interval_s` of wall time.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

#: the per-tick hook reads the wall clock once per this many ticks (a power of two: one AND per tick)
TICK_STRIDE = 64
#: the command line's choice for every reporter it makes (``--progress / --no-progress``; None: a tty)
DEFAULT_ENABLED: bool | None = None


def clock(s: float) -> str:
    """``12m05s`` of ``s`` seconds; ``--`` when unknown."""
    return "--" if not math.isfinite(s) or s < 0 else f"{int(s) // 60}m{int(s) % 60:02d}s"


@dataclass
class Progress:
    """The status line of one job of ``total_s`` simulated seconds.

    Parameters
    ----------
    label : str
        What runs (``sim circle · asmc``).
    total_s : float
        [s] simulated time of the whole job (a sweep's: runs × duration).
    stream : text stream, optional
        Default: ``sys.stderr`` at the time of the first update.
    enabled : bool, optional
        None: on exactly when ``stream`` is a terminal (or as the command line set
        :data:`DEFAULT_ENABLED`).
    interval_s : float
        [s] wall time between two redraws, at least.
    """

    label: str
    total_s: float
    stream: TextIO | None = None
    enabled: bool | None = None
    interval_s: float = 0.25
    wall: Callable[[], float] = time.monotonic
    done_s: float = 0.0  # [s] simulated time finished so far
    note: str = ""  # appended to the line (a sweep's run count)
    _t0: float = field(default=math.nan, repr=False)
    _next: float = field(default=-math.inf, repr=False)
    _width: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        if self.stream is None:
            self.stream = sys.stderr
        if self.enabled is None:
            self.enabled = DEFAULT_ENABLED
        if self.enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            self.enabled = bool(isatty and isatty())
        self._t0 = self.wall()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def line(self, now: float | None = None) -> str:
        """The status text: simulated time of the total, real-time factor, elapsed and ETA."""
        now = self.wall() if now is None else now
        elapsed = now - self._t0
        rtf = self.done_s / elapsed if elapsed > 0 else math.nan
        eta = (self.total_s - self.done_s) / rtf if rtf > 0 else math.nan
        pct = 100.0 * self.done_s / self.total_s if self.total_s > 0 else 100.0
        rtf_text = f"{rtf:.1f}× real time" if math.isfinite(rtf) else "--× real time"
        return (f"{self.label}: {self.done_s:.1f}/{self.total_s:.1f} s simulated ({pct:.0f} %), {rtf_text}"
                f"{', ' + self.note if self.note else ''}; elapsed {clock(elapsed)}, ETA {clock(eta)}")

    def update(self, done_s: float, note: str | None = None, force: bool = False) -> None:
        """Set the simulated time done; redraw if the last redraw is ``interval_s`` old (or ``force``)."""
        self.done_s = done_s
        if note is not None:
            self.note = note
        if not self.enabled:
            return
        now = self.wall()
        if now < self._next and not force:
            return
        self._next = now + self.interval_s
        self._draw(self.line(now))

    def _draw(self, text: str) -> None:
        assert self.stream is not None
        if self._tty:  # one line rewritten in place; pad over a longer previous one
            self.stream.write("\r" + text.ljust(self._width))
            self._width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def tick_hook(self, rate_hz: float, offset_s: float = 0.0) -> Callable:
        """``on_tick(k, t, inputs, output)`` for :func:`~rov_hil.runtime.node.run_in_process`: this
        run's tick k is ``offset_s + k / rate_hz`` simulated seconds of the job."""
        stride = TICK_STRIDE - 1

        def on_tick(k, t, inputs, output) -> None:
            if k & stride == 0:
                self.update(offset_s + k / rate_hz)

        return on_tick

    def close(self) -> None:
        """The last state of the line, then a newline on a terminal (the next output starts clean)."""
        if not self.enabled:
            return
        self._draw(self.line())
        if self._tty:
            assert self.stream is not None
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
