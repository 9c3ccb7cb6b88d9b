"""`cctm-bag`: record, play and inspect rosbag2 mcap bags (no `ros2 bag` needed).

    cctm-bag record -o BAG [--topics T ...] [--all] [-e REGEX] [--exclude-regex REGEX]
                    [--exclude-topics T ...] [--duration S] [-d S] [-b BYTES]
                    [--compression-mode file|message] [--use-sim-time] [--namespace NS]
    cctm-bag play BAG [--rate R] [--loop] [--topics T ...] [-e REGEX] [-x REGEX]
                      [--exclude-topics T ...] [--start-offset S] [--playback-duration S]
                      [--playback-until-sec T | --playback-until-nsec T] [--start-paused]
                      [--disable-keyboard-controls] [--remap FROM:=TO ...] [--clock [HZ]]
                      [--namespace NS]
    cctm-bag info BAG [--verify]

The options that ``ros2 bag`` (Jazzy) also has mean the same as there (``-d`` is the split
duration, as in ``ros2 bag record``; the stop time is ``--duration``).

Exit codes: 0 success (also after Ctrl-C), 2 a bad bag or bad arguments; ``info --verify``
exits 1 when it finds damage. ``info`` needs no rclpy; ``record`` and ``play`` import it
when they start.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections import Counter
from datetime import datetime, timezone

from ...bag import BagError, BagReader, BagWarning
from ...bag.verify import Verification, verify_reader
from ...topics import ns_to_seconds


def _positive(text: str) -> float:
    x = float(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return x


def _non_negative(text: str) -> float:
    x = float(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return x


def _positive_int(text: str) -> int:
    x = int(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return x


def format_qos(qos) -> str:
    """One offered QoS profile (rosbags Qos): reliability, durability, and the history when
    the bag knows it (what the graph reports of a publisher has none)."""

    def name(value) -> str:
        return getattr(value, "name", str(value)).lower()

    text = f"{name(qos.reliability)}, {name(qos.durability)}"
    history = name(qos.history)
    if history == "keep_last":
        text += f", keep_last({qos.depth})"
    elif history == "keep_all":
        text += ", keep_all"
    return text


def format_qos_list(profiles) -> list[str]:
    """The offered profiles of a topic, the same ones counted:
    ['reliable, volatile (4 publishers)']."""
    counts = Counter(format_qos(q) for q in profiles)
    return [text + (f" ({n} publishers)" if n > 1 else "") for text, n in counts.items()]


def format_info(reader: BagReader, verification: Verification | None = None) -> str:
    """The `cctm-bag info` text: duration, times, per-topic types and counts, problems; with
    a verification (``--verify``), what reading every chunk and record found."""
    lines = [f"bag:       {reader.path}"]
    if reader.start_time is not None:
        start = datetime.fromtimestamp(ns_to_seconds(reader.start_time), tz=timezone.utc)
        lines.append(f"duration:  {reader.duration:.3f} s")
        lines.append(f"start:     {start.isoformat()} ({reader.start_time} ns)")
    else:
        lines.append("duration:  0 s (no messages)")
    lines.append(f"messages:  {reader.message_count}")
    lines.append(f"read by:   {reader.report.mode}")
    if reader.custom_data:
        lines.append("custom data: " + ", ".join(f"{k}={v}" for k, v in sorted(reader.custom_data.items())))
    width = max([len(t) for t in reader.topics] + [5])
    lines.append("topics:")
    for name in sorted(reader.topics):
        t = reader.topics[name]
        embedded = "" if t.msgdef else "  (no embedded definition)"
        lines.append(f"  {name:<{width}}  {t.count:>7}  {t.msgtype}{embedded}")
        for text in format_qos_list(t.qos):  # what the recorded publishers offered
            lines.append(f"  {'':<{width}}  {'':>7}  qos: {text}")
    r = reader.report
    if verification is not None:
        lines += verification.lines()
    elif r.clean:
        # rosbags read the summary and metadata.yaml only: damage inside a chunk is unseen.
        lines.append(
            "integrity: not verified (only the summary and metadata.yaml were read; "
            "--verify reads every chunk and record)"
        )
    else:
        lines.append(f"integrity: PROBLEMS: {r.summary()}")
        lines += [f"  - {p}" for p in r.problems]
    return "\n".join(lines)


def main_info(args) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BagWarning)  # the report below lists them
        with BagReader(args.bag, full_scan=args.verify) as reader:
            verification = verify_reader(reader) if args.verify else None
            print(format_info(reader, verification))
    return 1 if verification is not None and not verification.ok else 0


def build_parser() -> argparse.ArgumentParser:
    """cctm-bag's arguments: the record, play and info subcommands."""
    ap = argparse.ArgumentParser(prog="cctm-bag", description="Record, play and inspect rosbag2 mcap bags.")
    sub = ap.add_subparsers(dest="command", required=True)
    _add_record(sub.add_parser("record", help="record live topics into a new bag"))
    _add_play(sub.add_parser("play", help="republish a bag with its recorded timing"))
    _add_info(sub.add_parser("info", help="duration, topics, counts and integrity of a bag"))
    return ap


