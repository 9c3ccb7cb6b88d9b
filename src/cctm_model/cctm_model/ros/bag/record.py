"""Recording live topics into a rosbag2 mcap bag, each message stored as received.

rclpy raw subscriptions hand over the serialized CDR bytes, which go into the bag unchanged
(no decode) with the receive time as log time. Topic types come from the ROS graph, which
is polled for topics that appear later. The default topic set is the suite's
(``contract.SUITE_TOPICS``), resolved in the namespace of one arm:

    regulators/*/pressure  regulators/*/setpoint  equilibrium/*  camera/tags  desired_twist
    /diagnostics

(``*`` matches one name component, ``**`` any number). As with ``ros2 bag record``, a
regular expression adds the topics a search for it finds, and an exclusion regex and a list
of excluded names take topics out again (of whatever was selected, the default set too).
Recording stops on SIGINT/SIGTERM or after ``duration``; the bag is closed (metadata.yaml
written) either way. The bag can be split into files by log time or size and compressed
with zstd per file or per message (writer.py). With ``use_sim_time`` the log time is the
latest /clock received (no message is written before the first one), as in ros2 bag.

QoS: reliable, keep-last 100, volatile; a topic whose publishers offer only best-effort
(or all offer transient-local) is subscribed to with that policy instead, as ``ros2 bag``
does, since a reliable subscription never matches a best-effort publisher.

(Over 400 lines: the recorder's options, its subscriptions by QoS, the writing loop and its
report, one tool's worth.)
"""

from __future__ import annotations

import importlib
import re
import sys
import threading
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ...bag import BagError, BagWarning, BagWriter, make_typestore
from ...bag.options import options_from_args, resolve_options
from ...config import load_arm
from ...topics import SUITE_TOPICS, ns_to_sec_nanosec, resolve_name
from .session import ros_session

__all__ = ["RecordOptions", "RecordResult", "record", "topic_matcher", "make_selector", "message_class"]

#: With --all these are left out unless named explicitly (every node has them).
HIDDEN_TOPICS = ("/rosout", "/parameter_events")


@dataclass
class RecordResult:
    path: Path
    topics: dict[str, str] = field(default_factory=dict)  # name -> type
    counts: dict[str, int] = field(default_factory=dict)
    duration: float = 0.0  # [s] wall time recorded
    stopped_by: str = ""  # 'duration', 'signal', 'stop_event', 'max_messages'
    files: int = 1  # .mcap files the bag was split into
    dropped_before_clock: int = 0  # with use_sim_time: messages before the first /clock

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())


def topic_matcher(patterns: Iterable[str], namespace: str = "/") -> Callable[[str], bool]:
    """Predicate on fully qualified topic names; '*' = one name component, '**' = any."""
    regexes = []
    for pat in patterns:
        full = resolve_name(pat, namespace)
        rx = "".join(
            ".*" if tok == "**" else "[^/]+" if tok == "*" else re.escape(tok)
            for tok in re.split(r"(\*\*|\*)", full)
        )
        regexes.append(re.compile(rx + r"\Z"))
    return lambda name: any(rx.match(name) for rx in regexes)


def compile_regex(pattern: str | None, option: str):
    """A compiled regular expression, or None; a bad one is a ValueError naming the option."""
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error as exc:
        raise ValueError(f"{option} {pattern!r} is not a regular expression: {exc}") from None


def make_selector(
    patterns: Iterable[str] | None,
    namespace: str = "/",
    *,
    all_topics: bool = False,
    regex: str | None = None,
    exclude_regex: str | None = None,
    exclude_topics: Iterable[str] | None = None,
) -> Callable[[str], bool]:
    """Which graph topics to record: ``all_topics`` (but /rosout, /parameter_events unless
    named), else ``patterns`` (topic_matcher) and the topics a search for ``regex`` finds,
    else the suite's default set; minus those ``exclude_regex`` finds and ``exclude_topics``
    (names or patterns). A bad regular expression is a ValueError naming the option."""
    patterns = list(patterns or [])
    rx = compile_regex(regex, "--regex")
    xrx = compile_regex(exclude_regex, "--exclude-regex")
    explicit = topic_matcher(patterns, namespace) if patterns else (lambda _: False)
    if all_topics:
        include = lambda name: name not in HIDDEN_TOPICS or explicit(name)  # noqa: E731
    elif patterns or rx:
        include = lambda name: explicit(name) or bool(rx and rx.search(name))  # noqa: E731
    else:
        include = topic_matcher(SUITE_TOPICS, namespace)
    excluded = topic_matcher(exclude_topics, namespace) if exclude_topics else (lambda _: False)
    return lambda name: include(name) and not excluded(name) and not (xrx and xrx.search(name))


