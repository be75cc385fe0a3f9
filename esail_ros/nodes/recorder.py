"""`esail-recorder`: the recorder node `esail_recorder`, MCAP written as rosbag2 does.

It subscribes with serialized (raw CDR) subscriptions to every /esail topic,
/diagnostics and /clock: the service's own topics from the start (so nothing of
a run is missed), any other matching topic when a periodic scan of the ROS graph
finds it. The file has profile ``ros2``, ``ros2msg`` schemas built from the
installed .msg files, ``cdr`` messages, and channel metadata
``offered_qos_profiles`` (and ``topic_type_hash``). ``log_time`` is the receive
time (wall clock, ns since the epoch); ``publish_time`` is the header stamp
(simulation time) for stamped types, else the receive time.

The file is finished (summary and index written) in a ``finally`` on SIGINT and
SIGTERM. Chunks are closed and flushed every ``flush_period_s`` and whenever they
reach ``chunk_size_bytes``, so after a SIGKILL everything but the last open chunk
is readable sequentially.
"""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Sequence
from datetime import datetime
from pathlib import Path
from typing import IO

from mcap.writer import CompressionType, Writer

from msgs_util import names, schemas

from . import case_label, params_files_from_argv, run_node

NODE_PARAMETERS: dict[str, object] = {
    "output": "",
    "rescan_period_s": 1.0,
    "flush_period_s": 1.0,
    "chunk_size_bytes": 262144,
    "compression": "zstd",
    "executor": "events",
}
LIBRARY = "esail_ros recorder"
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


class Ros2McapWriter:
    """MCAP writer with rosbag2's ros2 profile, by composition over `mcap.writer.Writer`.

    Caches schema and channel ids; a context manager; `finish()` is safe to call twice.

    Parameters
    ----------
    output : path of the file (parent directories are created) or a binary stream.
    chunk_size_bytes : uncompressed size at which a chunk is closed.
    compression : 'zstd' | 'lz4' | 'none'.
    """

    def __init__(self, output: str | Path | IO[bytes], chunk_size_bytes: int = 262144,
                 compression: str = "zstd") -> None:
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
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self.message_counts: dict[str, int] = {}
        self.finished = False

    def __enter__(self) -> Ros2McapWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.finish()

    def channel_id(self, topic: str) -> int | None:
        """Channel id of ``topic`` if registered."""
        return self._channels.get(topic)

    def add_channel(self, topic: str, type_name: str, offered_qos_yaml: str = "",
                    type_hash: str = "") -> int:
        """Register (once) the schema of ``type_name`` and a channel for ``topic``."""
        if topic in self._channels:
            return self._channels[topic]
        sname = schemas.schema_name(type_name)
        if sname not in self._schemas:
            self._schemas[sname] = self._writer.register_schema(
                name=sname, encoding=schemas.SCHEMA_ENCODING,
                data=schemas.schema_text(type_name).encode())
        metadata = {"offered_qos_profiles": offered_qos_yaml}
        if type_hash:
            metadata["topic_type_hash"] = type_hash
        cid = self._writer.register_channel(
            topic=topic, message_encoding=schemas.MESSAGE_ENCODING,
            schema_id=self._schemas[sname], metadata=metadata)
        self._channels[topic] = cid
        self._sequence[cid] = 0
        self.message_counts[topic] = 0
        return cid

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Add one serialized message to the registered channel of ``topic``."""
        cid = self._channels[topic]
        self._sequence[cid] += 1
        self._writer.add_message(channel_id=cid, log_time=int(log_time_ns), data=bytes(data),
                                 publish_time=int(publish_time_ns),
                                 sequence=self._sequence[cid])
        self.message_counts[topic] += 1

    def flush(self) -> None:
        """Close the open chunk and flush it to the file (readable after a kill)."""
        if not self.finished:
            self._writer.flush()

    def finish(self) -> None:
        """Write the summary and index and close the file; safe to call twice."""
        if self.finished:
            return
        self.finished = True
        try:
            self._writer.finish()
        finally:
            if self._owns_stream:
                self._stream.close()


def cdr_stamp_ns(data: bytes) -> int | None:
    """Stamp (ns) at the start of a CDR payload whose type begins with a Header or Time."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nsec = struct.unpack_from(fmt, data, 4)
    return sec * 1_000_000_000 + nsec


