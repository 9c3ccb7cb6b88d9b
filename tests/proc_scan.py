"""Which processes a test run left behind, read from /proc: the processes started on a ROS
domain by this run (scan_domain, processes_on_domain, pids_on_domain), a process's children
(children_of) and whether a process is alive. An absence check never passes because /proc
could not be read: that is ProcUnreadable. Its own tests: tests/infra/test_proc_scan.py."""

from __future__ import annotations

import os
from pathlib import Path


class ProcUnreadable(RuntimeError):
    """/proc could not be searched: an empty answer would mean nothing."""


def _start_time(pid: str, proc: Path) -> str | None:
    """Field 22 of /proc/<pid>/stat (start time in clock ticks): a pid with its start time
    names one process, even after the pid is reused."""
    try:
        return (proc / pid / "stat").read_text().rpartition(")")[2].split()[19]
    except (OSError, IndexError):
        return None


def _unreadable_now(proc: Path = Path("/proc")) -> set[tuple[str, str | None]]:
    out = set()
    for pid in os.listdir(proc):
        if pid.isdigit():
            try:
                (proc / pid / "environ").read_bytes()
            except (FileNotFoundError, ProcessLookupError):
                pass
            except OSError:
                out.add((pid, _start_time(pid, proc)))
    return out


# Processes whose environment this session cannot read (here: pid 1, not dumpable) that
# were running before it started: none of them is a process a test started.
UNREADABLE_BEFORE = _unreadable_now()


def scan_domain(domain_id: int, proc: Path = Path("/proc"), known_unreadable=None) -> dict[int, str]:
    """{pid: command line} of the live processes (zombies excluded) this test run started
    (ros_env: CCTM_TEST_RUN=<our pid>) with ROS_DOMAIN_ID=domain_id, the test process excepted.

    A process that ends while it is being read is skipped (it is not running). One whose
    environment cannot be read raises ProcUnreadable unless it was running, unreadable,
    before this test session began (``known_unreadable``, default UNREADABLE_BEFORE), and so
    is none of the tests' processes. A /proc that cannot be listed or does not show this
    process (not a procfs) raises too: an absence check never passes because nothing could
    be looked at."""
    known = UNREADABLE_BEFORE if known_unreadable is None else known_unreadable
    try:
        entries = [e for e in os.listdir(proc) if e.isdigit()]
    except OSError as exc:
        raise ProcUnreadable(f"cannot list {proc}: {exc}") from exc
    if str(os.getpid()) not in entries:
        raise ProcUnreadable(f"{proc} does not show this process ({os.getpid()}): not a readable procfs")
    # this run's processes only: another session's `make test` (its make and shell carry the
    # ROS_DOMAIN_ID it was started with) may use an id inside this run's block
    needles = (f"ROS_DOMAIN_ID={domain_id}".encode(), f"CCTM_TEST_RUN={os.getpid()}".encode())
    found, unreadable = {}, []
    for pid in entries:
        if int(pid) == os.getpid():
            continue
        try:
            env = (proc / pid / "environ").read_bytes().split(b"\0")
            if all(n in env for n in needles) and alive(int(pid), proc):
                found[int(pid)] = (
                    (proc / pid / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                )
        except (FileNotFoundError, ProcessLookupError):
            continue  # it ended meanwhile
        except OSError as exc:
            if (pid, _start_time(pid, proc)) not in known:
                unreadable.append(f"{pid}: {exc}")
    if unreadable:
        raise ProcUnreadable(f"{len(unreadable)} processes in {proc} could not be read: {unreadable[:5]}")
    return found


def processes_on_domain(domain_id: int) -> list[str]:
    """Command lines of live processes started with ROS_DOMAIN_ID=domain_id (see scan_domain)."""
    return sorted(scan_domain(domain_id).values())


def pids_on_domain(domain_id: int) -> set[int]:
    """Pids of live processes (zombies excluded) started with ROS_DOMAIN_ID=domain_id."""
    return set(scan_domain(domain_id))


def children_of(pid: int) -> set[int]:
    """Pids of the live processes whose parent is ``pid``."""
    found = set()
    for child in os.listdir("/proc"):
        try:
            stat = Path(f"/proc/{child}/stat").read_text()
        except (OSError, ValueError):
            continue
        fields = stat.rpartition(")")[2].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.add(int(child))
    return found


def alive(pid: int, proc: Path = Path("/proc")) -> bool:
    """The process exists and is not a zombie (an orphan's zombie waits for whoever reaps)."""
    try:
        stat = (proc / str(pid) / "stat").read_text()
    except OSError:
        return False
    return stat.rpartition(")")[2].split()[0] != "Z"
