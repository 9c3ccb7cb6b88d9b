"""The /proc scanner (tests/proc_scan.py) that the bringup and harness tests' "nothing is left
running" checks rely on: it finds what it must, and refuses to answer when it cannot look."""

import os
import subprocess

import pytest
from proc_scan import ProcUnreadable, pids_on_domain, processes_on_domain, scan_domain
from ros_harness import next_domain_id, ros_env


def test_the_domain_scan_finds_a_process_on_the_domain_and_refuses_to_answer_blind(tmp_path):
    """The positive control of every `processes_on_domain(...) == []` below: a process
    started on the domain is found (and no longer once it has ended), one on another domain
    is not; a /proc that cannot be read is an error, never an empty answer."""
    domain = next_domain_id()
    sleeper = subprocess.Popen(["sleep", "60"], env=ros_env(domain))
    other = subprocess.Popen(
        ["sleep", "60"], env=ros_env(domain + 1000)
    )  # not a valid domain: no node uses it
    elsewhere = subprocess.Popen(["sleep", "61"], env={**ros_env(domain), "CCTM_TEST_RUN": "another run"})
    try:
        assert pids_on_domain(domain) == {sleeper.pid}
        assert processes_on_domain(domain) == ["sleep 60 "]
    finally:
        for p in (sleeper, other, elsewhere):
            p.kill()
            p.wait(5)
    assert processes_on_domain(domain) == []
    with pytest.raises(ProcUnreadable, match="cannot list"):
        scan_domain(domain, tmp_path / "no_proc")
    fake = tmp_path / "proc"
    (fake / "1").mkdir(parents=True)  # a directory that is not procfs: this process is not in it
    with pytest.raises(ProcUnreadable, match="does not show this process"):
        scan_domain(domain, fake)
    me = fake / str(os.getpid())
    me.mkdir()
    (fake / "1" / "environ").mkdir()  # reading it fails (IsADirectoryError), not "ended meanwhile"
    with pytest.raises(ProcUnreadable, match="1 processes in .* could not be read"):
        scan_domain(domain, fake)
    assert (
        scan_domain(domain, fake, known_unreadable={("1", None)}) == {}
    )  # unreadable before the session: not ours