def default_output(params_path: str | None) -> Path:
    """bags/<case>_<YYYYmmdd-HHMMSS>.mcap under the working directory."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("bags") / f"{case_label(params_path, '')}_{stamp}.mcap"


def make_node(argv: Sequence[str]):
    """Build the recorder node (rclpy must be initialised); it opens the output file."""
    from rclpy.node import Node

    from msgs_util import conversions as conv
    from msgs_util import qos

    class RecorderNode(Node):
        def __init__(self) -> None:
            super().__init__(names.RECORDER_NODE)
            for name, default in NODE_PARAMETERS.items():
                self.declare_parameter(name, default)
            g = self._param
            files = params_files_from_argv(argv)
            out = str(g("output")) or str(default_output(files[-1] if files else None))
            for name in ("rescan_period_s", "flush_period_s", "chunk_size_bytes"):
                if not float(g(name)) > 0:
                    raise ValueError(f"parameter '{name}' = {g(name)!r} of "
                                     f"{names.RECORDER_NODE}: must be > 0")
            self.writer = Ros2McapWriter(out, int(g("chunk_size_bytes")), str(g("compression")))
            self.output = Path(out)
            self._subs: dict[str, object] = {}
            self._types: dict[str, str] = {}
            self._stamped: dict[str, bool] = {}
            for topic, type_name in names.TOPIC_TYPES.items():
                if names.is_recorded(topic):
                    self._subscribe(topic, type_name, qos.recorder_profile(topic))
            self.create_timer(float(g("rescan_period_s")), self.rescan)
            self.create_timer(float(g("flush_period_s")), self.writer.flush)
            self.rescan()
            self.get_logger().info(f"recording to {self.output}")

        def _param(self, name: str):
            return self.get_parameter(name).value

        def _subscribe(self, topic: str, type_name: str, profile) -> None:
            try:
                cls = conv.message_class(type_name)
                schemas.schema_text(type_name)
            except (ValueError, ImportError, schemas.SchemaError) as exc:
                self.get_logger().warning(f"not recording {topic}: {exc}")
                self._subs[topic] = None
                return
            self._types[topic] = type_name
            self._stamped[topic] = schemas.header_stamp_offset(type_name) is not None
            self._subs[topic] = self.create_subscription(
                cls, topic, lambda data, t=topic: self._on_message(t, data), profile, raw=True)

        def rescan(self) -> None:
            """Subscribe to recorded topics that appeared since the last scan."""
            for topic, types in self.get_topic_names_and_types():
                if topic in self._subs or not names.is_recorded(topic) or not types:
                    continue
                offered = [i.qos_profile for i in self.get_publishers_info_by_topic(topic)]
                if not offered:
                    continue  # no publisher yet: its QoS decides ours, scan again later
                self._subscribe(topic, types[0],
                                qos.subscription_profile(offered, qos.RECORDER_DEPTH))

        def _register(self, topic: str) -> None:
            type_name = self._types[topic]
            infos = self.get_publishers_info_by_topic(topic)
            offered = [i.qos_profile for i in infos] or [qos.profile_for(topic)]
            self.writer.add_channel(topic, type_name, qos.offered_qos_profiles_yaml(offered),
                                    schemas.type_hash(type_name))

        def _on_message(self, topic: str, data: bytes) -> None:
            log_ns = time.time_ns()
            if self.writer.finished:
                return
            if self.writer.channel_id(topic) is None:
                self._register(topic)
            pub_ns = cdr_stamp_ns(data) if self._stamped[topic] else None
            self.writer.write(topic, data, log_ns, pub_ns if pub_ns is not None else log_ns)

    return RecorderNode()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `esail-recorder` (exit 2 if it cannot start)."""
    t0 = time.monotonic()

    def report(node, _stop) -> int:
        node.writer.finish()
        counts = node.writer.message_counts
        print(f"esail-recorder: {sum(counts.values())} messages on {len(counts)} topics in "
              f"{time.monotonic() - t0:.1f} s -> {node.output}", flush=True)
        return 0

    return run_node("esail-recorder", argv, make_node, (ValueError, OSError),
                    on_stopped=report, on_exit=lambda node: node.writer.finish())

if __name__ == "__main__":
    sys.exit(main())
