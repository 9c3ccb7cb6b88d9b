"""bench/soak.py's pure parts: the quiet rule, the /proc parsing, the CPU shares and table, and
whether a run is appended to bench/RESULTS.md. No ROS graph, no clock."""

import sys

import pytest
from helpers import REPO

sys.path.insert(0, str(REPO / "bench"))
import soak  # noqa: E402

# /proc/stat of a 2-CPU machine: user nice system idle iowait irq softirq steal guest guest_nice
STAT = "cpu  {} 0 {} {} {} 0 {} {} 0 0\ncpu0 1 0 1 1 0 0 0 0 0 0\nintr 12345\n"


def stat(user=0, system=0, idle=0, iowait=0, softirq=0, steal=0):
    return STAT.format(user, system, idle, iowait, softirq, steal)


@pytest.mark.parametrize(
    "load1, busy, cpus, quiet",
    [
        (0.0, 0.0, 2, True),
        (0.49, 0.09, 2, True),
        (0.5, 0.05, 2, False),  # the load average at the threshold (0.25 x 2)
        (0.2, 0.10, 2, False),  # the busy share at the threshold
        (1.9, 0.05, 8, True),  # the load threshold scales with the CPUs (0.25 x 8 = 2)
        (2.0, 0.05, 8, False),
        (15.6, 0.9, 2, False),  # the RESULTS.md soak of 2026-12-15: seven other sessions
    ],
)
def test_quiet_rule(load1, busy, cpus, quiet):
    got, why = soak.machine_was_quiet(load1, busy, cpus)
    assert got is quiet
    assert why.startswith("quiet: " if quiet else "busy: ")
    assert f"load average {load1:.2f}" in why and f"{100 * busy:.0f} % busy" in why


def test_busy_names_each_threshold_missed():
    assert "the load average too high" in soak.machine_was_quiet(1.0, 0.0, 2)[1]
    assert "the busy share too high" in soak.machine_was_quiet(0.0, 0.5, 2)[1]
    assert "the load average and the busy share too high" in soak.machine_was_quiet(1.0, 0.5, 2)[1]


def test_parse_cpu_stat_counts_steal_as_busy_and_iowait_as_idle():
    busy, total = soak.parse_cpu_stat(stat(user=100, system=20, idle=300, iowait=50, softirq=5, steal=25))
    assert busy == 150
    assert total == 500


def test_parse_cpu_stat_without_cpu_line():
    with pytest.raises(ValueError):
        soak.parse_cpu_stat("cpu0 1 2 3 4 5 6 7 8\n")


def test_busy_share_less_own_ticks_and_clamped():
    before = soak.parse_cpu_stat(stat(user=100, idle=100))
    after = soak.parse_cpu_stat(stat(user=150, idle=250))  # 50 busy of 200
    assert soak.busy_share(before, after) == pytest.approx(0.25)
    assert soak.busy_share(before, after, own_ticks=10) == pytest.approx(0.2)
    assert soak.busy_share(before, after, own_ticks=80) == 0.0
    assert soak.busy_share(before, before) == 0.0  # no time passed


def test_parse_pid_ticks_with_spaces_and_parentheses_in_the_name():
    # pid (comm) state ppid pgrp session tty tpgid flags minflt cminflt majflt cmajflt utime stime cutime
    text = "4242 (python3 (a) b) S 1 4242 4242 0 -1 4194304 10 0 0 0 123 45 7 8 20 0 5 0 160226"
    assert soak.parse_pid_ticks(text) == 168  # utime + stime; the children's cutime, cstime not


def test_cpu_ticks_of_a_missing_process():
    assert soak.cpu_ticks(2**22 + 1) is None  # above pid_max's ceiling: never a process
    assert isinstance(soak.cpu_ticks("self"), int)


def test_cpu_shares():
    start = {"bringup": 100, "model_node": 1000, "fit_node": 50, "gone": 5}
    end = {"bringup": 106, "model_node": 4000, "fit_node": 50, "gone": None}
    shares = soak.cpu_shares(start, end, seconds=60.0, clk_tck=100)
    assert shares == {
        "bringup": pytest.approx(0.001),
        "model_node": pytest.approx(0.5),
        "fit_node": 0.0,
        "gone": None,
    }
    assert soak.cpu_shares({"a": 1}, {"a": 2}, seconds=0.0, clk_tck=100) == {"a": None}


def test_cpu_table_total_of_the_suite():
    rows = soak.cpu_table({"bringup": 0.01, "model_node": 0.43, "gone": None}, own=0.2, rest=0.9)
    assert rows[:2] == ["| process | CPU over the last minute [cores] |", "|---|---|"]
    assert "| model_node | 0.43 |" in rows
    assert "| gone | ended |" in rows
    assert "| **suite total** | **0.44** |" in rows
    assert rows[-2:] == ["| soak (this process) | 0.20 |", "| rest of the machine | 0.90 |"]


@pytest.mark.parametrize(
    "record, record_busy, quiet, append, says",
    [
        (True, False, True, True, "appended to bench/RESULTS.md: the machine was quiet"),
        (True, False, False, False, "not appended to bench/RESULTS.md: the machine was busy"),
        (True, True, False, True, "as a busy machine's run (--record-busy)"),
        (False, False, True, False, "--no-record"),
        (False, True, False, False, "--no-record"),  # --no-record wins over --record-busy
    ],
)
def test_record_decision(record, record_busy, quiet, append, says):
    why = "quiet: figures" if quiet else "busy: figures"
    got, sentence = soak.record_decision(record, record_busy, quiet, why)
    assert got is append
    assert says in sentence and why in sentence


def test_heading_names_a_busy_machine():
    quiet = soak.heading("2026-12-22 10:00", "helical_50mm", 10, True, 0.1)
    assert quiet == "### 2026-12-22 10:00: helical_50mm, 10 min, regulator_sim at 1000 Hz"
    busy = soak.heading("2026-12-22 10:00", "helical_50mm", 10, False, 1.234)
    assert busy == quiet + " (busy machine: load average 1.23 before the start)"


def test_quiet_line_states_the_rule():
    q = soak.Quiet((1.21, 1.07, 1.04), 0.6, 2)
    assert not q.quiet
    assert "load average 1.21 / 1.07 / 1.04" in q.line() and "60 % busy" in q.line()
    assert "busy by the rule" in q.line()
