"""Issue #8.7: a recording with a damaged chunk is read up to that chunk, with a warning
naming the chunk's offset, by the reader and by `esail analyze` (no zstd traceback)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from .helpers import esail

REELS = "/esail/tethers/reels"
CONTROL_PERIOD_S = 0.01
SAMPLES = 2000


def write_recording(path: Path) -> Path:
    """A recording of /clock and the reels, written by the recorder's own MCAP writer in
    small zstd chunks (the reels' deployed length grows linearly, 10 m + 0.05 m/s t)."""
    from rclpy.serialization import serialize_message

    from msgs_util import conversions as conv
    from msgs_util.mcap_writer import Ros2McapWriter

    with Ros2McapWriter(path, chunk_size_bytes=4096, compression="zstd") as writer:
        writer.add_channel("/clock", "rosgraph_msgs/msg/Clock")
        writer.add_channel(REELS, "sensor_msgs/msg/JointState")
        for k in range(SAMPLES):
            t_s = CONTROL_PERIOD_S * k
            t_ns = conv.ns_from_s(t_s)
            writer.write("/clock", serialize_message(conv.clock_msg(t_s)), t_ns, t_ns)
            reels = conv.reels(t_s, np.full(4, 10.0 + 0.05 * t_s), np.full(4, 0.05),
                               np.full(4, 1e-3))
            writer.write(REELS, serialize_message(reels), t_ns, t_ns)
    return path


def middle_chunk(path: Path):
    """The chunk index of the middle chunk (from the file's own summary)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10, "the test needs many chunks"
    return chunks[len(chunks) // 2]


def corrupt(src: Path, dst: Path, how: str) -> tuple[Path, object]:
    """Copy ``src`` with bytes of its middle chunk overwritten: ``frame`` breaks the zstd
    frame header (decompression fails), ``payload`` changes compressed data past it
    (decompresses to wrong bytes: only the chunk's CRC tells)."""
    chunk = middle_chunk(src)
    data = bytearray(src.read_bytes())
    zstd_magic = data.index(b"\x28\xb5\x2f\xfd", chunk.chunk_start_offset)
    assert zstd_magic < chunk.chunk_start_offset + chunk.chunk_length
    if how == "frame":
        data[zstd_magic + 4:zstd_magic + 12] = b"\xff" * 8
    else:
        mid = chunk.chunk_start_offset + chunk.chunk_length // 2
        data[mid:mid + 16] = bytes(b ^ 0x5A for b in data[mid:mid + 16])
    dst.write_bytes(bytes(data))
    return dst, chunk


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    return write_recording(tmp_path_factory.mktemp("rec") / "clean.mcap")


@pytest.mark.parametrize("how", ["frame", "payload"])
def test_corrupted_chunk_is_read_up_to_it(recording, tmp_path, how):
    from esail_ros.analysis.reader import (
        RecordingCorruptedWarning,
        RecordingTruncatedWarning,
        read_recording,
    )

    bad, chunk = corrupt(recording, tmp_path / f"bad_{how}.mcap", how)
    with pytest.warns(RecordingCorruptedWarning,
                      match=rf"bad_{how}.mcap.*chunk at byte {chunk.chunk_start_offset} "):
        run = read_recording(bad)
    assert issubclass(RecordingCorruptedWarning, RecordingTruncatedWarning)
    assert run.truncated
    # every sample of the chunks before the damaged one, none after: the samples are
    # written every control period from t = 0, the chunk's first message time is known
    first_lost_s = chunk.message_start_time * 1e-9
    expected = int(round(first_lost_s / CONTROL_PERIOD_S))
    assert 0 < expected < SAMPLES
    assert run.sample_count == expected
    assert run.t_s[-1] < first_lost_s
    np.testing.assert_allclose(run.deployed_length_m[:, 0], 10.0 + 0.05 * run.t_s, rtol=1e-12)


def test_analyze_corrupted_recording_warns_and_exits_zero(recording, tmp_path):
    bad, chunk = corrupt(recording, tmp_path / "bad.mcap", "frame")
    done = esail("analyze", str(bad), "--out", str(tmp_path / "figs"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert f"chunk at byte {chunk.chunk_start_offset}" in done.stderr
    assert "corrupted" in done.stderr
    assert (tmp_path / "figs" / "summary.md").exists()
