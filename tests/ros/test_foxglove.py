"""The Foxglove bridge end to end: real nodes over DDS, a real WebSocket client.

The client is written here with the ``websockets`` library and speaks the protocol of
the foxglove-sdk server (subprotocol ``foxglove.sdk.v1``: JSON text frames for the
control plane, binary frames for messages, time and service responses). Messages are
decoded with mcap_ros2's dynamic decoder fed with the schema text the server
advertised, and compared with the simultaneous recording of the project's recorder.
"""

from __future__ import annotations

import asyncio
import json
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import UInt8
from std_srvs.srv import SetBool, Trigger
from websockets.asyncio.client import connect

from esail_ros.nodes import foxglove as bridge
from msgs_util import names, schemas, tf

from .conftest import needs_core, rel, ros_env, short_params

pytestmark = needs_core
# foxglove-sdk has wheels for Python >= 3.11 only (pyproject.toml)
pytest.importorskip("foxglove", reason="foxglove-sdk needs Python >= 3.11")

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA, OP_TIME, OP_SERVICE_RESPONSE = 1, 2, 3
CLIENT_OP_MESSAGE_DATA, CLIENT_OP_SERVICE_CALL = 1, 2
CONTROL_PERIOD_NS = 10_000_000
LISTENING_RE = re.compile(r"listening on ws://([0-9.]+):(\d+)")


def _bridge_port(procs, key: str = "foxglove", seconds: float = 120.0) -> int:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        m = LISTENING_RE.search(procs.log(key))
        if m:
            return int(m.group(2))
        assert procs.procs[key].poll() is None, procs.log(key)
        time.sleep(0.1)
    raise AssertionError(f"the bridge did not start: {procs.log(key)}")


class FoxgloveClient:
    """A minimal client of the protocol; a background task files every frame it reads."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.server_info: dict = {}
        self.channels: dict[str, dict] = {}
        self.services: dict[str, dict] = {}
        self.times_ns: list[int] = []
        #: subscription id -> [(log time ns, payload)]
        self.messages: dict[int, list[tuple[int, bytes]]] = {}
        self.responses: dict[int, tuple[str, bytes]] = {}
        self.failures: dict[int, str] = {}
        self._task = asyncio.create_task(self._read())

    async def _read(self) -> None:
        async for frame in self.ws:
            if isinstance(frame, str):
                m = json.loads(frame)
                if m["op"] == "serverInfo":
                    self.server_info = m
                elif m["op"] == "advertise":
                    self.channels.update({rel(c["topic"]): c for c in m["channels"]})
                elif m["op"] == "advertiseServices":
                    self.services.update({s["name"]: s for s in m["services"]})
                elif m["op"] == "serviceCallFailure":
                    self.failures[m["callId"]] = m["message"]
                continue
            op = frame[0]
            if op == OP_MESSAGE_DATA:
                sub_id, log_ns = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(sub_id, []).append((log_ns, bytes(frame[13:])))
            elif op == OP_TIME:
                self.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
            elif op == OP_SERVICE_RESPONSE:
                _sid, call_id, n = struct.unpack_from("<III", frame, 1)
                self.responses[call_id] = (frame[13:13 + n].decode(), bytes(frame[13 + n:]))

    async def until(self, cond, seconds: float, what: str) -> None:
        deadline = time.monotonic() + seconds
        while not cond():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            await asyncio.sleep(0.02)

    async def quiet_time(self, quiet_s: float, seconds: float) -> int:
        """The broadcast time once no new time frame has come for ``quiet_s`` (wall)."""
        deadline = time.monotonic() + seconds
        count, since = len(self.times_ns), time.monotonic()
        while time.monotonic() - since < quiet_s:
            assert time.monotonic() < deadline, "the broadcast time never settled"
            await asyncio.sleep(0.05)
            if len(self.times_ns) != count:
                count, since = len(self.times_ns), time.monotonic()
        return self.times_ns[-1]

    async def subscribe(self, topics: dict[int, str]) -> None:
        await self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": sid, "channelId": self.channels[t]["id"]} for sid, t in topics.items()]}))

    async def call(self, name: str, call_id: int, request, response_cls, seconds: float = 30.0):
        payload = serialize_message(request)
        service_id = self.services[name]["id"]
        await self.ws.send(struct.pack("<BIII", CLIENT_OP_SERVICE_CALL, service_id, call_id, 3)
                           + b"cdr" + payload)
        await self.until(lambda: call_id in self.responses or call_id in self.failures,
                         seconds, f"the answer of {name}")
        assert call_id not in self.failures, self.failures[call_id]
        encoding, data = self.responses[call_id]
        assert encoding == "cdr"
        return deserialize_message(data, response_cls)

    def decoder(self, topic: str):
        ch = self.channels[topic]
        return generate_dynamic(ch["schemaName"], ch["schema"])[ch["schemaName"]]

    def close(self) -> None:
        self._task.cancel()


def _recorded(bag: Path) -> dict[str, dict[int, list[bytes]]]:
    """topic -> publish time (the header stamp) -> the recorded CDR payloads."""
    out: dict[str, dict[int, list[bytes]]] = {}
    with bag.open("rb") as f:
        for _schema, ch, msg in make_reader(f).iter_messages():
            out.setdefault(rel(ch.topic), {}).setdefault(msg.publish_time, []).append(msg.data)
    return out


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _start_service(procs, tmp_path: Path, duration_s: float, bridge: tuple[str, ...] = (),
                   real_time_factor: float = 0.0):
    """The service with the bridge; ``real_time_factor`` > 0 paces the simulator (0: as
    fast as it computes)."""
    params = short_params(tmp_path, shared={"dt_s": 0.002, "end_time_s": duration_s})
    bag = tmp_path / "live.mcap"
    procs.node("recorder", "recorder", params, f"output:={bag}")
    procs.node("foxglove", "foxglove", params, "port:=0", *bridge)
    procs.node("controller", "controller", params)
    sim = procs.node("simulator", "simulator", params, "wait_for_subscribers:=true",
                     f"real_time_factor:={real_time_factor}")
    return bag, sim


def _listening_tcp(pid: int) -> list[tuple[str, int]]:
    """(local address hex, port) of the TCP sockets in LISTEN state the process owns."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == "0A" and inode in inodes:  # 0A: TCP_LISTEN
                addr, port = local.split(":")
                out.append((addr, int(port, 16)))
    return out


