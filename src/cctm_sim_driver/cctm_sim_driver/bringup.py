"""Bring up the simulated suite for one arm, without `launch` (no wheel exists for it).

    bringup --arm config/arms/helical_50mm.yaml [--scenario config/scenarios/sweep.yaml]
            [--namespace /arm1] [--params-file config/sim_realistic.yaml] [--record out/run/bag]

Starts regulator_sim, camera_sim, model_node and inverse_node as child processes (as on a
real deployment), waits until they are all on the graph, optionally runs a pressure scenario
(once their first measurements have come; printing one line per step), and stops everything
cleanly on Ctrl-C, SIGTERM or SIGHUP (the terminal closed) or when the scenario ends. A
bringup killed outright (kill -9) takes its children with it: each one is started with a
parent-death signal (PR_SET_PDEATHSIG).

This module is the launcher (the command line and its phases); the suite it drives is in
suite.py, its child processes in processes.py, the parameters files' checks in
params_files.py. Their public names are importable from here too.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np

from cctm_model import ConfigError

from .params_files import arm_params_files, check_params_file, node_key_matches
from .processes import PR_SET_PDEATHSIG, Child, die_with_parent, executable, kill_after_stack_dump, say
from .scenario import Scenario, load_scenario
from .suite import (
    NODES,
    TAG_NODES,
    StepMeasurement,
    Suite,
    format_step,
    run_scenario,
    wait_for_measurements,
)

__all__ = [
    "NODES",
    "PR_SET_PDEATHSIG",
    "TAG_NODES",
    "Child",
    "StepMeasurement",
    "Suite",
    "arm_params_files",
    "check_params_file",
    "die_with_parent",
    "executable",
    "format_step",
    "kill_after_stack_dump",
    "main",
    "node_key_matches",
    "parser",
    "run",
    "run_scenario",
    "say",
    "wait_for_measurements",
]


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="bringup", description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--arm",
        default="config/arms/helical_50mm.yaml",
        help="arm YAML: a path, package://cctm_model/config/arms/<arm>.yaml or an installed arm's name "
        "(default: %(default)s)",
    )
    ap.add_argument("--scenario", help="scenario YAML to run, then stop (default: run until Ctrl-C)")
    ap.add_argument("--namespace", default="", help="ROS namespace of the arm, e.g. /arm1")
    ap.add_argument(
        "--params-file",
        help="ROS 2 parameters YAML passed to every node, then its overlay for the arm "
        "(<dir>/<stem>/<arm>.yaml) when there is one",
    )
    ap.add_argument("--log-dir", default="log/bringup", help="child process logs (default: %(default)s)")
    ap.add_argument(
        "--startup-timeout",
        type=float,
        default=30.0,
        help="s to wait for the nodes, and with a scenario as long again for their first messages "
        "(default: %(default)s)",
    )
    ap.add_argument("--duration", type=float, help="without a scenario: stop after this many s")
    ap.add_argument(
        "--record",
        metavar="BAG",
        help="record the suite's topics into this rosbag2 mcap bag (cctm-bag record)",
    )
    ap.add_argument(
        "--record-topics",
        nargs="+",
        metavar="T",
        help="with --record: only these topics or patterns (default: the suite's)",
    )
    return ap


def main(argv=None) -> int:
    return run(parser().parse_args(argv))[0]


def run(args: argparse.Namespace) -> tuple[int, list[StepMeasurement]]:
    """Bring the suite up, run the scenario (if any), stop; -> (exit status, step results)."""
    try:
        suite = _suite(args)
        scenario = load_scenario(args.scenario, suite.arm) if args.scenario else None
    except ConfigError as e:
        say(f"bringup: {e}", file=sys.stderr)
        return 2, []
    stop = _stop_on_signals()
    driver = _Driver(suite)
    status = 0
    results: list[StepMeasurement] = []
    suite.start()
    children = ", ".join(c.name for c in suite.children)
    say(f"bringup: {suite.arm.name}: started {children} (logs in {args.log_dir})")
    try:
        status, results = _drive(suite, scenario, stop, args)
    finally:
        status = _stop_suite(suite, status)
        driver.close()
    return status, results


def _suite(args: argparse.Namespace) -> Suite:
    """The suite of ``args``, with the recorder as an extra child under --record."""
    extra = []
    if args.record:
        extra.append(("recorder", _recorder_command(args)))
    return Suite(
        args.arm,
        args.namespace,
        Path(args.params_file) if args.params_file else None,
        Path(args.log_dir),
        extra,
        record_topics=args.record_topics,
    )


def _recorder_command(args: argparse.Namespace) -> list[str]:
    """cctm-bag record of the suite's topics (or --record-topics) into --record."""
    return [
        executable("cctm_model", "cctm-bag"),
        "record",
        "-o",
        str(args.record),
        "--arm-config",
        str(args.arm),
        "--namespace",
        args.namespace or "/",
        *(["--topics", *args.record_topics] if args.record_topics else []),
    ]


