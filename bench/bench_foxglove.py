"""Benchmark: the Foxglove bridge's cost to the lockstep service, and what it forwards.

    python bench/bench_foxglove.py [--duration 100] [--case E] [--repeat 1]
                                   [--view layout|all] [--keep-recording PATH]

Runs ``esail launch CASE --duration D`` (simulator, controller, recorder) without the
bridge, then with ``--foxglove`` and one client (written here with ``websockets``)
reading all it is sent, ``--repeat`` times alternately. The client subscribes to the
channels the shipped layout shows (``--view layout``, the default: the topics named in
foxglove/esail.json, and /tf, which its 3-D panel follows) or to every channel
(``--view all``). Prints, per run, the simulator's own wall time of the run (first tick to
stop, from its log), the CPU seconds of each node process and of the client's thread,
and, for the bridge runs, the message frames and bytes the client received and their
rate per wall second; then the wall-time ratio with / without the bridge (target
<= 1.1): the median of the pairs' ratios (each pair adjacent in time), each pair's
ratio, and the ratio of the medians. ``--keep-recording`` keeps
the last bridge run's recording (the README's picture is rendered from such a file).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SUBPROTOCOL = "foxglove.sdk.v1"
#: Wall period of the sampling of the node processes' CPU times, s.
CPU_SAMPLE_PERIOD_S = 0.2
CLOCK_TICKS_PER_S = os.sysconf("SC_CLK_TCK")
#: The simulator's last log line of a run: sim time, reason, its own wall time.
STOP_RE = re.compile(r"stopped at t = ([0-9.eE+-]+) s: (\w+) after ([0-9.]+) s wall")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Client(threading.Thread):
    """A Foxglove client in a thread: subscribes to every channel, counts what it reads."""

    def __init__(self, port: int, view: set[str] | None = None) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.view = view  # topics to subscribe to (None: every channel)
        self.frames = self.bytes = 0
        self.topics: set[str] = set()
        self.first_s = self.last_s = None
        self.stop = False
        self.error: str | None = None
        self.cpu_s = 0.0  # this thread's CPU time over its session
        self.pending: list[str] = []  # control messages to send

    def run(self) -> None:
        c0 = time.thread_time()
        try:
            asyncio.run(self._session())
        except Exception as exc:  # noqa: BLE001 - reported with the figures
            self.error = repr(exc)
        self.cpu_s = time.thread_time() - c0

    async def _session(self) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed

        deadline = time.monotonic() + 120
        while True:
            try:
                ws = await connect(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                                   max_size=None)
                break
            except OSError:
                if self.stop or time.monotonic() > deadline:
                    return
                await asyncio.sleep(0.1)
        subscribed = set()

        async def close_when_stopped() -> None:
            while not self.stop:
                await asyncio.sleep(0.5)
            await ws.close()

        # one task for the stop, not a timeout per frame: the client shares the two
        # cores with the lockstep, so its own cost per frame is kept small
        watcher = asyncio.create_task(close_when_stopped())
        async with ws:
            try:
                async for frame in ws:
                    self._on_frame(frame, subscribed)
                    while self.pending:
                        await ws.send(self.pending.pop(0))
            except ConnectionClosed:
                pass  # the bridge stopped at the end of the run
        watcher.cancel()

    def _on_frame(self, frame: str | bytes, subscribed: set[int]) -> None:
        """Count a data frame; answer an advertisement with a subscription (queued in
        `pending` for the session to send)."""
        if isinstance(frame, str):
            m = json.loads(frame)
            if m["op"] == "advertise":
                new = [c for c in m["channels"] if c["id"] not in subscribed
                       and (self.view is None or c["topic"] in self.view)]
                subscribed.update(c["id"] for c in new)
                self.topics.update(c["topic"] for c in new)
                self.pending.append(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": c["id"], "channelId": c["id"]} for c in new]}))
        elif frame[0] == 1:  # message data
            self.frames += 1
            self.bytes += len(frame) - 13
            now = time.monotonic()
            self.first_s = self.first_s or now
            self.last_s = now


def _child_cpu_s(parent_pid: int) -> dict[int, tuple[str, float]]:
    """pid -> (node module, user + system CPU s) of the live children of `parent_pid`."""
    found = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[1]) != parent_pid:
                continue
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        node = next((a.decode().rsplit(".", 1)[1] for a in argv
                     if a.startswith(b"esail_ros.nodes.")), d.name)
        found[int(d.name)] = (node, (int(fields[11]) + int(fields[12])) / CLOCK_TICKS_PER_S)
    return found


def layout_topics(layout: Path = ROOT / "foxglove" / "esail.json") -> set[str]:
    """The topics the layout's panels show: every absolute topic name quoted in it, or
    ending a message path ("/esail/tethers/libration.position[0]"), and /tf."""
    text = layout.read_text()
    return set(re.findall(r'"(/[A-Za-z0-9_/]+?)(?=[".{\[])', text)) | {"/tf"}


def run_launch(case: str, duration_s: float, workdir: Path, foxglove: bool,
               view: set[str] | None = None) -> dict:
    """One `esail launch`; returns the simulator's wall time and the client's counts."""
    label = "bridge" if foxglove else "plain"
    bag = workdir / f"{label}.mcap"
    cmd = [sys.executable, "-m", "esail_ros.cli", "launch", case, "--duration",
           str(duration_s), "--out", str(bag), "--quiet"]
    client = None
    if foxglove:
        port = _free_port()
        cmd += ["--foxglove", "--port", str(port)]
        client = Client(port, view)
        client.start()
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    output: list[str] = []
    reader = threading.Thread(target=lambda: output.extend(proc.communicate()), daemon=True)
    reader.start()
    node_cpu_s: dict[int, tuple[str, float]] = {}  # pid -> (node, latest CPU s)
    while proc.poll() is None:
        for pid, (node, cpu_s) in _child_cpu_s(proc.pid).items():
            # an exited child (a zombie until reaped) has no command line: keep its name
            node_cpu_s[pid] = (node_cpu_s[pid][0] if node.isdigit() and pid in node_cpu_s
                               else node, cpu_s)
        time.sleep(CPU_SAMPLE_PERIOD_S)
    reader.join()
    stdout, stderr = output if len(output) == 2 else ("", "")
    total = time.monotonic() - t0
    if client is not None:
        client.stop = True
        client.join(timeout=10)
    log = (workdir / f"{label}_logs" / "simulator.log").read_text()
    m = STOP_RE.search(log)
    if proc.returncode != 0 or m is None:
        raise SystemExit(f"{label} run failed (exit {proc.returncode}):\n{stdout}"
                         f"{stderr}\n{log[-2000:]}")
    out = {"label": label, "wall_s": float(m.group(3)), "sim_s": float(m.group(1)),
           "stop": m.group(2), "launch_s": total, "bag": bag,
           "cpu_s": {n: c for n, c in sorted(node_cpu_s.values())}}
    if client is not None:
        out["cpu_s"]["client"] = client.cpu_s
        out.update(frames=client.frames, bytes=client.bytes, topics=len(client.topics),
                   client_error=client.error,
                   client_span_s=(client.last_s - client.first_s) if client.first_s else 0.0)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", default="E")
    ap.add_argument("--duration", type=float, default=100.0, help="simulated time, s")
    ap.add_argument("--repeat", type=int, default=1, help="pairs of runs (alternated)")
    ap.add_argument("--view", choices=("layout", "all"), default="layout",
                    help="channels the client subscribes to (module docstring)")
    ap.add_argument("--keep-recording", default="", help="copy the bridge run's MCAP here")
    args = ap.parse_args()
    view = layout_topics() if args.view == "layout" else None
    print("client view: " + ("every channel" if view is None else ", ".join(sorted(view))))
    plain, bridge = [], []
    with tempfile.TemporaryDirectory(prefix="bench_foxglove_") as tmp:
        for k in range(args.repeat):
            for foxglove, runs in ((False, plain), (True, bridge)):
                work = Path(tmp) / f"{k}"
                work.mkdir(exist_ok=True)
                r = run_launch(args.case, args.duration, work, foxglove, view)
                runs.append(r)
                line = (f"{r['label']:<7} run {k + 1}: simulator {r['wall_s']:7.2f} s wall for "
                        f"{r['sim_s']:.2f} s simulated ({r['stop']}), launch {r['launch_s']:.1f} s"
                        "; CPU s " + ", ".join(f"{n} {c:.1f}" for n, c in r["cpu_s"].items()))
                if foxglove:
                    rate = r["frames"] / r["wall_s"]
                    line += (f"; client: {r['frames']} frames, {r['bytes'] / 1e6:.1f} MB on "
                             f"{r['topics']} channels, {rate:.0f} frames/s "
                             f"({r['bytes'] / 1e6 / r['wall_s']:.2f} MB/s) over the run")
                    if r["client_error"]:
                        line += f" [client error: {r['client_error']}]"
                print(line, flush=True)
        if args.keep_recording:
            Path(args.keep_recording).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(bridge[-1]["bag"], args.keep_recording)
            print(f"recording of the last bridge run: {args.keep_recording}")
    # each pair's runs are adjacent in time, so its ratio cancels the machine's drift
    # (the runs without the bridge of one invocation ranged 12.5-20.1 s); the ratio of
    # the medians mixes runs minutes apart
    pair_ratios = [b["wall_s"] / p["wall_s"] for p, b in zip(plain, bridge, strict=True)]
    ratio_of_medians = statistics.median(b["wall_s"] for b in bridge) / statistics.median(
        p["wall_s"] for p in plain)
    pairs = ", ".join(f"{r:.3f}" for r in pair_ratios)
    print(f"Case {args.case}, {args.duration:g} s: wall time with the bridge and one client / "
          f"without = {statistics.median(pair_ratios):.3f} (target <= 1.1; median of "
          f"{args.repeat} alternated pairs: {pairs}; ratio of the medians "
          f"{ratio_of_medians:.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