@pytest.mark.timeout(900)
def test_live_view_advertises_forwards_the_recording_and_controls_the_simulator(
        tmp_path, procs):
    # paced at real time: the frames a client gets are a stream at display rate (at most
    # stream_rate_hz a wall second), so their count follows the run's wall time: unpaced, a
    # faster machine's 3-s run gave the client 12 clouds, too few for the comparison below
    bag, sim = _start_service(procs, tmp_path, duration_s=3.0, real_time_factor=1.0)
    port = _bridge_port(procs)
    # bind address: the only listening TCP socket of the bridge is on loopback
    listening = _listening_tcp(procs.procs["foxglove"].pid)
    assert listening == [("0100007F", port)], listening
    seen: dict = {}

    async def session() -> None:
        # no keepalive pings: a loaded machine must not close the session for a late pong
        async with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                           max_size=None, ping_interval=None) as ws:
            assert ws.subprotocol == SUBPROTOCOL
            c = FoxgloveClient(ws)
            want = set(names.TOPIC_TYPES) | {tf.TF_TOPIC}
            await c.until(lambda: want <= set(c.channels) and len(c.services) == 3, 30,
                          "the advertisements")
            assert {"time", "services", "clientPublish"} <= set(c.server_info["capabilities"])
            for topic, type_name in names.TOPIC_TYPES.items():
                ch = c.channels[topic]
                assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg"), topic
                assert ch["schemaName"] == type_name
                assert ch["schema"] == schemas.schema_text(type_name), topic
            assert c.channels[tf.TF_TOPIC]["schemaName"] == tf.TF_MESSAGE_TYPE
            assert set(c.services) == {f"{names.DEFAULT_NAMESPACE}/{names.SIMULATOR_NODE}/{s}"
                                       for s in ("pause", "step", "reset")}
            subs = {1: names.TETHER_POINTS, 2: names.HUB_ODOM, 3: tf.TF_TOPIC,
                    4: names.FAULT_STATUS}
            await c.subscribe(subs)
            # the broadcast time follows the simulation
            # (/clock is a stream: at most stream_rate_hz time frames per wall second, so
            # a fast run may cover 0.5 s of sim time in four frames; wait for five)
            await c.until(lambda: len(set(c.times_ns)) >= 5 and c.times_ns[-1] >= 500_000_000,
                          400, "five time frames and sim time 0.5 s")
            assert c.times_ns == sorted(c.times_ns)
            await c.until(lambda: len(c.messages.get(1, [])) >= 5, 30, "point clouds")

            base = f"{names.DEFAULT_NAMESPACE}/{names.SIMULATOR_NODE}"
            answer = await c.call(f"{base}/pause", 1, SetBool.Request(data=True),
                                  SetBool.Response)
            assert answer.success, answer.message
            paused_at = await c.quiet_time(1.0, 60)  # what was in flight has arrived
            await asyncio.sleep(1.5)
            assert c.times_ns[-1] == paused_at, "sim time advanced while paused"
            answer = await c.call(f"{base}/step", 2, Trigger.Request(), Trigger.Response)
            assert answer.success, answer.message
            await c.until(lambda: c.times_ns[-1] > paused_at, 30, "the step")
            assert await c.quiet_time(1.5, 60) - paused_at == CONTROL_PERIOD_NS
            seen["paused_at"] = paused_at

            # jam tether 2 through a client channel, as the layout's Publish panel does
            await ws.send(json.dumps({"op": "advertise", "channels": [{
                "id": 1, "topic": names.resolve(names.FAULT_JAM), "encoding": "cdr",
                "schemaName": "std_msgs/msg/UInt8"}]}))
            await asyncio.sleep(0.3)
            await ws.send(struct.pack("<BI", CLIENT_OP_MESSAGE_DATA, 1)
                          + serialize_message(UInt8(data=2)))
            status = c.decoder(names.FAULT_STATUS)
            await c.until(lambda: any(list(status(d).data) == [0, 1, 0, 0]
                                      for _, d in c.messages.get(4, [])), 30,
                          "tether 2 jammed on /esail/fault/status")
            answer = await c.call(f"{base}/pause", 3, SetBool.Request(data=False),
                                  SetBool.Response)
            assert answer.success
            await c.until(lambda: c.times_ns[-1] >= 3_000_000_000, 400, "the end time")
            await asyncio.sleep(1.0)
            c.close()
            seen["messages"] = {subs[k]: v for k, v in c.messages.items()}
            seen["decoders"] = {t: c.decoder(t) for t in subs.values()}

    asyncio.run(session())
    assert sim.wait(timeout=60) == 0, procs.log("simulator")
    procs.stop("controller")
    assert procs.stop("recorder", signal.SIGTERM) == 0, procs.log("recorder")
    recorded = _recorded(bag)

    # every forwarded point cloud and odometry is the recorded message of its stamp
    for topic in (names.TETHER_POINTS, names.HUB_ODOM):
        frames = seen["messages"][topic]
        assert len(frames) >= 20, topic
        decode = seen["decoders"][topic]
        for log_ns, data in frames:
            stamp = _stamp_ns(decode(data).header.stamp)
            assert log_ns == stamp  # the message's time in the app is its stamp
            assert data in recorded[topic].get(stamp, []), f"{topic} at {stamp} ns"
    # the odometry of the step is there once: paused, stepped, the next tick
    step_stamp = seen["paused_at"] + CONTROL_PERIOD_NS
    assert step_stamp in recorded[names.HUB_ODOM]
    # /tf: the hub's pose of the recorded odometry of the same stamp
    odom_type = names.TOPIC_TYPES[names.HUB_ODOM]
    odom_decode = generate_dynamic(odom_type, schemas.schema_text(odom_type))[odom_type]
    tf_frames = seen["messages"][tf.TF_TOPIC]
    assert len(tf_frames) >= 20
    for log_ns, data in tf_frames:
        msg = seen["decoders"][tf.TF_TOPIC](data)
        hub, body = msg.transforms
        assert (hub.header.frame_id, hub.child_frame_id, body.child_frame_id) == (
            "heliocentric", "esail_hub_inertial", "esail_body")
        stamp = _stamp_ns(hub.header.stamp)
        assert stamp == log_ns == _stamp_ns(body.header.stamp)
        pose = odom_decode(recorded[names.HUB_ODOM][stamp][0]).pose.pose
        t, q = hub.transform.translation, body.transform.rotation
        assert (t.x, t.y, t.z) == (pose.position.x, pose.position.y, pose.position.z)
        o = pose.orientation
        assert (q.x, q.y, q.z, q.w) == (o.x, o.y, o.z, o.w)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.timeout(900)
