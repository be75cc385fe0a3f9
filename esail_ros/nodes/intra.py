"""Intra-process delivery of serialized messages between the nodes of one process (the
composed mode, `esail_ros.nodes.composed`), as rclcpp's intra-process communication does
it for the nodes of a component container (rclpy has none).

What rclcpp specifies, and what is done here the same way:

- A message published on a publisher of the process goes straight to every subscription
  of the process on that topic whose QoS it matches (volatile durability only: a
  transient-local publisher keeps going over DDS, as rclcpp disables intra-process
  delivery for it), without DDS. Here the message is the same serialized CDR the node
  publishes raw, and the subscription's callback gets those bytes (``raw=True``
  subscriptions; a typed subscription keeps receiving over DDS).
- It is also published on DDS only if the publisher has more matched subscriptions than
  the process's own (rclcpp: ``get_subscription_count() >
  get_intra_process_subscription_count()``): a subscriber outside the process (another
  process, or a typed subscription here) gets it as before; with none, DDS is skipped.
- A subscription of the process drops the DDS copy of a message it got in-process
  (rclcpp: by the sender's GID, ``matches_any_intra_process_publishers``; rclpy gives no
  GID, so here by the bytes: each subscription keeps a count of the messages delivered
  in-process that also went to DDS, and a DDS message equal to one of them is that
  copy).
- Delivery is deferred as in rclcpp (a buffer and the executor), never inside
  ``publish``: the callbacks run after the executor's callback that published returns,
  in publishing order, from `IntraProcess.spin` (the composed process's spin loop).

Every publisher and subscription still exists on DDS, so the ROS graph, the start gate
and the recorder's handshake are unchanged; what goes is the serialization through DDS,
the take and the executor's dispatch of each per-tick message.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable

from msgs_util import qos

#: Longest a drain of the in-process queue runs before the executor gets its turn (timers,
#: services, DDS messages), wall s: the latency they may see (the watchdog's period). A
#: turn of the EventsExecutor with nothing to wait for costs 120 us wall, 70 us CPU, and
#: more under load (0.8 ms a turn in a composed Case E run at load 2-3, py-spy).
DRAIN_SLICE_S = 0.05
#: Messages per subscription remembered as "also sent on DDS", waiting for their DDS copy
#: (a copy that never comes, e.g. not matched yet, ages out).
PENDING_MAX = 4096
#: After the process's own subscriptions on a topic change, every message of the topic
#: also goes to DDS this long (wall s), whatever the counts: a new subscription is counted
#: before DDS has matched it, and an outside subscriber must not miss messages meanwhile.
SETTLE_S = 0.5


class _LocalSubscription:
    """A raw subscription of an adopted node: its callback and the DDS copies to drop."""

    __slots__ = ("callback", "pending", "subscription")

    def __init__(self, subscription, callback: Callable[[bytes], None]) -> None:
        self.subscription = subscription
        self.callback = callback
        #: bytes -> how many of them were sent in-process and on DDS, copy not yet seen
        self.pending: dict[bytes, int] = {}

    def from_dds(self, data: bytes) -> None:
        """The subscription's DDS callback: a copy of an in-process message is dropped."""
        pending = self.pending
        if pending:
            n = pending.get(data)
            if n is not None:
                if n == 1:
                    del pending[data]
                else:
                    pending[data] = n - 1
                return
        self.callback(data)

    def sent_on_dds(self, data: bytes) -> None:
        pending = self.pending
        pending[data] = pending.get(data, 0) + 1
        if len(pending) > PENDING_MAX:
            del pending[next(iter(pending))]


class _LocalPublisher:
    """A publisher of an adopted node: the local subscriptions its QoS matches."""

    __slots__ = ("local", "profile")

    def __init__(self, profile) -> None:
        self.profile = profile
        self.local: tuple[_LocalSubscription, ...] = ()


