"""msgs_util.mcap_writer.McapFileWriter writes the bytes mcap.writer.Writer writes.

The recorder's MCAP file is written by `McapFileWriter` (a message is one packed record
head added to the open chunk) instead of `mcap.writer.Writer`; for the same calls both
must give the same file, byte for byte: records, chunks, indexes, statistics, summary
and CRC. And what the recorder writes must read back with mcap's reader, sequentially
too, also when the file was cut after a flush (a SIGKILL).
"""

from __future__ import annotations

import io
import random

import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from msgs_util.mcap_writer import McapFileWriter, Ros2McapWriter

pytestmark = pytest.mark.timeout(60)

_MCAP_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                     "none": CompressionType.NONE}


def _calls(writer, rng_seed: int = 0) -> None:
    """One recorder-like life: schemas and channels, messages of several channels with
    log times that go back now and then, metadata between them, flushes (one with an
    empty chunk), chunks closed by size, a channel registered late."""
    rng = random.Random(rng_seed)
    writer.start(profile="ros2", library="esail_ros recorder")
    writer.add_metadata("rosbag2", {"serialized_metadata": "version: 9\n"})
    s1 = writer.register_schema("nav_msgs/msg/Odometry", "ros2msg", b"schema one")
    s2 = writer.register_schema("rosgraph_msgs/msg/Clock", "ros2msg", b"schema two")
    c1 = writer.register_channel("/esail/hub/odom", "cdr", s1,
                                 {"offered_qos_profiles": "[]", "topic_type_hash": "RIHS01_x"})
    c2 = writer.register_channel("/clock", "cdr", s2, {})
    writer.flush()  # no message yet: the schemas and channels stay in the open chunk
    t = 0
    sequence = {c1: 0, c2: 0}
    for k in range(3000):
        t += rng.choice((10_000_000, 10_000_000, 0, -5_000_000))
        cid = c1 if k % 3 else c2
        sequence[cid] += 1
        data = rng.randbytes(rng.choice((12, 80, 732, 3000))) if k % 7 else b""
        writer.add_message(cid, max(t, 0), data, max(t, 0) + 1, sequence[cid])
        if k == 1000:
            writer.flush()
            writer.add_metadata("esail_ros", {"note": "between chunks"})
        if k == 1500:
            s3 = writer.register_schema("tf2_msgs/msg/TFMessage", "ros2msg", b"three")
            c3 = writer.register_channel("/tf", "cdr", s3, {"k": "v"})
            sequence[c3] = 0
        if k > 1500 and k % 5 == 0:
            sequence[c3] += 1
            writer.add_message(c3, max(t, 0), b"tf" * 50, 0, sequence[c3])
    writer.add_metadata("rosbag2", {"serialized_metadata": "version: 9\nend\n"})
    writer.finish()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("chunk_size", [1024, 262144])
def test_same_bytes_as_mcaps_writer(compression, chunk_size):
    ours, theirs = io.BytesIO(), io.BytesIO()
    _calls(McapFileWriter(ours, chunk_size, compression), chunk_size)
    _calls(Writer(theirs, chunk_size=chunk_size, compression=_MCAP_COMPRESSION[compression]),
           chunk_size)
    assert ours.getvalue() == theirs.getvalue()


def test_ros2_writer_file_reads_back_and_survives_a_cut(tmp_path):
    path = tmp_path / "x.mcap"
    w = Ros2McapWriter(path, chunk_size_bytes=4096)
    w.add_channel("/clock", "rosgraph_msgs/msg/Clock", "[]", "")
    w.add_channel("/esail/hub/odom", "nav_msgs/msg/Odometry", "[]", "")
    sent = []
    for k in range(500):
        topic = "/clock" if k % 2 else "/esail/hub/odom"
        data = bytes([k % 251]) * (12 if k % 2 else 700)
        w.write(topic, data, 10_000_000 * k, 10_000_000 * k)
        sent.append((topic, data, 10_000_000 * k))
        if k == 300:
            w.flush()
            cut = path.read_bytes()  # what a SIGKILL now leaves
    assert w.message_counts == {"/clock": 250, "/esail/hub/odom": 250}
    meta = w.bag_metadata()
    assert meta["message_count"] == 500 and meta["duration"]["nanoseconds"] == 4_990_000_000
    w.finish()
    with path.open("rb") as f:
        got = [(c.topic, m.data, m.log_time) for _, c, m in make_reader(f).iter_messages()]
        f.seek(0)
        summary = make_reader(f).get_summary()
    assert got == sent
    assert summary.statistics.message_count == 500
    assert summary.statistics.channel_message_counts == {1: 250, 2: 250}
    # the cut file: every message up to the flush, read sequentially
    records = StreamReader(io.BytesIO(cut), skip_magic=False)
    messages = []
    try:
        for record in records.records:
            if type(record).__name__ == "Message":
                messages.append(record.data)
    except Exception:  # noqa: BLE001 - the file ends inside a record: expected
        pass
    assert len(messages) == 301 and messages == [d for _, d, _ in sent[:301]]