def test_a_client_that_stops_reading_never_stalls_the_launched_service(tmp_path):
    """`esail launch --foxglove`: a client subscribes to everything, then reads nothing;
    the run still reaches its end time and the launch exits 0. 20 s of simulated time
    at 100 Hz publishing is ~10 MB, more than the socket buffers hold, so the server's
    per-client queue fills and drops."""
    params = short_params(tmp_path, shared={"dt_s": 0.002, "end_time_s": 20.0})
    port = _free_port()
    launch = subprocess.Popen(
        [sys.executable, "-m", "esail_ros.cli", "launch", str(params), "--foxglove",
         "--port", str(port), "--rate", "100", "--out", str(tmp_path / "slow.mcap"),
         "--quiet"],
        env=ros_env(), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, start_new_session=True)
    try:
        async def stalled_client() -> int:
            deadline = time.monotonic() + 400
            while True:
                try:
                    ws = await connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                                       max_size=None, max_queue=1, ping_interval=None)
                    break
                except OSError:
                    assert launch.poll() is None and time.monotonic() < deadline
                    await asyncio.sleep(0.2)
            channels: dict[str, dict] = {}
            while set(channels) < set(names.TOPIC_TYPES):
                m = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if m["op"] == "advertise":
                    channels.update({rel(c["topic"]): c for c in m["channels"]})
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in enumerate(channels.values())]}))
            # read nothing more: the TCP window fills, the server must drop, not wait
            while launch.poll() is None:
                await asyncio.sleep(0.2)
            ws.transport.abort()
            return launch.returncode

        code = asyncio.run(asyncio.wait_for(stalled_client(), 850))
        out = launch.stdout.read()
        assert code == 0, out
        assert "end_time" in out, out
    finally:
        if launch.poll() is None:
            launch.send_signal(signal.SIGINT)
            try:
                launch.wait(timeout=30)
            except subprocess.TimeoutExpired:
                launch.kill()
                launch.wait()