def _stop_on_signals() -> threading.Event:
    """An event set on SIGINT, SIGTERM and SIGHUP: the terminal closed or the ssh session
    dropped stops as Ctrl-C does. What bringup prints from then on may find no terminal:
    say() drops it rather than stop half-way."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    return stop


class _Driver:
    """The suite's rclpy node in a context of its own, spun in a thread (rclpy's signal
    handlers off: bringup's own stop it)."""

    def __init__(self, suite: Suite):
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions

        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = suite.create_node(self.context)
        # The events executor, as the nodes': the monitor hears model_node's state with every
        # pressure set (~1000 messages/s), and the single-threaded executor's wait set, rebuilt
        # in Python at each wake-up, cost ~0.35 ms a message (bringup 0.38 cores in the soak);
        # its spin_once releases the GIL while it waits, so the scenario's thread runs freely.
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spinning = threading.Event()
        self.spinning.set()
        self.spinner = threading.Thread(
            target=lambda: _spin(self.executor, self.context, self.spinning), daemon=True
        )
        self.spinner.start()

    def close(self) -> None:
        """Join the spinner before tearing rclpy down: a thread left inside a wait set when
        the interpreter exits aborts the process (std::terminate)."""
        import rclpy

        self.spinning.clear()
        self.spinner.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _drive(
    suite: Suite, scenario: Scenario | None, stop: threading.Event, args: argparse.Namespace
) -> tuple[int, list[StepMeasurement]]:
    """Wait for the nodes, then run the scenario or stay up (until --duration, a stop or a
    child's death); -> (exit status, step results)."""
    missing = _wait_for_graph(suite, stop, args.startup_timeout)
    dead = suite.dead_children()
    if dead or (missing and not stop.is_set()):
        for c in dead:
            say(f"bringup: {c.name} exited with code {c.proc.returncode}:\n{c.tail()}", file=sys.stderr)
        if missing and not dead:
            waited = f"{args.startup_timeout:.0f} s"
            say(f"bringup: nodes not on the graph after {waited}: {', '.join(missing)}", file=sys.stderr)
        return 1, []
    if stop.is_set():
        return 0, []
    say("bringup: all nodes up")
    status, results = 0, []
    if scenario is not None:
        status, results = _scenario_once_heard(suite, scenario, stop, args.startup_timeout)
    else:
        end = time.monotonic() + args.duration if args.duration else float("inf")
        while not stop.is_set() and time.monotonic() < end and not suite.dead_children():
            stop.wait(0.2)
    for c in suite.dead_children():
        say(f"bringup: {c.name} died with code {c.proc.returncode}:\n{c.tail()}", file=sys.stderr)
        status = 1
    return status, results


def _wait_for_graph(suite: Suite, stop: threading.Event, timeout: float) -> list[str]:
    """Wait until every node is on the graph (see Suite.graph_ready), a child dies, ``stop``
    is set or ``timeout`` s pass; -> what is still missing."""
    deadline = time.monotonic() + timeout
    while (missing := suite.graph_ready()) and not stop.is_set():
        if suite.dead_children() or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    return missing


def _scenario_once_heard(
    suite: Suite, scenario: Scenario, stop: threading.Event, timeout: float
) -> tuple[int, list[StepMeasurement]]:
    """Run the scenario once every stream a step is measured from has been heard (on the
    graph is not yet sending: on a slow, loaded machine the first steps would be measured
    from nothing), then vent; -> (exit status, step results)."""
    missing = wait_for_measurements(suite, stop, timeout)
    if missing and not stop.is_set() and not suite.dead_children():
        say(f"bringup: nothing heard after {timeout:.0f} s on {', '.join(missing)}", file=sys.stderr)
        return 1, []
    if missing:
        return 0, []
    say(f"bringup: scenario {scenario.name}: {len(scenario.steps)} steps, {scenario.duration:.0f} s")
    results = run_scenario(suite, scenario, stop, on_step=lambda r: say(format_step(r)))
    status = 1 if len(results) < len(scenario.steps) and not stop.is_set() else 0
    suite.command(np.full(suite.arm.n_actuators, suite.arm.pressure_limits[0]))  # vent before stopping
    time.sleep(0.2)
    return status, results


def _stop_suite(suite: Suite, status: int) -> int:
    """Stop the children and say how they exited; -> the exit status, 1 for an unclean exit
    of one of them when it was 0."""
    codes = suite.stop()
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT, -signal.SIGTERM)}
    if bad and status == 0:
        say(f"bringup: unclean exit of {bad}", file=sys.stderr)
        status = 1
    say(f"bringup: stopped ({', '.join(f'{n}={c}' for n, c in codes.items())})")
    return status


def _spin(executor, context, spinning: threading.Event):
    while spinning.is_set() and context.ok():
        try:
            executor.spin_once(timeout_sec=0.05)
        except Exception:
            if context.ok():
                raise


if __name__ == "__main__":
    sys.exit(main())