def _add_exclusions(p: argparse.ArgumentParser, regex_help: str, topics_help: str) -> None:
    """-x/--exclude-regex (alias --exclude) and --exclude-topics, as ros2 bag has them."""
    p.add_argument(
        "-x",
        "--exclude-regex",
        "--exclude",
        dest="exclude_regex",
        metavar="REGEX",
        help=regex_help,
    )
    p.add_argument("--exclude-topics", nargs="+", metavar="T", help=topics_help)


def _add_qos_depth(p: argparse.ArgumentParser, queue: str) -> None:
    """--qos-depth: the keep-last depth of the ``queue`` ('subscription' or 'publisher')."""
    p.add_argument("--qos-depth", type=_positive_int, default=100, help=f"{queue} queue depth (default 100)")


def _add_record(rec: argparse.ArgumentParser) -> None:
    """cctm-bag record's arguments (RecordOptions' flags, and the output, topics, duration)."""
    rec.add_argument("-o", "--output", required=True, help="bag directory to create (must not exist)")
    rec.add_argument(
        "--topics",
        nargs="+",
        metavar="T",
        help="topic names or patterns ('*' one name component); default: the suite's topics",
    )
    rec.add_argument(
        "-a", "--all", action="store_true", help="every topic on the graph (but /rosout, /parameter_events)"
    )
    rec.add_argument("-e", "--regex", metavar="REGEX", help="also every topic a search for REGEX finds")
    _add_exclusions(
        rec, "leave out the topics a search for REGEX finds", "leave out these topics (names or patterns)"
    )
    rec.add_argument(
        "--duration",
        type=_positive,
        metavar="S",
        help="stop after S seconds of wall time (default: on Ctrl-C)",
    )
    rec.add_argument(
        "-d",
        "--max-bag-duration",
        type=_positive,
        metavar="S",
        help="split the bag into files of S seconds of log time",
    )
    rec.add_argument(
        "-b",
        "--max-bag-size",
        type=_positive_int,
        metavar="BYTES",
        help="split the bag into files of BYTES of messages",
    )
    rec.add_argument(
        "--compression-mode",
        choices=["none", "file", "message"],
        default="none",
        help="zstd-compress each file or each message (default none)",
    )
    rec.add_argument(
        "--compression-format",
        choices=["zstd"],
        default="zstd",
        help="the compression format (zstd, the only one)",
    )
    rec.add_argument(
        "--use-sim-time",
        action="store_true",
        help="log time from /clock; nothing is written before the first /clock",
    )
    rec.add_argument(
        "--namespace", default="/", metavar="NS", help="namespace relative topic names resolve in (default /)"
    )
    rec.add_argument(
        "--arm-config",
        metavar="YAML",
        help="arm config to name in the bag's metadata (cctm-eval's default --arm): "
        "a path, package://<pkg>/<path> or an installed arm's name; checked at start",
    )
    _add_qos_depth(rec, "subscription")


