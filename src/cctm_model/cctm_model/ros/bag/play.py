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
moment.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

from ...bag import BagError, BagReader
from ...topics import (
    GLOBAL_TOPICS,
    normalize_namespace,
    ns_to_sec_nanosec,
    ns_to_seconds,
    resolve_name,
    seconds_to_ns,
)
from .keyboard import KeyboardControls
from .record import compile_regex, message_class
from .session import ros_session

__all__ = [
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


class PlaybackControl:
    """Where playback is in bag time, under pause, resume and step (thread-safe, no ROS).

    Running, bag time advances from an anchor (wall [s], bag [ns]) at ``rate``; paused it
    stands still. ``step`` (only while paused) lets one message out, and bag time then
    stands at that message's. Resuming goes on from where bag time stands."""

    def __init__(self, rate: float = 1.0, start_paused: bool = False):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate!r}")
        self.rate = rate
        self.paused = start_paused
        self._wall = 0.0
        self._bag = 0
        self._steps = 0
        self._cond = threading.Condition()

    def start(self, wall: float, bag: int) -> None:
        """A pass starts: bag time ``bag`` at wall time ``wall`` (paused or not)."""
        with self._cond:
            self._wall, self._bag, self._steps = wall, bag, 0

    def position(self, wall: float) -> int:
        """Bag time [ns] at wall time ``wall``."""
        with self._cond:
            if self.paused:
                return self._bag
            return self._bag + seconds_to_ns((wall - self._wall) * self.rate)

    def due(self, bag: int) -> float:
        """Wall time [s] at which bag time reaches ``bag`` (inf while paused)."""
        with self._cond:
            if self.paused:
                return math.inf
            return self._wall + ns_to_seconds(bag - self._bag) / self.rate

    def toggle(self, wall: float) -> bool:
        """Pause or resume at wall time ``wall``; returns whether now paused."""
        with self._cond:
            if self.paused:
                self._wall = wall
                self.paused = False
            else:
                self._bag = self._bag + seconds_to_ns((wall - self._wall) * self.rate)
                self.paused = True
            self._cond.notify_all()
            return self.paused

    def step(self) -> bool:
        """Ask for the next message now; ignored (False) unless paused."""
        with self._cond:
            if not self.paused:
                return False
            self._steps += 1
            self._cond.notify_all()
            return True

    def take_step(self, bag: int) -> bool:
        """Paused with a step asked for: use it for the message at ``bag`` [ns]."""
        with self._cond:
            if not (self.paused and self._steps):
                return False
            self._steps -= 1
            self._bag = max(self._bag, bag)
            return True

    def wait(self, timeout: float) -> None:
        """Sleep up to ``timeout`` [s], less if a key changes the state."""
        with self._cond:
            self._cond.wait(max(0.0, timeout))


def wait_to_start(
    ready: Callable[[], bool],
    wait_for_subscribers: float,
    delay: float,
    stop: threading.Event,
    *,
    now: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], object] | None = None,
) -> bool:
    """Before the first message: wait up to ``wait_for_subscribers`` [s] for ``ready()``
    (every topic has a subscriber), then ``delay`` [s] more (``--delay``). ``now`` and
    ``sleep`` are the clock (default: monotonic time, ``stop.wait``). Returns ``ready()``."""
    sleep = sleep or stop.wait
    deadline = now() + max(0.0, wait_for_subscribers)
    ok = ready()
    while not ok and now() < deadline and not stop.is_set():
        sleep(0.01)
        ok = ready()
    sleep(max(0.0, delay))
    return ok


