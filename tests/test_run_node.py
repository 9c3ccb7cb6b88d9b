"""runtime.run_node's stop: a node still alive SHUTDOWN_REPORT_AFTER s after Ctrl-C prints
its threads' stacks by itself, and one that stops in time prints nothing.

The node here is a plain rclpy node whose destroy_node takes as long as the test says: the
hang is real, made on purpose, and run_node is the one every cctm node runs under."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from ros_harness import kill_if_running, next_domain_id, popen, ros_env, wait_until

from cctm_model.ros.runtime import SHUTDOWN_REPORT_AFTER

NODE = """
import sys, time
from rclpy.node import Node
from cctm_model.ros.runtime import run_node

class SlowToStop(Node):
    def __init__(self):
        super().__init__("slow_to_stop")
        print("spinning", flush=True)

    def destroy_node(self):
        time.sleep(float(sys.argv[1]))
        super().destroy_node()

sys.exit(run_node(SlowToStop))
"""


def run_and_interrupt(tmp_path, destroy_takes: float) -> tuple[int, str]:
    out = tmp_path / "node.log"
    with open(out, "w") as fh:
        proc = popen(
            [sys.executable, "-c", NODE, str(destroy_takes)],
            env=ros_env(next_domain_id()),
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_until(lambda: "spinning" in out.read_text(), 30, "the node to spin")
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(destroy_takes + 30)
    finally:
        kill_if_running(proc)
    return code, out.read_text()


def test_a_node_hanging_after_ctrl_c_prints_its_stacks_by_itself(tmp_path):
    code, log = run_and_interrupt(tmp_path, SHUTDOWN_REPORT_AFTER + 2.0)
    assert code == 0, log
    assert "most recent call first" in log, log
    assert "destroy_node" in log  # where it hung
    assert "Traceback" not in log


@pytest.mark.parametrize("destroy_takes", [0.0, 1.0])
def test_a_node_stopping_in_time_prints_no_stacks(tmp_path, destroy_takes):
    code, log = run_and_interrupt(tmp_path, destroy_takes)
    assert code == 0, log
    assert "most recent call first" not in log and "Traceback" not in log, log


STARTING = """
import sys, time
import rclpy
from rclpy.node import Node
from cctm_model.ros.runtime import run_node

# The window before the node is up, made wide on purpose: rclpy.init (the real one) after a
# pause, or a node whose construction takes a while.
real_init = rclpy.init
def slow_init(*args, **kwargs):
    if sys.argv[1] == "init":
        print("starting", flush=True)
        time.sleep(5.0)
    real_init(*args, **kwargs)
rclpy.init = slow_init

class SlowToStart(Node):
    def __init__(self):
        if sys.argv[1] == "construction":
            print("starting", flush=True)
            time.sleep(5.0)
        super().__init__("slow_to_start")

sys.exit(run_node(SlowToStart))
"""


@pytest.mark.parametrize("during", ["init", "construction"])
def test_ctrl_c_before_the_node_is_up_exits_quietly(tmp_path, during):
    out = tmp_path / "node.log"
    with open(out, "w") as fh:
        proc = popen(
            [sys.executable, "-c", STARTING, during],
            env=ros_env(next_domain_id()),
            stdout=fh,
            stderr=subprocess.STDOUT,
        )
    try:
        wait_until(lambda: "starting" in out.read_text(), 30, "the node to start")
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(30)
    finally:
        kill_if_running(proc)
    log = out.read_text()
    assert code == 0, log
    assert "Traceback" not in log and "KeyboardInterrupt" not in log, log


RACE = """
import sys
import rclpy
from rclpy.node import Node
from cctm_model.ros import runtime

