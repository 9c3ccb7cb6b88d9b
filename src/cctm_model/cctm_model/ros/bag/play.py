"""Replaying a bag onto a live ROS graph, like ``ros2 bag play``.

The recorded raw CDR bytes are republished unchanged (an rclpy publisher of the recorded
type takes bytes) with the recorded inter-message timing scaled by 1/rate. Options: loop,
topic selection, start offset [s] into the bag, remapping FROM:=TO, a namespace prepended to
every topic but the global ones (/diagnostics, /clock, /rosout, /tf, /tf_static), and
/clock (rosgraph_msgs/Clock at a wall-clock rate, carrying the bag time, for nodes with
use_sim_time). Publishers are reliable, keep-last 100; playback waits up to
``wait_for_subscribers`` seconds for every topic to have a subscriber, then ``delay`` seconds
more, so that the first messages are neither lost nor bunched: DDS discovery is asymmetric,
and a writer that sees its reader may still be unseen by it for a moment.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ...bag import BagError, BagReader
from ...contract import GLOBAL_TOPICS, normalize_namespace, ns_to_sec_nanosec, ns_to_seconds, resolve_name, seconds_to_ns
from .record import message_class
from .session import ros_session

__all__ = ["PlayResult", "play", "parse_remaps", "output_name"]


@dataclass
class PlayResult:
    published: dict[str, int] = field(default_factory=dict)  # output topic -> count
    loops: int = 0
    duration: float = 0.0  # [s] wall time from the first to the last message
    stopped: bool = False  # interrupted (signal or stop_event)
    clock_messages: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.published.values())


def parse_remaps(items: Iterable[str] | None) -> dict[str, str]:
    """['FROM:=TO', ...] -> {FROM: TO} (FROM made absolute)."""
    out = {}
    for item in items or ():
        if ":=" not in item:
            raise ValueError(f"remap {item!r} must have the form FROM:=TO")
        src, dst = item.split(":=", 1)
        if not src or not dst:
            raise ValueError(f"remap {item!r} must have the form FROM:=TO")
        out[resolve_name(src)] = dst
    return out


def output_name(topic: str, remaps: dict[str, str], namespace: str | None) -> str:
    """Where a recorded topic is published: remapped (relative targets resolved in the
    namespace), else moved into the namespace unless it is a global topic."""
    if topic in remaps:
        return resolve_name(remaps[topic], namespace)
    if normalize_namespace(namespace) and topic not in GLOBAL_TOPICS:
        return resolve_name(topic.lstrip("/"), namespace)
    return topic


def play(
    bag: str | Path,
    *,
    rate: float = 1.0,
    loop: bool = False,
    topics: Iterable[str] | None = None,
    start_offset: float = 0.0,
    remap: dict[str, str] | Iterable[str] | None = None,
    clock_hz: float | None = None,
    namespace: str | None = None,
    wait_for_subscribers: float = 1.0,
    delay: float = 0.5,
    stop_event: threading.Event | None = None,
    domain_id: int | None = None,
    qos_depth: int = 100,
    install_signal_handlers: bool = True,
    ros_args: list[str] | None = None,
    log: Callable[[str], None] | None = None,
) -> PlayResult:
    """Publish the bag's messages with their recorded timing / ``rate``; see module doc.
    ``topics`` are recorded names (relative ones taken as absolute). Returns counts."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate!r}")
    if not start_offset >= 0:
        raise ValueError(f"start offset must be >= 0 s, got {start_offset!r}")
    if clock_hz is not None and not clock_hz > 0:
        raise ValueError(f"clock rate must be > 0 Hz, got {clock_hz!r}")
    log = log or (lambda text: print(text, flush=True))
    remaps = remap if isinstance(remap, dict) else parse_remaps(remap)

    # The reader stays open through playback: messages are streamed, never all in memory.
    with BagReader(bag) as reader:
        for problem in reader.report.problems:
            log(f"warning: {problem}")
        recorded = reader.topics
        wanted = None
        if topics:
            wanted = {resolve_name(t) for t in topics}
            unknown = sorted(wanted - set(recorded))
            if unknown:
                raise BagError(f"{bag}: no topic {', '.join(unknown)} in the bag (it has {', '.join(sorted(recorded))})")
        if reader.start_time is None:
            raise BagError(f"{bag}: the bag holds no messages")
        t0 = reader.start_time + seconds_to_ns(start_offset)
        if next(reader.messages_in_order(wanted, t0), None) is None:
            raise BagError(f"{bag}: no messages after the start offset of {start_offset} s (bag lasts {reader.duration:.3f} s)")
        types = {name: info.msgtype for name, info in recorded.items() if info.count and (wanted is None or name in wanted)}
        stop = stop_event or threading.Event()
        result = PlayResult()
        with ros_session("player", ros_args, domain_id, install_signal_handlers, stop) as (_context, node):
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=qos_depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
            pubs = {}
            for topic, msgtype in sorted(types.items()):
                cls = message_class(msgtype)
                if cls is None:
                    log(f"warning: not playing {topic}: message type {msgtype} is not installed (no Python module)")
                    continue
                out = output_name(topic, remaps, namespace)
                pubs[topic] = (out, node.create_publisher(cls, out, qos))
                result.published.setdefault(out, 0)
                log(f"playing {topic} [{msgtype}]" + (f" as {out}" if out != topic else ""))
            if not pubs:
                raise BagError(f"{bag}: none of the selected topics can be published")
            clock_pub = None
            if clock_hz is not None:
                from rosgraph_msgs.msg import Clock

                clock_pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

            deadline = time.monotonic() + max(0.0, wait_for_subscribers)
            while time.monotonic() < deadline and not stop.is_set():
                if all(p.get_subscription_count() > 0 for _, p in pubs.values()):
                    break
                time.sleep(0.01)
            stop.wait(max(0.0, delay))

            def publish_clock(bag_ns: int) -> None:
                from builtin_interfaces.msg import Time
                from rosgraph_msgs.msg import Clock

                sec, nanosec = ns_to_sec_nanosec(bag_ns)
                clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
                result.clock_messages += 1

            period = 1.0 / clock_hz if clock_hz else None
            first_wall = last_wall = None
            while not stop.is_set():
                wall0 = time.monotonic()  # each pass starts at the offset: t0 <-> wall0
                next_clock = wall0
                for m in reader.messages_in_order(wanted, t0):
                    if m.topic not in pubs:
                        continue
                    out, pub = pubs[m.topic]
                    target = wall0 + ns_to_seconds(m.timestamp - t0) / rate
                    while not stop.is_set():
                        now = time.monotonic()
                        if clock_pub is not None and now >= next_clock:
                            publish_clock(t0 + seconds_to_ns((now - wall0) * rate))
                            next_clock = max(next_clock + period, now)
                        if now >= target:
                            break
                        wake = min(target, next_clock) if clock_pub is not None else target
                        time.sleep(max(0.0, min(wake - now, 0.05)))
                    if stop.is_set():
                        break
                    pub.publish(m.data)
                    last_wall = time.monotonic()
                    first_wall = first_wall if first_wall is not None else last_wall
                    result.published[out] += 1
                if stop.is_set():
                    break
                result.loops += 1
                if not loop:
                    break
            result.stopped = stop.is_set()
            result.duration = (last_wall - first_wall) if first_wall is not None else 0.0
            if not reader.report.clean:  # damage may turn up mid-stream: say what was lost
                log(f"warning: damaged bag: {reader.report.summary()}")
            # Let reliable subscribers acknowledge the last messages before the publishers go.
            for _, pub in pubs.values():
                pub.wait_for_all_acked(Duration(seconds=2.0))
        return result


def main_play(args) -> int:
    """`cctm-bag play` (argparse namespace from cli.py)."""
    result = play(
        args.bag,
        rate=args.rate,
        loop=args.loop,
        topics=args.topics,
        start_offset=args.start_offset,
        remap=args.remap,
        clock_hz=args.clock,
        namespace=args.namespace,
        wait_for_subscribers=args.wait_for_subscribers,
        delay=args.delay,
        qos_depth=args.qos_depth,
    )
    state = "interrupted" if result.stopped else "done"
    print(f"{state}: {result.message_count} messages published, {result.loops} complete pass(es)", flush=True)
    return 0
