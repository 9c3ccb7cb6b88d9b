"""Replaying a bag onto a live ROS graph, like ``ros2 bag play``.

The recorded raw CDR bytes are republished unchanged (an rclpy publisher of the recorded
type takes bytes) with the recorded inter-message timing scaled by 1/rate. Options: loop,
topic selection (names, a regular expression, exclusions), start offset [s] into the bag, an
end (``playback_duration`` [s] of bag time after the start offset, ``playback_until`` a bag
timestamp [ns]; both given: the later one, as ros2 bag does), remapping FROM:=TO, a
namespace prepended to every topic but the global ones (/diagnostics, /clock, /rosout, /tf,
/tf_static), /clock (rosgraph_msgs/Clock at a wall-clock rate, carrying the bag time, for
nodes with use_sim_time), start paused, and keyboard controls on the terminal (space
pauses/resumes, s or the right arrow publishes the next message while paused).

QoS: each topic is published with the reliability and durability its recorded publishers
offered (metadata ``offered_qos_profiles``), so a transient-local topic replays latched
(late subscribers get its last messages); when the recorded publishers disagree, or the bag
has no profiles, reliable and volatile (ros2 bag's fallback). Keep-last ``qos_depth``.
Playback waits up to ``wait_for_subscribers`` seconds for every topic to have a subscriber,
then ``delay`` seconds more, so that the first messages are neither lost nor bunched: DDS
discovery is asymmetric, and a writer that sees its reader may still be unseen by it for a
moment. The options are a PlayOptions; the timing (pause, step, pacing) is pacing.py's.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ...bag import BagError, BagReader
from ...bag.options import options_from_args, resolve_options
from ...topics import (
    GLOBAL_TOPICS,
    normalize_namespace,
    ns_to_sec_nanosec,
    resolve_name,
    seconds_to_ns,
)
from .keyboard import KeyboardControls
from .pacing import PlaybackControl, paced, wait_to_start
from .record import compile_regex, message_class
from .session import ros_session

__all__ = [
    "PlayOptions",
    "PlayResult",
    "PlaybackControl",
    "paced",
    "wait_to_start",
    "play",
    "parse_remaps",
    "output_name",
    "select_topics",
    "playback_qos",
    "playback_end",
]


@dataclass
class PlayResult:
    published: dict[str, int] = field(default_factory=dict)  # output topic -> count
    loops: int = 0
    duration: float = 0.0  # [s] wall time from the first to the last message
    stopped: bool = False  # interrupted (signal or stop_event)
    clock_messages: int = 0
    qos: dict[str, tuple[str, str]] = field(default_factory=dict)  # output topic -> (reliability, durability)

    @property
    def message_count(self) -> int:
        return sum(self.published.values())


def select_topics(
    recorded: Iterable[str],
    topics: Iterable[str] | None = None,
    regex: str | None = None,
    exclude_regex: str | None = None,
    exclude_topics: Iterable[str] | None = None,
) -> set[str]:
    """The recorded topics to play, as ``ros2 bag play`` picks them: ``topics`` (names,
    relative ones taken as absolute; each must be in the bag) and the topics a search for
    ``regex`` finds; neither given: all. Then those ``exclude_regex`` finds and
    ``exclude_topics`` are taken out. Nothing left is an error."""
    recorded = set(recorded)
    named = {resolve_name(t) for t in topics or ()}
    unknown = sorted(named - recorded)
    if unknown:
        raise BagError(f"no topic {', '.join(unknown)} in the bag (it has {', '.join(sorted(recorded))})")
    rx = compile_regex(regex, "--regex")
    xrx = compile_regex(exclude_regex, "--exclude-regex")
    chosen = named | {t for t in recorded if rx and rx.search(t)} if (named or rx) else set(recorded)
    excluded = {resolve_name(t) for t in exclude_topics or ()}
    chosen = {t for t in chosen if t not in excluded and not (xrx and xrx.search(t))}
    if not chosen:
        raise BagError(
            f"no topic of the bag is left to play by the topic options (it has {', '.join(sorted(recorded))})"
        )
    return chosen


def _policy_name(value) -> str:
    return getattr(value, "name", str(value)).lower()


def playback_qos(offered) -> tuple[tuple[str, str], bool]:
    """((reliability, durability), agreed) to publish a topic with, from the rosbags ``Qos``
    its recorded publishers offered: theirs when they all agree on both and name them
    ('reliable'/'best_effort', 'volatile'/'transient_local'), else ('reliable', 'volatile');
    ``agreed`` is False when several publishers disagreed (worth a warning)."""
    default = ("reliable", "volatile")
    pairs = {(_policy_name(q.reliability), _policy_name(q.durability)) for q in offered or ()}
    if len(pairs) != 1:
        return default, len(pairs) <= 1
    reliability, durability = pairs.pop()
    if reliability not in ("reliable", "best_effort"):
        reliability = default[0]
    if durability not in ("volatile", "transient_local"):
        durability = default[1]
    return (reliability, durability), True


def playback_end(start: int, playback_duration: float | None, playback_until: int | None) -> int | None:
    """The last bag timestamp [ns] to play (None: to the end): ``start`` + duration [s],
    ``playback_until`` [ns], both given: the later one (ros2 bag's rule)."""
    if playback_duration is not None and not playback_duration > 0:
        raise ValueError(f"playback duration must be > 0 s, got {playback_duration!r}")
    ends = []
    if playback_duration is not None:
        ends.append(start + seconds_to_ns(playback_duration))
    if playback_until is not None:
        ends.append(int(playback_until))
    return max(ends) if ends else None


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


@dataclass(frozen=True)
class PlayOptions:
    """How :func:`play` replays a bag (``cctm-bag play``'s flags; see the module doc).

    rate: bag time per wall time (2 = twice as fast); loop: start over at the end.
    topics: recorded names to play (relative ones taken as absolute), with those a search
        for ``regex`` finds; exclude_regex, exclude_topics: taken out again (select_topics).
    start_offset [s] into the bag; playback_duration [s] of bag time after it, or
        playback_until, a bag timestamp [ns]: where playback ends (both: the later one).
    start_paused; keyboard: read space (pause/resume) and s (next message) from the
        terminal, when stdin is one.
    remap: {FROM: TO} or ['FROM:=TO', ...]; namespace: prepended to every topic but the
        global ones; clock_hz [Hz]: publish /clock with the bag time at this rate (None: no).
    wait_for_subscribers [s]: wait up to this for every topic to have a subscriber, then
        delay [s] more; qos_depth: publisher queue depth (keep-last).
    domain_id (None: ROS_DOMAIN_ID), install_signal_handlers (SIGINT/SIGTERM stop playback,
        from the main thread), ros_args: of the player's ROS session.
    """

    rate: float = 1.0
    loop: bool = False
    topics: Iterable[str] | None = None
    regex: str | None = None
    exclude_regex: str | None = None
    exclude_topics: Iterable[str] | None = None
    start_offset: float = 0.0
    playback_duration: float | None = None
    playback_until: int | None = None
    start_paused: bool = False
    keyboard: bool = False
    remap: dict[str, str] | Iterable[str] | None = None
    clock_hz: float | None = None
    namespace: str | None = None
    wait_for_subscribers: float = 1.0
    delay: float = 0.5
    domain_id: int | None = None
    qos_depth: int = 100
    install_signal_handlers: bool = True
    ros_args: list[str] | None = None

    def __post_init__(self):
        if not self.start_offset >= 0:
            raise ValueError(f"start offset must be >= 0 s, got {self.start_offset!r}")
        if self.clock_hz is not None and not self.clock_hz > 0:
            raise ValueError(f"clock rate must be > 0 Hz, got {self.clock_hz!r}")


def play(
    bag: str | Path,
    options: PlayOptions | None = None,
    *,
    stop_event: threading.Event | None = None,
    control: PlaybackControl | None = None,
    log: Callable[[str], None] | None = None,
    **legacy,
) -> PlayResult:
    """Publish the bag's messages with their recorded timing / rate; see the module doc.
    ``options``: :class:`PlayOptions` (the old keyword arguments still work, deprecated).
    ``stop_event``: set it to stop; ``control`` drives pause/step from the caller (its rate
    and start state then win over the options' ``rate`` and ``start_paused``); ``log``: where
    the progress lines go (default: stdout). Returns counts."""
    o = resolve_options(PlayOptions, options, legacy, "play")
    control = control or PlaybackControl(o.rate, o.start_paused)
    log = log or (lambda text: print(text, flush=True))
    # The reader stays open through playback: messages are streamed, never all in memory.
    with BagReader(bag) as reader:
        for problem in reader.report.problems:
            log(f"warning: {problem}")
        wanted, t0, end = _selection(reader, bag, o, log)
        stop = stop_event or threading.Event()
        result = PlayResult()
        with ros_session("player", o.ros_args, o.domain_id, o.install_signal_handlers, stop) as (_, node):
            pubs = _publishers(node, reader, bag, wanted, o, result, log)
            publish_clock = None if o.clock_hz is None else _clock_publisher(node, result)
            wait_to_start(
                lambda: all(p.get_subscription_count() > 0 for _, p in pubs.values()),
                o.wait_for_subscribers,
                o.delay,
                stop,
            )
            _play_passes(reader, wanted, t0, end, pubs, publish_clock, control, stop, o, result, log)
            if not reader.report.clean:  # damage may turn up mid-stream: say what was lost
                log(f"warning: damaged bag: {reader.report.summary()}")
            _wait_for_acks(pubs)
        return result


def _selection(reader: BagReader, bag, o: PlayOptions, log) -> tuple[set[str], int, int | None]:
    """(topics to play, first bag time [ns], last bag time [ns] or None); BagError when
    the options leave nothing to play."""
    try:
        wanted = select_topics(reader.topics, o.topics, o.regex, o.exclude_regex, o.exclude_topics)
    except BagError as exc:
        raise BagError(f"{bag}: {exc}") from None
    if o.clock_hz is not None and "/clock" in wanted:
        wanted.discard("/clock")
        log("not playing the recorded /clock: --clock publishes it")
        if not wanted:
            raise BagError(f"{bag}: no topic but /clock is selected, and --clock publishes /clock")
    if reader.start_time is None:
        raise BagError(f"{bag}: the bag holds no messages")
    t0 = reader.start_time + seconds_to_ns(o.start_offset)
    end = playback_end(t0, o.playback_duration, o.playback_until)
    first = next(reader.messages_in_order(wanted, t0), None)
    if first is None:
        raise BagError(
            f"{bag}: no messages after the start offset of {o.start_offset} s "
            f"(bag lasts {reader.duration:.3f} s)"
        )
    if end is not None and first.timestamp > end:
        raise BagError(f"{bag}: no messages between the start ({t0} ns) and the playback end ({end} ns)")
    return wanted, t0, end


def _publishers(node, reader: BagReader, bag, wanted: set[str], o: PlayOptions, result: PlayResult, log):
    """{recorded topic: (output topic, publisher)} of the wanted topics whose message type is
    installed, each with its recorded QoS (playback_qos); BagError when there is none."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    remaps = o.remap if isinstance(o.remap, dict) else parse_remaps(o.remap)
    recorded = reader.topics
    types = {name: info.msgtype for name, info in recorded.items() if info.count and name in wanted}
    pubs = {}
    for topic, msgtype in sorted(types.items()):
        cls = message_class(msgtype)
        if cls is None:
            log(f"warning: not playing {topic}: message type {msgtype} is not installed (no Python module)")
            continue
        (reliability, durability), agreed = playback_qos(recorded[topic].qos)
        if not agreed:
            log(
                f"warning: {topic}: its recorded publishers offered different QoS; "
                "publishing reliable, volatile"
            )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=o.qos_depth,
            reliability=ReliabilityPolicy.BEST_EFFORT
            if reliability == "best_effort"
            else ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL
            if durability == "transient_local"
            else DurabilityPolicy.VOLATILE,
        )
        out = output_name(topic, remaps, o.namespace)
        pubs[topic] = (out, node.create_publisher(cls, out, qos))
        result.published.setdefault(out, 0)
        result.qos[out] = (reliability, durability)
        log(
            f"playing {topic} [{msgtype}] {reliability} {durability}" + (f" as {out}" if out != topic else "")
        )
    if not pubs:
        raise BagError(f"{bag}: none of the selected topics can be published")
    return pubs


def _clock_publisher(node, result: PlayResult) -> Callable[[int], None]:
    """A function that publishes one /clock message of a bag time [ns] (counted in result)."""
    from builtin_interfaces.msg import Time
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    pub = node.create_publisher(Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def publish_clock(bag_ns: int) -> None:
        sec, nanosec = ns_to_sec_nanosec(bag_ns)
        pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
        result.clock_messages += 1

    return publish_clock


def _play_passes(reader, wanted, t0, end, pubs, publish_clock, control, stop, o: PlayOptions, result, log):
    """Publish the wanted messages from ``t0`` to ``end`` [ns] when due, once or (loop) until
    stopped, under the keyboard controls; fills result's counts, loops and duration."""

    def on_key(name: str) -> None:
        if name == "pause":
            log("paused (space: resume, s: next message)" if control.toggle(time.monotonic()) else "resumed")
        elif name == "step" and not control.step():
            log("s (next message) works while paused (space pauses)")

    period = 1.0 / o.clock_hz if o.clock_hz else None
    first_wall = last_wall = None
    with KeyboardControls(on_key, enabled=o.keyboard) as keys:
        if keys.active:
            log(
                "keyboard controls: space pauses/resumes, "
                "s (or the right arrow) publishes the next message while paused"
            )
        if control.paused:
            log("paused (space: resume, s: next message)")
        while not stop.is_set():
            control.start(time.monotonic(), t0)  # each pass starts at the offset
            playable = (m for m in reader.messages_in_order(wanted, t0) if m.topic in pubs)
            for m, stepped in paced(
                playable, control, stop, end=end, clock_period=period, publish_clock=publish_clock
            ):
                out, pub = pubs[m.topic]
                pub.publish(m.data)
                if stepped:
                    log(f"stepped: {m.topic} at {m.timestamp} ns")
                last_wall = time.monotonic()
                first_wall = first_wall if first_wall is not None else last_wall
                result.published[out] += 1
            if stop.is_set():
                break
            result.loops += 1
            if not o.loop:
                break
    result.stopped = stop.is_set()
    result.duration = (last_wall - first_wall) if first_wall is not None else 0.0


def _wait_for_acks(pubs) -> None:
    """Let reliable subscribers acknowledge the last messages before the publishers go."""
    from rclpy.duration import Duration

    for _, pub in pubs.values():
        pub.wait_for_all_acked(Duration(seconds=2.0))


def main_play(args) -> int:
    """`cctm-bag play` (argparse namespace from cli.py)."""
    until = args.playback_until_nsec
    if args.playback_until_sec is not None:
        until = seconds_to_ns(args.playback_until_sec)
    options = options_from_args(
        PlayOptions,
        args,
        playback_until=until,
        keyboard=not args.disable_keyboard_controls,
        clock_hz=args.clock,
    )
    result = play(args.bag, options)
    state = "interrupted" if result.stopped else "done"
    print(f"{state}: {result.message_count} messages published, {result.loops} complete pass(es)", flush=True)
    return 0
