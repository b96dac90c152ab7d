"""An MCAP file that stays valid after every flush: the default mcap reader opens it at any point."""

import os

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from rov_hil.runtime import valid_mcap
from rov_hil.runtime.valid_mcap import PAD, TAIL, ValidTailFile


def messages(path):
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages()]


def start(path):
    out = ValidTailFile(path)
    w = Writer(out)
    w.start(profile="test", library="test")
    sid = w.register_schema(name="s", encoding="jsonschema", data=b"{}")
    ch = w.register_channel(topic="/a", message_encoding="json", schema_id=sid)
    return out, w, ch


def add(w, ch, k):
    w.add_message(ch, log_time=k, publish_time=k, data=b'{"k":%d}' % k, sequence=k)


def test_every_flush_leaves_a_file_the_default_reader_opens(tmp_path):
    path = tmp_path / "f.mcap"
    out, w, ch = start(path)
    w.flush()
    assert messages(path) == []  # header, schema and channel only: already valid
    for batch in range(4):
        for k in range(batch * 10, batch * 10 + 10):
            add(w, ch, k)
        w.flush()
        assert [m[1] for m in messages(path)] == list(range(batch * 10 + 10))
        assert open(path, "rb").read().endswith(TAIL)
    w.flush()  # nothing new: the file does not grow
    size = os.path.getsize(path)
    w.flush()
    assert os.path.getsize(path) == size
    w.finish()
    out.finish()
    out.close()
    with open(path, "rb") as f:  # closed: the writer's own summary, its chunk indexes right
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and len(summary.chunk_indexes) == 4
        assert [m.log_time for _, _, m in reader.iter_messages()] == list(range(40))
    data = open(path, "rb").read()
    assert data.count(PAD) == 5 and not data.endswith(TAIL)  # each old tail became padding, none is left over


@pytest.mark.parametrize("writes_done", [0, 1, 2])
def test_a_kill_during_a_flush_keeps_the_previous_one(tmp_path, monkeypatch, writes_done):
    """A flush after the first is three writes (new tail, data, old tail → padding); killed after any
    of them but the last, the file still opens and holds what the previous flush held."""
    path = tmp_path / "f.mcap"
    out, w, ch = start(path)
    for k in range(10):
        add(w, ch, k)
    w.flush()
    real = os.pwrite
    calls = []

    def killed_after(fd, data, offset):
        if len(calls) == writes_done:
            raise KeyboardInterrupt  # stands for the kill: nothing more reaches the file
        calls.append(offset)
        return real(fd, data, offset)

    monkeypatch.setattr(valid_mcap.os, "pwrite", killed_after)
    for k in range(10, 20):
        add(w, ch, k)
    with pytest.raises(KeyboardInterrupt):
        w.flush()
    out.close()
    assert [m[1] for m in messages(path)] == list(range(10))