class IntraProcess:
    """The in-process delivery of one process's nodes (`adopt` each before spinning)."""

    def __init__(self) -> None:
        #: absolute topic -> the raw subscriptions of adopted nodes on it
        self._subs: dict[str, list[_LocalSubscription]] = {}
        #: absolute topic -> the publishers of adopted nodes on it
        self._pubs: dict[str, list[_LocalPublisher]] = {}
        #: absolute topic -> until when (monotonic s) every message also goes to DDS
        self._settle_until: dict[str, float] = {}
        self._queue: collections.deque = collections.deque()
        self._wake = None  # the Future the spin loop waits on
        #: messages delivered in-process, and those of them also published on DDS
        self.delivered = 0
        self.also_on_dds = 0

    # ------------------------------------------------------------ wiring
    def adopt(self, node) -> None:
        """Deliver in-process between ``node`` and the nodes adopted before or after it:
        its raw subscriptions (now and later) receive in-process, its publishers (now and
        later) publish raw messages in-process."""
        for sub in list(node.subscriptions):
            self._add_subscription(sub)
        for pub in list(node.publishers):
            self._wrap_publisher(pub)
        create_sub, destroy_sub = node.create_subscription, node.destroy_subscription
        create_pub = node.create_publisher

        def create_subscription(*args, **kwargs):
            sub = create_sub(*args, **kwargs)
            self._add_subscription(sub)
            return sub

        def destroy_subscription(sub) -> bool:
            self._remove_subscription(sub)
            return destroy_sub(sub)

        def create_publisher(*args, **kwargs):
            pub = create_pub(*args, **kwargs)
            self._wrap_publisher(pub)
            return pub

        node.create_subscription = create_subscription
        node.destroy_subscription = destroy_subscription
        node.create_publisher = create_publisher

    def _changed(self, topic: str) -> None:
        """The process's subscriptions on ``topic`` changed: each publisher's list of
        those it delivers to (QoS matched) again, and DDS for every message a while."""
        self._settle_until[topic] = time.monotonic() + SETTLE_S
        subs = self._subs.get(topic, [])
        for out in self._pubs.get(topic, []):
            out.local = tuple(s for s in subs
                              if qos.accepts(s.subscription.qos_profile, [out.profile]))

    def _add_subscription(self, sub) -> None:
        if not sub.raw or sub.qos_profile.durability != qos.DurabilityPolicy.VOLATILE:
            return  # a typed or latched subscription keeps receiving over DDS
        local = _LocalSubscription(sub, sub.callback)
        sub.callback = local.from_dds  # the executor reads it at each dispatch
        topic = sub.topic_name
        self._subs.setdefault(topic, []).append(local)
        self._changed(topic)

    def _remove_subscription(self, sub) -> None:
        topic = sub.topic_name
        self._subs[topic] = [s for s in self._subs.get(topic, []) if s.subscription is not sub]
        self._changed(topic)

    def _wrap_publisher(self, pub) -> None:
        if pub.qos_profile.durability != qos.DurabilityPolicy.VOLATILE:
            return  # transient local: DDS keeps the late joiners' samples
        topic = pub.topic_name
        out = _LocalPublisher(pub.qos_profile)
        self._pubs.setdefault(topic, []).append(out)
        self._changed(topic)
        dds_publish = pub.publish
        # the rclpy handle's own calls, without the context manager that guards them
        # against a destruction from another thread (3 of the 4 us of a count, 3.5 of
        # the 7.7 of a raw publish): these publishers outlive the spin loop
        count, publish_raw = pub.handle.get_subscription_count, pub.handle.publish_raw
        queue, settle_until = self._queue, self._settle_until

        def publish(msg) -> None:
            if type(msg) is not bytes:
                dds_publish(msg)  # a typed message: over DDS, as without this
                return
            local = out.local
            if local:
                if not queue:
                    wake = self._wake
                    if wake is not None and not wake.done():
                        wake.set_result(True)  # the spin loop drains it
                for s in local:
                    queue.append((s.callback, msg))
                self.delivered += len(local)
            # rclcpp's test: more matched subscriptions than the process's own
            if count() > len(local) or time.monotonic() < settle_until[topic]:
                for s in local:
                    s.sent_on_dds(msg)
                self.also_on_dds += 1
                publish_raw(msg)

        pub.publish = publish

    # ------------------------------------------------------------ delivery
    def drain(self, slice_s: float = DRAIN_SLICE_S) -> None:
        """Run queued deliveries (and those they queue) for up to ``slice_s``."""
        queue = self._queue
        deadline = time.monotonic() + slice_s
        while queue:
            callback, msg = queue.popleft()
            callback(msg)
            if time.monotonic() > deadline:
                return

    @property
    def pending(self) -> bool:
        """Deliveries are queued."""
        return bool(self._queue)

    def spin(self, executor, stop, done: Callable[[], bool] | None = None,
             slice_s: float = 0.1) -> None:
        """`esail_ros.nodes.spin_until` with the in-process queue drained between the
        executor's callbacks: the executor spins until a delivery is queued (a Future the
        publish completes) or ``slice_s``; the queue is drained in slices of
        `DRAIN_SLICE_S`, and between two the executor handles what is ready (timers,
        services, DDS). Returns on a signal, or once ``done()`` and the queue is empty."""
        import rclpy
        from rclpy.task import Future

        while not stop and rclpy.ok():
            if self._queue:
                self.drain()
                # what is ready, without waiting (all of it, not one callback)
                executor.spin_until_future_complete(Future(), timeout_sec=0.0)
                continue
            if done is not None and done():
                return
            self._wake = Future()
            executor.spin_until_future_complete(self._wake, timeout_sec=slice_s)
            self._wake = None