def _add_play(play: argparse.ArgumentParser) -> None:
    """cctm-bag play's arguments (PlayOptions' flags, and the bag)."""
    play.add_argument("bag")
    play.add_argument("-r", "--rate", type=_positive, default=1.0, help="rate factor (2 = twice as fast)")
    play.add_argument("-l", "--loop", action="store_true", help="start over at the end until Ctrl-C")
    play.add_argument(
        "--topics", nargs="+", metavar="T", help="play only these recorded topics (and those --regex finds)"
    )
    play.add_argument(
        "-e", "--regex", metavar="REGEX", help="play the topics a search for REGEX finds (and --topics)"
    )
    _add_exclusions(
        play, "do not play the topics a search for REGEX finds", "do not play these recorded topics"
    )
    _add_play_window(play)
    _add_play_output(play)


def _add_play_window(play: argparse.ArgumentParser) -> None:
    """Where in the bag play starts and stops."""
    play.add_argument(
        "--start-offset",
        type=_non_negative,
        default=0.0,
        metavar="S",
        help="skip the first S seconds of the bag",
    )
    play.add_argument(
        "--playback-duration",
        type=_positive,
        metavar="S",
        help="stop S seconds of bag time after the start (offset)",
    )
    until = play.add_mutually_exclusive_group()
    until.add_argument(
        "--playback-until-sec",
        type=_non_negative,
        metavar="T",
        help="stop after bag time T [s since the epoch]",
    )
    until.add_argument(
        "--playback-until-nsec", type=int, metavar="T", help="stop after bag time T [ns since the epoch]"
    )


def _add_play_output(play: argparse.ArgumentParser) -> None:
    """How play runs and publishes: pause, keys, names, /clock, waiting, queues."""
    play.add_argument(
        "-p",
        "--start-paused",
        action="store_true",
        help="start paused (space resumes, s publishes the next message)",
    )
    play.add_argument(
        "--disable-keyboard-controls",
        action="store_true",
        help="do not read space (pause/resume) and s (next message) from the terminal",
    )
    play.add_argument(
        "--remap",
        nargs="+",
        default=[],
        metavar="FROM:=TO",
        help="publish a recorded topic under another name",
    )
    play.add_argument(
        "--clock",
        type=_positive,
        nargs="?",
        const=100.0,
        metavar="HZ",
        help="publish /clock with the bag time at HZ (default 100)",
    )
    play.add_argument(
        "--namespace",
        metavar="NS",
        help="prepend NS to every topic but the global ones (/diagnostics, /clock, ...)",
    )
    play.add_argument(
        "--wait-for-subscribers",
        type=_non_negative,
        default=1.0,
        metavar="S",
        help="wait up to S s for subscribers first (default 1)",
    )
    play.add_argument(
        "-d",
        "--delay",
        type=_non_negative,
        default=0.5,
        metavar="S",
        help="then wait S s more before playing (default 0.5): "
        "lets discovery finish on the subscribers' side",
    )
    _add_qos_depth(play, "publisher")


def _add_info(info: argparse.ArgumentParser) -> None:
    """cctm-bag info's arguments."""
    info.add_argument("bag")
    info.add_argument(
        "--verify",
        action="store_true",
        help="read every chunk and record (CRCs, sizes, decoding) and say what is lost; exit 1 if damaged",
    )


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "info":
            return main_info(args)
        if args.command == "record":
            from .record import main_record

            return main_record(args)
        from .play import main_play

        return main_play(args)
    except (BagError, ValueError) as exc:
        print(f"cctm-bag {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C before the signal handlers are in place
        return 0


if __name__ == "__main__":
    sys.exit(main())