# The race of the CI failure, made deterministic: rclpy's SIGINT handler has shut the context
# down, so spinning raises RCLError (a RuntimeError), and our own SIGINT handler's
# KeyboardInterrupt lands while run_node checks rclpy.ok() to decide what that error means.
class ContextGone(Node):
    def __init__(self):
        super().__init__("context_gone")
        real_ok = rclpy.ok
        def ok_then_interrupted(*args, **kwargs):
            if sys.argv[1] == "interrupt" and not getattr(ok_then_interrupted, "fired", False):
                ok_then_interrupted.fired = True
                raise KeyboardInterrupt
            return real_ok(*args, **kwargs)
        runtime.rclpy.ok = ok_then_interrupted
        raise RuntimeError("failed to initialize wait set: the given context is not valid")

sys.exit(runtime.run_node(ContextGone))
"""


@pytest.mark.parametrize("case", ["interrupt", "plain"])
def test_a_runtime_error_with_a_ctrl_c_inside_its_check_is_a_normal_stop(tmp_path, case):
    """With the KeyboardInterrupt inside the check: exit 0, no traceback. Without a Ctrl-C
    (the context still valid): the RuntimeError is a real error and propagates (exit 1)."""
    code, log = run_script(RACE, case)
    if case == "interrupt":
        assert code == 0 and "Traceback" not in log, log
    else:
        assert code == 1 and "RuntimeError: failed to initialize wait set" in log, log


def run_script(script: str, *args: str) -> tuple[int, str]:
    """Run a node script to its end: (exit code, its stdout and stderr)."""
    proc = subprocess.run(
        [sys.executable, "-c", script, *args],
        env=ros_env(next_domain_id()),
        capture_output=True,
        text=True,
        timeout=60,
    )
    return proc.returncode, proc.stdout + proc.stderr


def test_the_finaliser_of_a_task_cut_short_by_ctrl_c_is_not_printed():
    """A Ctrl-C inside an rclpy Task's __init__ leaves a Task whose finaliser fails on
    '_exception' (seen once in inverse_node's log under load, failing a clean-stop check):
    run_node's unraisable hook drops that and a KeyboardInterrupt, and passes on the rest."""
    import gc

    from rclpy.task import Task

    from cctm_model.ros.runtime import _quiet_interrupt_hook

    class Failing:
        def __del__(self):
            raise ValueError("a real bug in a finaliser")

    passed_on = []
    previous = sys.unraisablehook
    sys.unraisablehook = _quiet_interrupt_hook(passed_on.append)
    try:
        half_built = Task.__new__(Task)  # as if __init__ had been interrupted at once
        del half_built
        failing = Failing()
        del failing
        gc.collect()
    finally:
        sys.unraisablehook = previous
    assert [type(u.exc_value) for u in passed_on] == [ValueError]


COMPILED_CUT_SHORT = """
import sys
from rclpy.node import Node
from cctm_model.ros.runtime import run_node

# What a Ctrl-C landing inside a numba kernel looks like to Python: a SystemError whose
# context is the KeyboardInterrupt (the signal handler ran inside the compiled call); inside
# rclpy's conversion of a message, a TypeError caused by it. Raised here from a timer
# callback, without a real signal, so that only the exception decides.
class CompiledCallback(Node):
    def __init__(self):
        super().__init__("compiled_callback")
        self.create_timer(0.05, self.tick)

    def tick(self):
        error = {"SystemError": SystemError, "TypeError": TypeError}[sys.argv[2]]
        if sys.argv[1] == "interrupt":
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as e:
                raise error("returned a result with an exception set") from e
        raise error("a real error")

sys.exit(run_node(CompiledCallback))
"""


@pytest.mark.parametrize("error", ["SystemError", "TypeError"])
@pytest.mark.parametrize("case", ["interrupt", "plain"])
def test_a_ctrl_c_inside_compiled_code_or_a_conversion_is_a_normal_stop(tmp_path, case, error):
    """A SystemError (compiled code) or TypeError (rclpy's message conversion) caused by a
    KeyboardInterrupt: exit 0, no traceback; one of its own: a real error (exit 1)."""
    code, log = run_script(COMPILED_CUT_SHORT, case, error)
    if case == "interrupt":
        assert code == 0 and "Traceback" not in log, log
    else:
        assert code == 1 and f"{error}: a real error" in log, log