def message_class(msgtype: str):
    """The Python class of 'pkg/msg/Name' (None when that package is not installed)."""
    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        return None


def _qos_to_rosbags(profile):
    """rclpy QoSProfile -> rosbags Qos (for metadata offered_qos_profiles)."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(duration):
        ns = duration.nanoseconds
        if ns >= 2**63 - 1 or ns < 0:  # infinite, as rosbag2 writes it
            return QosTime(2147483647, 4294967295)
        return QosTime(*ns_to_sec_nanosec(ns))

    def enum(cls, value):
        try:
            return cls(int(value))
        except ValueError:
            return cls.UNKNOWN

    return Qos(
        history=enum(QosHistory, profile.history),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability),
        durability=enum(QosDurability, profile.durability),
        deadline=t(profile.deadline),
        lifespan=t(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness),
        liveliness_lease_duration=t(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


class _Recorder:
    def __init__(
        self,
        node,
        writer: BagWriter,
        select,
        *,
        qos_depth: int,
        log: Callable[[str], None],
        use_sim_time: bool = False,
    ):
        self.node, self.writer, self.select, self.qos_depth, self.log = node, writer, select, qos_depth, log
        self.sim_time: int | None = None  # [ns] latest /clock, with use_sim_time
        self.dropped_before_clock = 0
        if use_sim_time:
            from rclpy.qos import QoSProfile, ReliabilityPolicy
            from rosgraph_msgs.msg import Clock

            def on_clock(msg):
                self.sim_time = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec

            # best effort matches every /clock publisher (ros2 bag play's is reliable)
            node.create_subscription(
                Clock, "/clock", on_clock, QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
            )
        self.use_sim_time = use_sim_time
        self.subs: dict[str, tuple[object, object]] = {}  # topic -> (subscription, reliability)
        self.types: dict[str, str] = {}
        self.refused: set[str] = set()
        self.counts: dict[str, int] = {}

    def _qos(self, topic: str):
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

        infos = self.node.get_publishers_info_by_topic(topic)
        reliability = ReliabilityPolicy.RELIABLE
        durability = DurabilityPolicy.VOLATILE
        if infos and any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            reliability = ReliabilityPolicy.BEST_EFFORT
        if infos and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            durability = DurabilityPolicy.TRANSIENT_LOCAL
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.qos_depth,
            reliability=reliability,
            durability=durability,
        )
        return qos, [_qos_to_rosbags(i.qos_profile) for i in infos]

    def discover(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.refused or not self.select(topic):
                continue
            if topic in self.subs:
                self._check_reliability(topic)
                continue
            msgtype = types[0]
            if len(types) > 1:
                self.log(f"warning: {topic} is published with several types {types}: recording {msgtype}")
            cls = message_class(msgtype)
            if cls is None:
                self._refuse(topic, f"message type {msgtype} is not installed (no Python module)")
                continue
            qos, offered = self._qos(topic)
            if not self.writer.has_topic(topic):
                try:
                    self.writer.add_topic(topic, msgtype, offered)
                except BagError as exc:
                    self._refuse(topic, str(exc))
                    continue
            self.types[topic] = msgtype
            self.counts.setdefault(topic, 0)
            self._subscribe(topic, cls, qos)
            self.log(f"recording {topic} [{msgtype}]")

    def _subscribe(self, topic, cls, qos) -> None:
        def callback(data, info=None, topic=topic):
            if self.use_sim_time:
                if self.sim_time is None:
                    self.dropped_before_clock += 1
                    return
                stamp = self.sim_time
            else:
                stamp = info.get("received_timestamp") if isinstance(info, dict) else None
            self.writer.write(topic, int(stamp) if stamp else time.time_ns(), data)
            self.counts[topic] += 1

        sub = self.node.create_subscription(cls, topic, callback, qos, raw=True)
        self.subs[topic] = (sub, qos.reliability)

    def _check_reliability(self, topic: str) -> None:
        from rclpy.qos import ReliabilityPolicy

        sub, reliability = self.subs[topic]
        if reliability == ReliabilityPolicy.RELIABLE:
            qos, _ = self._qos(topic)
            if qos.reliability == ReliabilityPolicy.BEST_EFFORT:
                self.node.destroy_subscription(sub)
                self._subscribe(topic, message_class(self.types[topic]), qos)
                self.log(f"{topic}: a best-effort publisher appeared, subscription now best-effort")

    def _refuse(self, topic: str, reason: str) -> None:
        self.refused.add(topic)
        text = f"not recording {topic}: {reason}"
        self.log(f"warning: {text}")
        warnings.warn(text, BagWarning, stacklevel=2)


@dataclass(frozen=True)
class RecordOptions:
    """How :func:`record` records (``cctm-bag record``'s flags; see the module doc).

    all_topics: every topic but /rosout, /parameter_events; regex, exclude_regex,
        exclude_topics: see make_selector; namespace: relative names resolve in it.
    max_bag_duration [s of log time], max_bag_size [bytes]: split the bag into files;
        compression_mode: None, 'file' or 'message' (zstd; BagWriter).
    use_sim_time: log time from /clock (nothing is written before the first one).
    max_messages: stop after this many were written (None: no limit).
    custom_data: the bag's metadata custom_data (e.g. cctm.arm_config).
    qos_depth: subscription queue depth; discovery_period [s]: how often the graph is
        polled for new topics; flush_period [s]: how often the bag is flushed (a killed
        recorder loses at most that much).
    domain_id (None: ROS_DOMAIN_ID), install_signal_handlers (SIGINT/SIGTERM stop recording,
        from the main thread), ros_args: of the recorder's ROS session.
    """

    all_topics: bool = False
    regex: str | None = None
    exclude_regex: str | None = None
    exclude_topics: Iterable[str] | None = None
    namespace: str = "/"
    max_bag_duration: float | None = None
    max_bag_size: int | None = None
    compression_mode: str | None = None
    use_sim_time: bool = False
    max_messages: int | None = None
    domain_id: int | None = None
    custom_data: dict[str, str] | None = None
    qos_depth: int = 100
    discovery_period: float = 0.5
    flush_period: float = 1.0
    install_signal_handlers: bool = True
    ros_args: list[str] | None = None


def record(
    topics: Iterable[str] | None,
    output: str | Path,
    duration: float | None = None,
    options: RecordOptions | None = None,
    *,
    stop_event: threading.Event | None = None,
    log: Callable[[str], None] | None = None,
    **legacy,
) -> RecordResult:
    """Record ``topics`` (names or patterns, relative ones resolved in the options'
    namespace; None = the suite's default set) into a new bag at ``output`` until
    ``duration`` [s, wall time] elapses, ``stop_event`` is set, the options' max_messages
    have been written, or SIGINT/SIGTERM arrive (when called from the main thread with
    install_signal_handlers). ``options``: :class:`RecordOptions` (the old keyword
    arguments still work, deprecated); ``log``: where the progress lines go (default:
    stdout). Returns what was recorded; the bag is valid."""
    o = resolve_options(RecordOptions, options, legacy, "record")
    if duration is not None and not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration!r}")
    log = log or (lambda text: print(text, flush=True))
    select = make_selector(
        topics,
        o.namespace,
        all_topics=o.all_topics,
        regex=o.regex,
        exclude_regex=o.exclude_regex,
        exclude_topics=o.exclude_topics,
    )
    output = Path(output)
    writer = BagWriter(
        output,
        typestore=make_typestore(),
        custom_data=o.custom_data,
        max_bag_duration=o.max_bag_duration,
        max_bag_size=o.max_bag_size,
        compression_mode=o.compression_mode,
    )
    stop = stop_event or threading.Event()
    reason = {"why": ""}

    def on_signal(_signum):
        reason["why"] = "signal"

    result = RecordResult(output)
    t0 = time.monotonic()
    try:
        session = ros_session("recorder", o.ros_args, o.domain_id, o.install_signal_handlers, stop, on_signal)
        with session as (context, node):
            _record_in(context, node, writer, select, duration, o, stop, reason, result, log, t0)
    finally:
        writer.close()  # no-op when closed already; covers a session that failed to start
    return result


def _record_in(context, node, writer, select, duration, o: RecordOptions, stop, reason, result, log, t0):
    """Record on a started session until a stop condition (its name in reason['why']), then
    take what has arrived, close the bag and fill ``result``."""
    from rclpy.executors import SingleThreadedExecutor

    executor = None
    try:
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        rec = _Recorder(node, writer, select, qos_depth=o.qos_depth, log=log, use_sim_time=o.use_sim_time)
        why = _spin_until_stopped(executor, rec, writer, duration, o, stop, t0)
        reason["why"] = why or reason["why"]  # stopped by the event: a signal may have said so
        _drain(executor, rec)
        result.topics = dict(rec.types)
        result.counts = dict(rec.counts)
        result.dropped_before_clock = rec.dropped_before_clock
    finally:
        result.duration = time.monotonic() - t0
        result.stopped_by = reason["why"] or "stop_event"
        writer.close()
        result.files = writer.file_count
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)


def _spin_until_stopped(executor, rec: _Recorder, writer, duration, o: RecordOptions, stop, t0) -> str:
    """Spin, flush and discover topics until ``stop`` is set ('' returned: the caller knows
    why) or the duration or the message limit is reached ('duration', 'max_messages')."""
    next_discovery = next_flush = t0
    while not stop.is_set():
        now = time.monotonic()
        if now >= next_flush:  # a killed recorder loses at most the last flush_period
            writer.flush()
            next_flush = now + o.flush_period
        if duration is not None and now - t0 >= duration:
            return "duration"
        if o.max_messages is not None and sum(rec.counts.values()) >= o.max_messages:
            return "max_messages"
        if now >= next_discovery:
            rec.discover()
            next_discovery = now + o.discovery_period
        executor.spin_once(timeout_sec=0.02)
    return ""


def _drain(executor, rec: _Recorder) -> None:
    """Take what has already arrived before closing. One spin handles one callback, which may
    be a /clock tick or a discovery timer rather than a message, so stop only after several
    spins in a row took nothing."""
    idle = 0
    for _ in range(10_000):
        before = sum(rec.counts.values()) + rec.dropped_before_clock
        executor.spin_once(timeout_sec=0.0)
        idle = idle + 1 if sum(rec.counts.values()) + rec.dropped_before_clock == before else 0
        if idle >= 5:
            break


def main_record(args) -> int:
    """`cctm-bag record` (argparse namespace from cli.py)."""
    custom = {}
    if args.arm_config:
        # a bad or missing config: ConfigError (a ValueError), exit 2 before recording
        load_arm(args.arm_config)
        custom["cctm.arm_config"] = str(args.arm_config)  # as given: cctm-eval resolves it
    options = options_from_args(
        RecordOptions,
        args,
        all_topics=args.all,
        compression_mode=None if args.compression_mode == "none" else args.compression_mode,
        custom_data=custom,
    )
    result = record(args.topics, args.output, args.duration, options)
    counts = ", ".join(f"{t}: {n}" for t, n in sorted(result.counts.items())) or "none"
    files = f", {result.files} files" if result.files > 1 else ""
    print(
        f"wrote {result.path}: {result.message_count} messages in {result.duration:.1f} s{files} ({counts})",
        flush=True,
    )
    if result.dropped_before_clock:
        print(
            f"note: {result.dropped_before_clock} messages arrived before the first /clock "
            "and were not recorded (--use-sim-time)",
            flush=True,
        )
    if not result.counts:
        print(
            "warning: no matching topic was seen on the graph; the bag is empty", file=sys.stderr, flush=True
        )
    return 0
