"""The lean MCAP writer's files read as the ``mcap`` package's Writer's do: same messages, schemas,
channels, metadata and statistics, through the indexed reader and the stream reader alike."""

import io

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message
from mcap.writer import CompressionType, Writer

from rov_hil.runtime.mcap_writer import McapWriter

MCAP_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}


def write(writer, messages):
    writer.start(profile="", library="test")
    writer.add_metadata("rov_hil", {"vehicle": "v", "rate_hz": "200"})
    a = writer.register_schema(name="A", encoding="jsonschema", data=b'{"type":"object"}')
    b = writer.register_schema(name="B", encoding="jsonschema", data=b'{"title":"B"}')
    channels = [writer.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=(a, b)[i % 2])
                for i in range(3)]
    for k, (ch, log_time, data) in enumerate(messages):
        writer.add_message(channels[ch], log_time=log_time, data=data, publish_time=log_time // 2, sequence=k)
        if k % 997 == 0:
            writer.flush()
    writer.finish()


def read(data: bytes):
    reader = make_reader(io.BytesIO(data))
    summary = reader.get_summary()
    ordered = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data) for _, c, m in reader.iter_messages()]
    in_file = [(m.channel_id, m.log_time, m.sequence, m.data)
               for m in StreamReader(io.BytesIO(data)).records if isinstance(m, Message)]
    meta = [(m.name, m.metadata) for m in reader.iter_metadata()]
    schemas = sorted((s.name, s.encoding, s.data) for s in summary.schemas.values())
    channels = sorted((c.topic, summary.schemas[c.schema_id].name) for c in summary.channels.values())
    st = summary.statistics
    stats = (st.message_count, st.schema_count, st.channel_count, st.metadata_count, st.message_start_time,
             st.message_end_time, dict(st.channel_message_counts))
    return ordered, in_file, meta, schemas, channels, stats


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_files_read_as_the_mcap_writer_s(compression, rng):
    # log times in order overall but repeated within a "tick", out of order across channels now and
    # then (the indexed reader sorts by them), message sizes from empty to beyond a chunk
    messages = []
    for k in range(6000):
        size = int(rng.integers(0, 400)) if k != 3000 else 1_200_000
        messages.append((k % 3, 10**18 + (k // 3) * 5_000_000 - (7 if k % 11 == 0 else 0),
                         bytes(rng.integers(32, 127, size, dtype="u1"))))
    ours, theirs = io.BytesIO(), io.BytesIO()
    write(McapWriter(ours, compression=compression, chunk_size=64 * 1024), messages)
    write(Writer(theirs, compression=MCAP_COMPRESSION[compression], chunk_size=64 * 1024), messages)
    mine, reference = read(ours.getvalue()), read(theirs.getvalue())
    assert mine == reference
    assert len(mine[0]) == len(messages)
    with_crc = make_reader(io.BytesIO(ours.getvalue()), validate_crcs=True)
    assert sum(1 for _ in with_crc.iter_messages()) == len(messages)  # chunk and summary CRCs hold
    chunks = make_reader(io.BytesIO(ours.getvalue())).get_summary().chunk_indexes
    assert len(chunks) > 10 and all(c.message_index_offsets for c in chunks)


def test_an_unknown_compression_is_refused():
    with pytest.raises(ValueError, match="compression"):
        McapWriter(io.BytesIO(), compression="bz2")