def paced(
    messages: Iterable,
    control: PlaybackControl,
    stop: threading.Event,
    *,
    end: int | None = None,
    clock_period: float | None = None,
    publish_clock: Callable[[int], None] | None = None,
    now: Callable[[], float] = time.monotonic,
    wait: Callable[[float], object] | None = None,
):
    """Yield ``(message, stepped)`` for each of ``messages`` (bag order, ``.timestamp`` [ns])
    when it is due: when ``control`` says bag time has reached it (``rate``, pause), or at
    once for a step asked while paused (``stepped`` True). Stops after ``end`` [ns] or when
    ``stop`` is set (nothing is handed out after it). With ``publish_clock``, calls it with
    the bag time every ``clock_period`` [s] of wall time meanwhile (a tick missed under load
    is skipped, not caught up). ``now`` and ``wait`` (sleep up to [s]; default
    ``control.wait``, which a key wakes) are the clock, for tests."""
    wait = wait or control.wait
    next_clock = now()
    for m in messages:
        if end is not None and m.timestamp > end:
            return
        stepped = False
        while not stop.is_set():
            t = now()
            if publish_clock is not None and t >= next_clock:
                publish_clock(control.position(t))
                next_clock += clock_period
                if next_clock <= t:  # late (a loaded machine): the next tick a period from now
                    next_clock = t + clock_period
            if control.take_step(m.timestamp):
                stepped = True
                break
            target = control.due(m.timestamp)
            if t >= target:
                break
            wake = min(target, next_clock) if publish_clock is not None else target
            wait(min(wake - t, 0.05))
        if stop.is_set():
            return
        yield m, stepped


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
    regex: str | None = None,
    exclude_regex: str | None = None,
    exclude_topics: Iterable[str] | None = None,
    start_offset: float = 0.0,
    playback_duration: float | None = None,
    playback_until: int | None = None,
    start_paused: bool = False,
    keyboard: bool = False,
    remap: dict[str, str] | Iterable[str] | None = None,
    clock_hz: float | None = None,
    namespace: str | None = None,
    wait_for_subscribers: float = 1.0,
    delay: float = 0.5,
    stop_event: threading.Event | None = None,
    control: PlaybackControl | None = None,
    domain_id: int | None = None,
    qos_depth: int = 100,
    install_signal_handlers: bool = True,
    ros_args: list[str] | None = None,
    log: Callable[[str], None] | None = None,
) -> PlayResult:
    """Publish the bag's messages with their recorded timing / ``rate``; see module doc.
    ``topics`` are recorded names (relative ones taken as absolute); ``playback_until`` is a
    bag timestamp [ns]. ``keyboard``: read the controls from the terminal (when stdin is
    one); ``control`` drives pause/step from the caller instead (its rate and start state
    then win over ``rate`` and ``start_paused``). Returns counts."""
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if not start_offset >= 0:
        raise ValueError(f"start offset must be >= 0 s, got {start_offset!r}")
    if clock_hz is not None and not clock_hz > 0:
        raise ValueError(f"clock rate must be > 0 Hz, got {clock_hz!r}")
    control = control or PlaybackControl(rate, start_paused)
    log = log or (lambda text: print(text, flush=True))
    remaps = remap if isinstance(remap, dict) else parse_remaps(remap)

    # The reader stays open through playback: messages are streamed, never all in memory.
    with BagReader(bag) as reader:
        for problem in reader.report.problems:
            log(f"warning: {problem}")
        recorded = reader.topics
        try:
            wanted = select_topics(recorded, topics, regex, exclude_regex, exclude_topics)
        except BagError as exc:
            raise BagError(f"{bag}: {exc}") from None
        if clock_hz is not None and "/clock" in wanted:
            wanted.discard("/clock")
            log("not playing the recorded /clock: --clock publishes it")
            if not wanted:
                raise BagError(f"{bag}: no topic but /clock is selected, and --clock publishes /clock")
        if reader.start_time is None:
            raise BagError(f"{bag}: the bag holds no messages")
        t0 = reader.start_time + seconds_to_ns(start_offset)
        end = playback_end(t0, playback_duration, playback_until)
        first = next(reader.messages_in_order(wanted, t0), None)
        if first is None:
            raise BagError(
                f"{bag}: no messages after the start offset of {start_offset} s (bag lasts {reader.duration:.3f} s)"
            )
        if end is not None and first.timestamp > end:
            raise BagError(f"{bag}: no messages between the start ({t0} ns) and the playback end ({end} ns)")
        types = {name: info.msgtype for name, info in recorded.items() if info.count and name in wanted}
        stop = stop_event or threading.Event()
        result = PlayResult()
        with ros_session("player", ros_args, domain_id, install_signal_handlers, stop) as (_context, node):
            pubs = {}
            for topic, msgtype in sorted(types.items()):
                cls = message_class(msgtype)
                if cls is None:
                    log(
                        f"warning: not playing {topic}: message type {msgtype} is not installed (no Python module)"
                    )
                    continue
                (reliability, durability), agreed = playback_qos(recorded[topic].qos)
                if not agreed:
                    log(
                        f"warning: {topic}: its recorded publishers offered different QoS; publishing reliable, volatile"
                    )
                qos = QoSProfile(
                    history=HistoryPolicy.KEEP_LAST,
                    depth=qos_depth,
                    reliability=ReliabilityPolicy.BEST_EFFORT
                    if reliability == "best_effort"
                    else ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.TRANSIENT_LOCAL
                    if durability == "transient_local"
                    else DurabilityPolicy.VOLATILE,
                )
                out = output_name(topic, remaps, namespace)
                pubs[topic] = (out, node.create_publisher(cls, out, qos))
                result.published.setdefault(out, 0)
                result.qos[out] = (reliability, durability)
                log(
                    f"playing {topic} [{msgtype}] {reliability} {durability}"
                    + (f" as {out}" if out != topic else "")
                )
            if not pubs:
                raise BagError(f"{bag}: none of the selected topics can be published")
            clock_pub = None
            if clock_hz is not None:
                from rosgraph_msgs.msg import Clock

                clock_pub = node.create_publisher(
                    Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
                )

            wait_to_start(
                lambda: all(p.get_subscription_count() > 0 for _, p in pubs.values()),
                wait_for_subscribers,
                delay,
                stop,
            )

            def publish_clock(bag_ns: int) -> None:
                from builtin_interfaces.msg import Time
                from rosgraph_msgs.msg import Clock

                sec, nanosec = ns_to_sec_nanosec(bag_ns)
                clock_pub.publish(Clock(clock=Time(sec=sec, nanosec=nanosec)))
                result.clock_messages += 1

            def on_key(name: str) -> None:
                if name == "pause":
                    log(
                        "paused (space: resume, s: next message)"
                        if control.toggle(time.monotonic())
                        else "resumed"
                    )
                elif name == "step" and not control.step():
                    log("s (next message) works while paused (space pauses)")

            period = 1.0 / clock_hz if clock_hz else None
            first_wall = last_wall = None
            with KeyboardControls(on_key, enabled=keyboard) as keys:
                if keys.active:
                    log(
                        "keyboard controls: space pauses/resumes, s (or the right arrow) publishes the next message while paused"
                    )
                if control.paused:
                    log("paused (space: resume, s: next message)")
                while not stop.is_set():
                    control.start(time.monotonic(), t0)  # each pass starts at the offset
                    playable = (m for m in reader.messages_in_order(wanted, t0) if m.topic in pubs)
                    for m, stepped in paced(
                        playable,
                        control,
                        stop,
                        end=end,
                        clock_period=period,
                        publish_clock=publish_clock if clock_pub is not None else None,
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
    until = args.playback_until_nsec
    if args.playback_until_sec is not None:
        until = seconds_to_ns(args.playback_until_sec)
    result = play(
        args.bag,
        rate=args.rate,
        loop=args.loop,
        topics=args.topics,
        regex=args.regex,
        exclude_regex=args.exclude_regex,
        exclude_topics=args.exclude_topics,
        start_offset=args.start_offset,
        playback_duration=args.playback_duration,
        playback_until=until,
        start_paused=args.start_paused,
        keyboard=not args.disable_keyboard_controls,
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
