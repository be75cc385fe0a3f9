"""The MCAP writer of the recorder: rosbag2's ``ros2`` profile, no rclpy.

`Ros2McapWriter` writes serialized (CDR) messages into an MCAP file laid out as
rosbag2 of Jazzy (``rosbag2_storage_mcap``) writes it: one ``ros2msg`` schema per
type (`msgs_util.schemas`), ``cdr`` channels with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, a ``rosbag2`` metadata record (bag metadata version 9,
`msgs_util.bag_metadata`) when opened and when finished, and an ``esail_ros`` record
at the end with the wall-clock span of the messages. The recorder node
(`esail_ros.nodes.recorder`) and the tests that build recordings use it.
"""

from __future__ import annotations

import os
import time
from collections.abc import Mapping
from pathlib import Path
from typing import IO

import yaml
from mcap.writer import CompressionType, Writer

from . import schemas
from .bag_metadata import METADATA_VERSION, rosbag2_yaml

LIBRARY = "esail_ros recorder"
#: The ROS distribution written into the bag metadata (``ROS_DISTRO`` if set).
ROS_DISTRO = "jazzy"
#: rosbag2's "not started yet" starting time (``nanoseconds::max()``).
_NEVER_NS = 2**63 - 1
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


class Ros2McapWriter:
    """MCAP writer with rosbag2's ros2 profile, by composition over `mcap.writer.Writer`.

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
        self._writer = Writer(self._stream, chunk_size=int(chunk_size_bytes),
                              compression=_COMPRESSION[compression])
        self._writer.start(profile="ros2", library=LIBRARY)
        self.ros_distro = ros_distro or os.environ.get("ROS_DISTRO") or ROS_DISTRO
        self.custom_data = dict(custom_data or {})
        self.extra_metadata = dict(extra_metadata or {})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._topics: dict[str, dict] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: dict[str, int] = {}
        self._first_log_ns = _NEVER_NS
        self._last_log_ns = 0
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
        self.message_counts[topic] = 0
        return cid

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
        self._sequence[cid] += 1
        log_time_ns = int(log_time_ns)
        self._writer.add_message(channel_id=cid, log_time=log_time_ns, data=bytes(data),
                                 publish_time=int(publish_time_ns),
                                 sequence=self._sequence[cid])
        self.message_counts[topic] += 1
        self._first_log_ns = min(self._first_log_ns, log_time_ns)
        self._last_log_ns = max(self._last_log_ns, log_time_ns)
        wall = time.time_ns()
        if self._wall_first_ns is None:
            self._wall_first_ns = wall
        self._wall_last_ns = wall

    def bag_metadata(self) -> dict:
        """rosbag2's bag metadata (version 9) of the file so far, as a YAML-ready dict."""
        count = sum(self.message_counts.values())
        start = self._first_log_ns if count else _NEVER_NS
        duration = self._last_log_ns - self._first_log_ns if count else 0
        name = self.path.name if self.path is not None else ""
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": meta, "message_count": self.message_counts[topic]}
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
