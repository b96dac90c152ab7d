"""The launcher's start handshake of a node process: bounded, and ended by a stop signal."""

import os
import time

import pytest

from rov_hil_app.jobs.run import StartCancelled, wait_for_start


@pytest.fixture
def pipe():
    r, w = os.pipe()
    with os.fdopen(r) as reader, os.fdopen(w, "w") as writer:
        yield reader, writer


def test_start_line_gives_the_epoch(pipe):
    reader, writer = pipe
    writer.write("start 123456789\n")
    writer.flush()
    assert wait_for_start(1.0, reader) == 123456789


def test_a_stop_signal_ends_the_wait(pipe):
    reader, _ = pipe
    calls = []

    def cancelled():
        calls.append(time.monotonic())
        return len(calls) > 2

    t0 = time.monotonic()
    with pytest.raises(StartCancelled):
        wait_for_start(30.0, reader, cancelled=cancelled)
    assert time.monotonic() - t0 < 5.0  # slices of 0.1 s, not the 30 s bound


def test_silence_and_garbage_are_errors(pipe):
    reader, writer = pipe
    with pytest.raises(TimeoutError):
        wait_for_start(0.2, reader)
    writer.write("go\n")
    writer.flush()
    with pytest.raises(ValueError, match="expected 'start"):
        wait_for_start(1.0, reader)


def test_a_closed_stdin_means_the_launcher_is_gone():
    r, w = os.pipe()
    os.close(w)
    with os.fdopen(r) as reader, pytest.raises(StartCancelled):
        wait_for_start(5.0, reader)
