"""bringup's child processes: starting one in its own session with a parent-death signal,
stopping one that hangs after a stack dump, and the printing that survives a hang-up."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from cctm_model.ros.runtime import STACK_DUMP_SIGNAL

__all__ = ["Child", "die_with_parent", "executable", "kill_after_stack_dump", "say", "PR_SET_PDEATHSIG"]


def say(text: str, file=None) -> None:
    """print, flushed, that never fails: after a hang-up the terminal is gone (EIO) or a pipe
    reader has left (EPIPE), and bringup must still stop its children."""
    try:
        print(text, file=file or sys.stdout, flush=True)
    except (OSError, ValueError):
        pass


def executable(package: str, name: str) -> str:
    """lib/<package>/<name> under the package's install prefix (where `ros2 run` looks)."""
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(package)) / "lib" / package / name)


def kill_group(pid: int) -> None:
    """SIGKILL the process group ``pid`` leads, if there is one left."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def kill_after_stack_dump(proc: subprocess.Popen, wait: float = 1.0) -> None:
    """SIGKILL the process group of a node that did not stop, after asking it
    (STACK_DUMP_SIGNAL) to print its threads' stacks, so that its log shows where it hung."""
    try:
        os.kill(proc.pid, STACK_DUMP_SIGNAL)
        proc.wait(wait)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    kill_group(proc.pid)
    proc.wait(5)


#: prctl(2) option: the signal a process gets when the thread that forked it ends.
PR_SET_PDEATHSIG = 1
# Looked up once, here: the hook below runs between fork and exec, where it must do as little
# as possible (no import, no lookup) since other threads' locks may be held in the child.
_prctl = ctypes.CDLL(None, use_errno=True).prctl
_prctl.argtypes = (ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong)


def die_with_parent(sig: int):
    """A ``preexec_fn`` for Popen: the child gets ``sig`` when the calling thread, the parent,
    ends, however it ends (kill -9 included). If the parent is already gone by the time the
    child gets here, the child kills itself: it would never get the signal."""
    parent = os.getpid()

    def hook():
        if _prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0) != 0 or os.getppid() != parent:
            os.kill(os.getpid(), signal.SIGKILL)

    return hook


@dataclass
class Child:
    name: str
    cmd: list[str]
    log: Path | None
    proc: subprocess.Popen | None = None
    #: What the child gets if bringup dies without stopping it (kill -9): a node has nothing
    #: to save and is killed; the recorder is stopped with SIGTERM, on which it closes its bag.
    death_signal: int = signal.SIGKILL

    def start(self, env):
        """Start the process; call it from the thread that stays until the child is stopped
        (the main thread): the parent-death signal fires when the forking thread ends."""
        out = open(self.log, "w") if self.log else None
        # Own session: a terminal Ctrl-C (or hang-up) reaches bringup only, which then stops
        # the children in order; the parent-death signal covers a bringup that cannot.
        self.proc = subprocess.Popen(
            self.cmd,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT if out else None,
            start_new_session=True,
            preexec_fn=die_with_parent(self.death_signal),
        )
        if out:
            out.close()

    def running(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def tail(self, lines: int = 15) -> str:
        if not self.log or not self.log.exists():
            return ""
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
