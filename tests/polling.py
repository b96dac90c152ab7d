"""Bounded waits of the tests: poll a condition until it holds or the bound passes."""

import time


def wait_until(pred, timeout: float = 5.0, poll: float = 0.01) -> bool:
    """Whether ``pred()`` became true within ``timeout`` [s], asked every ``poll`` [s]."""
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True
