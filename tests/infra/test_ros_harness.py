"""The test harness itself (tests/ros_harness.py): what a test starts through it dies with the
test process, however that process ends."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from helpers import ARMS
from proc_scan import alive, children_of
from ros_harness import next_domain_id, popen, read_lines, ros_env, wait_until

HARNESS_USER = """
import sys
sys.path.insert(0, sys.argv[1])
from ros_harness import Processes, bringup, read_lines, wait_for_line
from pathlib import Path

procs = Processes(int(sys.argv[2]), "harness_user")
sleeper = procs.run(["sleep", "600"], "sleeper")
proc, _ = bringup(Path(sys.argv[3]), "--arm", sys.argv[4], domain=int(sys.argv[2]))
lines = []
read_lines(proc.stdout, lines)
wait_for_line(lines, "all nodes up", proc)
print(sleeper.pid, proc.pid, flush=True)
sys.stdin.read()  # until killed
"""


def test_what_a_test_starts_dies_with_the_test_process(tmp_path):
    """A test process killed outright (pytest under kill -9, a CI time-out) takes with it what
    it started through the harness (Processes) and the bringups of these tests, and a bringup
    so ended takes its children: nothing is left orphaned to pid 1."""
    domain = next_domain_id()
    user = popen(
        [
            sys.executable,
            "-c",
            HARNESS_USER,
            str(Path(__file__).resolve().parents[1]),  # tests/
            str(domain),
            str(tmp_path),
            str(ARMS / "planar_50mm.yaml"),
        ],
        env=ros_env(domain),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    read_lines(user.stdout, lines)
    started: set[int] = set()
    try:
        wait_until(
            lambda: any(line.strip().replace(" ", "").isdigit() for line in lines) or user.poll() is not None,
            90,
            "the harness user to start a sleeper and a bringup",
        )
        sleeper, bringup_pid = (
            int(x) for x in next(line for line in lines if line.strip().replace(" ", "").isdigit()).split()
        )
        started = {sleeper, bringup_pid, *children_of(bringup_pid)}
        assert len(started) == 2 + 5 and all(alive(pid) for pid in started), (
            started,
            "".join(lines),
        )  # the positive control
        os.kill(user.pid, signal.SIGKILL)
        user.wait(10)
        wait_until(
            lambda: not any(alive(pid) for pid in started),
            30,
            f"{sorted(started)} to die with the test process",
        )
    finally:
        if user.poll() is None:
            user.kill()
            user.wait(5)
        for pid in started:  # what a failing run left
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
