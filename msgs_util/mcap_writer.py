"""The MCAP writer of the recorder: rosbag2's ``ros2`` profile, no rclpy.

`Ros2McapWriter` writes serialized (CDR) messages into an MCAP file laid out as
rosbag2 of Jazzy (``rosbag2_storage_mcap``) writes it: one ``ros2msg`` schema per
type (`msgs_util.schemas`), ``cdr`` channels with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, a ``rosbag2`` metadata record (bag metadata version 9,
`msgs_util.bag_metadata`) when opened and when finished, and an ``esail_ros`` record
at the end with the wall-clock span of the messages. The recorder node
(`esail_ros.nodes.recorder`) and the tests that build recordings use it.

The file itself is written by `McapFileWriter`: the file `mcap.writer.Writer` writes
(same records, same order, same bytes: tests/ros/test_mcap_file_writer.py), from the
same record classes (`mcap.records`), except that a message is added to the open chunk
as one packed record head and its data, without a record object, a statistics update
and six small writes each (a loop of `Ros2McapWriter.write` of 732-byte messages, zstd
included, on the project's 2-core machine: 20.7 us a message over mcap's Writer, 6-8 now).
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import IO

import yaml
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from . import schemas
from .bag_metadata import METADATA_VERSION, rosbag2_yaml

LIBRARY = "esail_ros recorder"
#: The ROS distribution written into the bag metadata (``ROS_DISTRO`` if set).
ROS_DISTRO = "jazzy"
#: rosbag2's "not started yet" starting time (``nanoseconds::max()``).
_NEVER_NS = 2**63 - 1
_COMPRESSION = ("zstd", "lz4", "none")
#: A Message record up to its data: opcode, record length, channel id, sequence, log
#: time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9  # of the record length: all but opcode and length


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard

        return zstandard.compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    return None


class McapFileWriter:
    """A chunked MCAP file, as `mcap.writer.Writer` writes it with its defaults (every
    index, schemas and channels repeated in the summary, statistics, summary offsets,
    summary CRC, no data-section CRC): the same records in the same order, so the same
    bytes for the same calls. Schemas and channels go into the open chunk, metadata
    records straight to the file; `flush` closes the open chunk (if it holds messages)
    and flushes the stream.

    `add_message` is the fast path: a packed record head and the data appended to the
    open chunk, its message index and the counts updated in place.

    Parameters
    ----------
    stream : binary stream with ``tell`` (not closed here).
    chunk_size : uncompressed size past which a chunk is closed, bytes.
    compression : 'zstd' | 'lz4' | 'none'.
    """

    def __init__(self, stream: IO[bytes], chunk_size: int = 1024 * 1024,
                 compression: str = "zstd") -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression {compression!r}: use one of {list(_COMPRESSION)}")
        self._stream = stream
        self._chunk_size = int(chunk_size)
        self._compression = "" if compression == "none" else compression
        self._compress = _compressor(compression)
        self._records = RecordBuilder()  # records outside chunks, written at once
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self.message_count = 0
        self.message_start_time = 0
        self.message_end_time = 0
        #: messages per channel id, in the order of their first message
        self.channel_message_counts: dict[int, int] = {}
        self._metadata_count = 0
        self._chunk_count = 0
        self._new_chunk()

    def _new_chunk(self) -> None:
        self._chunk: list[bytes] = []  # the open chunk's records, uncompressed
        self._chunk_length = 0
        self._chunk_messages = 0
        self._chunk_start_time = 0
        self._chunk_end_time = 0
        #: channel id -> [(log time, offset in the chunk)] of the open chunk
        self._chunk_index: dict[int, list[tuple[int, int]]] = {}

    def _write_records(self) -> None:
        self._stream.write(self._records.end())

    def _to_chunk(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self._chunk.append(data)
        self._chunk_length += len(data)
        if self._chunk_length > self._chunk_size:
            self._finish_chunk()

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MCAP0_MAGIC)
        Header(profile, library).write(self._records)
        self._write_records()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, data=data, encoding=encoding, name=name)
        self._schemas[schema_id] = schema
        self._to_chunk(schema)
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        channel_id = len(self._channels) + 1
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels[channel_id] = channel
        self._to_chunk(channel)
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """One message into the open chunk (closed past ``chunk_size``)."""
        if self.message_count:
            if log_time < self.message_start_time:
                self.message_start_time = log_time
            if log_time > self.message_end_time:
                self.message_end_time = log_time
        else:
            self.message_start_time = log_time
            self.message_end_time = max(log_time, self.message_end_time)
        self.message_count += 1
        counts = self.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        if self._chunk_messages:
            if log_time < self._chunk_start_time:
                self._chunk_start_time = log_time
        else:
            self._chunk_start_time = log_time
        if log_time > self._chunk_end_time:
            self._chunk_end_time = log_time
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index.append((log_time, self._chunk_length))
        self._chunk_messages += 1
        size = len(data)
        self._chunk.append(_MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + size,
                                              channel_id, sequence, log_time, publish_time))
        self._chunk.append(data)
        self._chunk_length += _MESSAGE_HEAD.size + size
        if self._chunk_length > self._chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._write_records()
        offset = self._stream.tell()
        self._metadata_count += 1
        Metadata(name=name, metadata=dict(data)).write(self._records)
        self._metadata_indexes.append(
            MetadataIndex(offset=offset, length=self._records.count, name=name))
        self._write_records()

    def _finish_chunk(self) -> None:
        """Write the open chunk and its message indexes (nothing if it has no message:
        its schemas and channels stay in it)."""
        if not self._chunk_messages:
            return
        self._chunk_count += 1
        data = b"".join(self._chunk)
        compressed = self._compress(data) if self._compress is not None else data
        chunk = Chunk(compression=self._compression, data=compressed,
                      message_start_time=self._chunk_start_time,
                      message_end_time=self._chunk_end_time,
                      uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data))
        self._write_records()
        chunk_start = self._stream.tell()
        chunk.write(self._records)
        index = ChunkIndex(
            message_start_time=chunk.message_start_time,
            message_end_time=chunk.message_end_time, chunk_start_offset=chunk_start,
            chunk_length=self._records.count, message_index_offsets={},
            message_index_length=0, compression=chunk.compression,
            compressed_size=len(compressed), uncompressed_size=chunk.uncompressed_size)
        self._write_records()
        index_start = self._stream.tell()
        for channel_id, records in self._chunk_index.items():
            index.message_index_offsets[channel_id] = index_start + self._records.count
            MessageIndex(channel_id=channel_id, records=records).write(self._records)
        index.message_index_length = self._records.count
        self._write_records()
        self._chunk_indexes.append(index)
        self._new_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and flush the stream."""
        self._finish_chunk()
        self._write_records()
        self._stream.flush()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer (the stream stays
        open)."""
        self._finish_chunk()
        DataEnd(0).write(self._records)
        self._write_records()
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records) -> None:
            start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + start,
                                         group_length=summary.count - start))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=dict(self.channel_message_counts),
            chunk_count=self._chunk_count, message_count=self.message_count,
            metadata_count=self._metadata_count,
            message_start_time=self.message_start_time,
            message_end_time=self.message_end_time, schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                     summary_start if data else 0, offset_start),
                         zlib.crc32(data))
        self._stream.write(data)
        Footer(summary_start=summary_start if data else 0, summary_offset_start=offset_start,
               summary_crc=crc).write(self._records)
        self._write_records()
        self._stream.write(MCAP0_MAGIC)


class Ros2McapWriter:
    """MCAP writer with rosbag2's ros2 profile, over `McapFileWriter`.

    Caches schema and channel ids; a context manager; `finish()` is safe to call twice.
    Writes the ``rosbag2`` metadata record (``serialized_metadata``) when opened and
    when finished, as rosbag2's sequential writer does.

    Parameters
    ----------
    output : path of the file (parent directories are created) or a binary stream.
    chunk_size_bytes : uncompressed size at which a chunk is closed.
    compression : 'zstd' | 'lz4' | 'none'.
    ros_distro : written into the bag metadata; default ``$ROS_DISTRO`` or `ROS_DISTRO`.
    custom_data : rosbag2's ``custom_data`` key/values of the bag metadata.
    extra_metadata : key/values of an ``esail_ros`` metadata record written at the end
        (the writer adds ``wall_first_message_ns`` and ``wall_last_message_ns``).
    """

    def __init__(self, output: str | Path | IO[bytes], chunk_size_bytes: int = 262144,
                 compression: str = "zstd", ros_distro: str | None = None,
                 custom_data: Mapping[str, str] | None = None,
                 extra_metadata: Mapping[str, str] | None = None) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression {compression!r}: use one of {sorted(_COMPRESSION)}")
        if isinstance(output, str | Path):
            path = Path(output)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: IO[bytes] = path.open("wb")
            self._owns_stream = True
            self.path: Path | None = path
        else:
            self._stream, self._owns_stream, self.path = output, False, None
        self._writer = McapFileWriter(self._stream, int(chunk_size_bytes), compression)
        self._writer.start(profile="ros2", library=LIBRARY)
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or ROS_DISTRO
        self.custom_data = dict(custom_data or {})
        self.extra_metadata = dict(extra_metadata or {})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, dict] = {}
        self._sequence: dict[int, int] = {}
        self._wall_first_ns: int | None = None
        self._wall_last_ns: int | None = None
        self.finished = False
        self._write_bag_metadata()

    def __enter__(self) -> Ros2McapWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.finish()

    def channel_id(self, topic: str) -> int | None:
        """Channel id of ``topic`` if registered."""
        return self._channels.get(topic)

    def add_channel(self, topic: str, type_name: str, offered_qos_yaml: str = "[]",
                    type_hash: str = "", schema: tuple[str, str] | None = None) -> int:
        """Register (once) the schema of ``type_name`` and a channel for ``topic``.

        ``offered_qos_yaml`` is the channel's ``offered_qos_profiles`` text
        (`msgs_util.qos.offered_qos_profiles_yaml`); ``type_hash`` its
        ``topic_type_hash`` (written, possibly empty, as rosbag2 does); ``schema`` the
        (encoding, text) of a type whose files are not installed (``/tf`` here,
        `msgs_util.tf`), else it is built from the installed files.
        """
        if topic in self._channels:
            return self._channels[topic]
        sname = schemas.schema_name(type_name)
        if sname not in self._schemas:
            encoding, text = schema or schemas.schema_definition(type_name)
            self._schemas[sname] = self._writer.register_schema(
                name=sname, encoding=encoding, data=text.encode())
        metadata = {"offered_qos_profiles": offered_qos_yaml, "topic_type_hash": type_hash}
        cid = self._writer.register_channel(
            topic=topic, message_encoding=schemas.MESSAGE_ENCODING,
            schema_id=self._schemas[sname], metadata=metadata)
        profiles = yaml.safe_load(offered_qos_yaml) if offered_qos_yaml else []
        self._topics[topic] = {"name": topic, "type": sname,
                               "serialization_format": schemas.MESSAGE_ENCODING,
                               "offered_qos_profiles": profiles or [],
                               "type_description_hash": type_hash}
        self._channels[topic] = cid
        self._sequence[cid] = 0
        return cid

    @property
    def message_counts(self) -> dict[str, int]:
        """Messages written per registered topic."""
        counts = self._writer.channel_message_counts
        return {topic: counts.get(cid, 0) for topic, cid in self._channels.items()}

    def update_offered_qos(self, topic: str, offered_qos_yaml: str) -> None:
        """Offered QoS of a registered topic for the final ``rosbag2`` record.

        The channel's own metadata is written once, with the channel; the bag
        metadata written at the end lists the profiles given here.
        """
        if topic in self._topics:
            self._topics[topic]["offered_qos_profiles"] = yaml.safe_load(offered_qos_yaml) or []

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Add one serialized message to the registered channel of ``topic``."""
        cid = self._channels[topic]
        sequence = self._sequence[cid] = self._sequence[cid] + 1
        if type(data) is not bytes:
            data = bytes(data)  # a copy: the caller may reuse its buffer
        self._writer.add_message(cid, int(log_time_ns), data, int(publish_time_ns), sequence)
        self._wall_last_ns = time.time_ns()
        if self._wall_first_ns is None:
            self._wall_first_ns = self._wall_last_ns

    def bag_metadata(self) -> dict:
        """rosbag2's bag metadata (version 9) of the file so far, as a YAML-ready dict."""
        w = self._writer
        count = w.message_count
        start = w.message_start_time if count else _NEVER_NS
        duration = w.message_end_time - w.message_start_time if count else 0
        counts = self.message_counts
        name = self.path.name if self.path is not None else ""
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": meta, "message_count": counts[topic]}
                for topic, meta in self._topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": count}],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    def _write_bag_metadata(self) -> None:
        self._writer.add_metadata(
            "rosbag2", {"serialized_metadata": rosbag2_yaml(self.bag_metadata())})

    def flush(self) -> None:
        """Close the open chunk and flush it to the file (readable after a kill)."""
        if not self.finished:
            self._writer.flush()

    def finish(self) -> None:
        """Write the final metadata, the summary and index, and close; safe to call twice."""
        if self.finished:
            return
        self.finished = True
        try:
            self._write_bag_metadata()
            extra = dict(self.extra_metadata)
            if self._wall_first_ns is not None:
                extra["wall_first_message_ns"] = str(self._wall_first_ns)
                extra["wall_last_message_ns"] = str(self._wall_last_ns)
            if extra:
                self._writer.add_metadata("esail_ros", extra)
            self._writer.finish()
        finally:
            if self._owns_stream:
                self._stream.close()