@pytest.mark.timeout(120)
def test_bridge_binds_another_address_only_when_asked(tmp_path, procs):
    params = short_params(tmp_path)
    procs.node("foxglove", "foxglove", params, "port:=0", "host:=0.0.0.0")
    port = _bridge_port(procs)
    assert _listening_tcp(procs.procs["foxglove"].pid) == [("00000000", port)]
    # a bad port is refused at start, naming the parameter (exit 2)
    bad = procs.node("bad", "foxglove", params, "port:=70000")
    assert bad.wait(timeout=60) == 2
    assert "parameter 'port' = 70000" in procs.log("bad")
    launch = subprocess.run([sys.executable, "-m", "esail_ros.cli", "launch", "E",
                             "--foxglove", "--port", "70000"], env=ros_env(), cwd=tmp_path,
                            capture_output=True, text=True, timeout=60)
    assert launch.returncode == 2
    assert launch.stderr.strip() == "esail launch: --port 70000: must be 0..65535"


def _bridge_subscribes(peer, topic: str) -> bool:
    """Whether the bridge has a ROS subscription on topic (the DDS graph): its node's
    (the events) or its streams node's."""
    return any(i.node_name in (bridge.NODE_NAME, bridge.STREAMS_NODE_NAME)
               for i in peer.node.get_subscriptions_info_by_topic(names.resolve(topic)))


@pytest.mark.timeout(180)
def test_bridge_subscribes_to_a_topic_only_while_a_client_watches_it(tmp_path, procs, peer):
    params = short_params(tmp_path)
    procs.node("foxglove", "foxglove", params, "port:=0")
    port = _bridge_port(procs)

    def settles(cond, what: str) -> None:  # discovery on loopback: well within seconds
        assert peer.spin(30.0, until=cond), f"timed out: {what}"

    # no client: only /clock (the server time while no per-tick stream is watched)
    settles(lambda: _bridge_subscribes(peer, names.CLOCK), "the /clock subscription")
    assert not any(_bridge_subscribes(peer, t) for t in names.TOPIC_TYPES if t != names.CLOCK)

    async def session() -> None:
        async with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL],
                           max_size=None, ping_interval=None) as ws:
            c = FoxgloveClient(ws)
            await c.until(lambda: names.TETHER_POINTS in c.channels, 30, "the channels")
            # connected, subscribed to nothing: still nothing but /clock
            await asyncio.sleep(1.0)
            assert not _bridge_subscribes(peer, names.TETHER_POINTS)
            await c.subscribe({1: names.TETHER_POINTS, 2: tf.TF_TOPIC})
            for topic in (names.TETHER_POINTS, names.HUB_ODOM):  # /tf needs the odometry
                await c.until(lambda t=topic: _bridge_subscribes(peer, t), 30, f"{topic} on")
            assert not _bridge_subscribes(peer, names.TETHER_LIBRATION)
            # the odometry's stamps are now the server time: /clock is let go
            await c.until(lambda: not _bridge_subscribes(peer, names.CLOCK), 30, "/clock off")
            await ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [1, 2]}))
            for topic in (names.TETHER_POINTS, names.HUB_ODOM):
                await c.until(lambda t=topic: not _bridge_subscribes(peer, t), 30,
                              f"{topic} off")
            await c.until(lambda: _bridge_subscribes(peer, names.CLOCK), 30, "/clock again")
            await c.subscribe({3: names.HUB_ODOM})
            await c.until(lambda: _bridge_subscribes(peer, names.HUB_ODOM), 30, "odom again")
            c.close()
        # the client left without unsubscribing: the bridge lets the topic go
    asyncio.run(session())
    settles(lambda: not _bridge_subscribes(peer, names.HUB_ODOM), "odom off at disconnect")
    assert _bridge_subscribes(peer, names.CLOCK)
