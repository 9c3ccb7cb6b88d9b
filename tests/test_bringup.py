"""bringup starts and stops the whole suite; scenarios run; nothing is left behind."""

import fcntl
import os
import pty
import select
import signal
import subprocess
import termios
import threading
import time
from pathlib import Path

import pytest
from helpers import ARMS, CONFIG
from proc_scan import alive, children_of, pids_on_domain, processes_on_domain
from ros_harness import (
    Probe,
    bringup,
    executable,
    kill_if_running,
    next_domain_id,
    popen,
    read_lines,
    ros_env,
    wait_for_line,
    wait_until,
)

NODE_NAMES = {"regulator_sim", "camera_sim", "model_node", "inverse_node"}


def running_programs(pid: int) -> set[str]:
    """Names of the programs (the script python runs, e.g. model_node) the children of
    ``pid`` have exec'd; a child forked but not yet exec'd still runs its parent's."""
    names = set()
    for child in children_of(pid):
        try:
            argv = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        names.update(Path(a.decode(errors="replace")).name for a in argv[:2])
    return names & (NODE_NAMES | {"fit_node", "cctm-bag"})


def finish(proc, timeout):
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"bringup did not finish in {timeout} s:\n{out}")
    return out


def test_scenario_runs_and_everything_stops(tmp_path):
    """Every step is measured, however slow the machine: the first step's clock starts once
    model_node, camera_sim and fit_node have been heard (on the graph is not yet sending), so
    even a first step of 50 ms has pressures, a shape and a tag-measured tip."""
    from cctm_model import ArmModel

    p_min, p_max = ArmModel.from_yaml(ARMS / "planar_50mm.yaml").pressure_limits
    scenario = tmp_path / "steps.yaml"
    scenario.write_text(
        "sequence:\n  - {hold: 0.05, pressures: {}}\n"
        f"  - {{hold: 0.8, pressures: {{m1: {(p_min + p_max) / 2}}}}}\n"
        f"  - {{hold: 0.8, pressures: {{m1: {p_max}}}}}\n"
    )
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "planar_50mm.yaml"), "--scenario", str(scenario))
    out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert "all nodes up" in out
    step_lines = [line for line in out.splitlines() if " kPa " in line and "bend" in line]
    assert len(step_lines) == 3, out
    for line in step_lines:  # measured pressures, bending angle, both tips and their distance
        assert "  ---  " not in line and "nan" not in line and " err " in line, out
    # m1 at p_max bends the arm: the printed bending angle is far from 0
    assert step_lines[2].startswith("m1 ") and "bend  0.000" not in step_lines[2], out
    assert "stopped (" in out and "=0" in out
    assert processes_on_domain(domain) == []
    for name in ("regulator_sim", "camera_sim", "model_node", "inverse_node"):
        assert (tmp_path / "logs" / f"{name}.log").exists()


def test_a_scenario_waits_for_every_stream_a_step_is_measured_from(tmp_path):
    """Suite.measurements_missing names what has not been heard yet (model_node's state,
    camera_sim's tags, with a tag layout fit_node's fitted state); wait_for_measurements
    returns it when its time is up or bringup is told to stop, and nothing once all came."""
    from cctm_msgs.msg import EquilibriumState, TagObservations
    from cctm_sim_driver.bringup import Suite, wait_for_measurements

    suite = Suite(ARMS / "planar_50mm.yaml", "/arm1", log_dir=tmp_path / "logs")  # a tag layout: fit_node too
    everything = [
        "/arm1/equilibrium/state (model_node)",
        "/arm1/camera/tags (camera_sim)",
        "/arm1/measured/state (fit_node)",
    ]
    assert suite.measurements_missing() == everything
    stop = threading.Event()

    def waited(timeout, then=lambda: None):
        """wait_for_measurements(suite, stop, timeout) in a thread, ``then`` run beside it;
        its answer, or the test fails if it still waits 30 s later (it never returned)."""
        got = []
        waiter = threading.Thread(
            target=lambda: got.append(wait_for_measurements(suite, stop, timeout)), daemon=True
        )
        waiter.start()
        then()
        waiter.join(30)
        assert got, "wait_for_measurements did not return"
        return got[0]

    assert waited(0.2) == everything  # its time up: what is missing
    suite._on_state(EquilibriumState())
    suite._on_tags(TagObservations())
    assert waited(0.2) == everything[2:]
    assert (
        waited(float("inf"), then=stop.set) == everything[2:]
    )  # no time limit: told to stop (Ctrl-C) ends it
    stop.clear()
    suite._on_measured(EquilibriumState())
    assert waited(float("inf")) == []
    bare = tmp_path / "bare_arm.yaml"
    text = (ARMS / "planar_50mm.yaml").read_text()
    bare.write_text(text[: text.index("# Tags:")].replace("../muscle.yaml", str(ARMS.parent / "muscle.yaml")))
    no_layout = Suite(bare)
    assert no_layout.arm.tags is None
    no_layout._on_state(EquilibriumState())
    no_layout._on_tags(TagObservations())
    assert no_layout.measurements_missing() == []  # no fit_node to wait for


def test_the_monitor_keeps_the_newest_of_each_stream_and_reads_it_when_it_looks(ros, monkeypatch):
    """bringup's monitor hears model_node's state at every pressure set (~1 kHz) but reads it
    only when it looks (a step's end, the wait for the first measurements, a target's frame):
    each subscription keeps the newest sample (depth 1), its callback, run by bringup's
    executor, keeps it serialised, and latest() gives the newest of each stream, deserialised
    once. Spun and closed as bringup does."""
    from cctm_msgs.msg import EquilibriumState, TagObservations
    from cctm_sim_driver.bringup import Suite, _Driver

    procs, probe = ros
    suite = Suite(ARMS / "planar_50mm.yaml", "/arm1")
    monkeypatch.setenv("ROS_DOMAIN_ID", str(procs.domain_id))
    driver = _Driver(suite)
    try:
        subs = {s.topic_name: s for s in driver.node.subscriptions}
        watched = ["/arm1/equilibrium/state", "/arm1/camera/tags", "/arm1/measured/state"]
        assert sorted(subs) == sorted(watched)
        assert all(s.raw and s.qos_profile.depth == 1 for s in subs.values())
        state, tags, measured = (
            probe.publisher(kind, topic)
            for kind, topic in zip((EquilibriumState, TagObservations, EquilibriumState), watched)
        )
        for pub in (state, tags, measured):
            wait_until(lambda pub=pub: pub.get_subscription_count() > 0, 20, f"bringup on {pub.topic_name}")
        assert suite.latest() == (None, None, None)
        for k in range(1, 21):  # a burst, faster than anyone looks
            state.publish(EquilibriumState(curvature=float(k)))
        tags.publish(TagObservations(tag_ids=[3]))
        measured.publish(EquilibriumState(torsion=0.5))

        # The newest sample, whatever came before it (an older one may be read first if the
        # last had not arrived yet: they come in order).
        def newest_is(curvature):
            return lambda: (got := suite.latest()[0]) is not None and got.curvature == curvature

        wait_until(newest_is(20.0), 20, "the burst's last state")
        wait_until(lambda: None not in suite.latest(), 20, "the tags and the fitted state")
        got, tags_seen, fitted = suite.latest()
        assert list(tags_seen.tag_ids) == [3] and fitted.torsion == 0.5
        assert suite.latest()[0] is got  # nothing new heard: the same message, not read again
        assert suite.measurements_missing() == []
        state.publish(EquilibriumState(curvature=21.0))
        wait_until(newest_is(21.0), 20, "a state sent later")
        assert suite.latest()[1] is tags_seen
    finally:
        driver.close()


def test_ctrl_c_stops_the_suite_cleanly(tmp_path):
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "helical_50mm.yaml"), "--namespace", "/arm1")
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    deadline = time.monotonic() + 60
    # wait until the suite is up, then interrupt bringup as a terminal Ctrl-C would
    while (
        time.monotonic() < deadline
        and not any("all nodes up" in line for line in lines)
        and proc.poll() is None
    ):
        time.sleep(0.1)
    assert any("all nodes up" in line for line in lines), "".join(lines)
    assert len(processes_on_domain(domain)) >= 5
    # stop it mid-stream (bringup's own subscriptions busy), not at the first moment it is up
    from cctm_msgs.msg import EquilibriumState

    probe = Probe(domain)
    try:
        states = probe.collect(EquilibriumState, "/arm1/equilibrium/state")
        wait_until(lambda: len(states) >= 3, 60, "model_node's states flowing")
    finally:
        probe.close()
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(60)
    reader.join(5)
    out = "".join(lines)
    assert proc.returncode == 0, out
    assert "stopped (" in out
    assert processes_on_domain(domain) == [], out


def test_a_failing_node_stops_the_rest(tmp_path):
    params = tmp_path / "bad.yaml"
    params.write_text("model_node:\n  ros__parameters:\n    num_samples: 1\n")  # outside 2..1000
    proc, domain = bringup(
        tmp_path,
        "--arm",
        str(ARMS / "planar_50mm.yaml"),
        "--params-file",
        str(params),
        "--startup-timeout",
        "20",
    )
    out = finish(proc, 90)
    assert proc.returncode == 1, out
    # It exits in its constructor, after its node is created: whether bringup's startup wait
    # saw it on the graph first ("died") or not ("exited") is a race on a slow machine.
    assert "model_node exited with code 2" in out or "model_node died with code 2" in out, out
    assert "num_samples" in out  # its reason, from its log's tail
    assert processes_on_domain(domain) == []


def test_bad_arm_config_is_a_clear_error(tmp_path):
    proc, _ = bringup(tmp_path, "--arm", str(tmp_path / "nope.yaml"))
    out = finish(proc, 30)
    assert proc.returncode == 2 and "nope.yaml" in out and "cannot be read" in out


def test_a_params_key_that_misses_its_node_in_the_namespace_is_an_error(tmp_path):
    """A bare `camera_sim:` under --namespace /arm1 would be ignored by every node without a
    word: bringup refuses it (exit code 2, naming the file and the key) before starting any."""
    params = tmp_path / "bare.yaml"
    params.write_text("camera_sim:\n  ros__parameters: {rate: 10.0}\n")
    proc, domain = bringup(
        tmp_path,
        "--arm",
        str(ARMS / "planar_50mm.yaml"),
        "--namespace",
        "/arm1",
        "--params-file",
        str(params),
    )
    out = finish(proc, 30)
    assert proc.returncode == 2, out
    assert (
        "bare.yaml: camera_sim: does not match the node /arm1/camera_sim" in out and "'/**/camera_sim'" in out
    ), out
    assert "started" not in out and processes_on_domain(domain) == []


def test_params_file_keys_match_as_rcl_does(tmp_path):
    from cctm_model import ConfigError
    from cctm_sim_driver.bringup import check_params_file, node_key_matches

    assert node_key_matches("camera_sim", "/camera_sim") and not node_key_matches(
        "camera_sim", "/arm1/camera_sim"
    )
    assert node_key_matches("/**/camera_sim", "/arm1/camera_sim") and node_key_matches(
        "/**/camera_sim", "/camera_sim"
    )
    assert node_key_matches("/**/camera_sim", "/a/b/camera_sim") and not node_key_matches(
        "/**/camera_sim", "/arm1/model_node"
    )
    assert node_key_matches("/*/camera_sim", "/arm1/camera_sim") and not node_key_matches(
        "/*/camera_sim", "/camera_sim"
    )
    assert node_key_matches("/arm1/camera_sim", "/arm1/camera_sim") and not node_key_matches(
        "/arm2/camera_sim", "/arm1/camera_sim"
    )
    assert node_key_matches("/**", "/arm1/model_node")
    nodes = ["camera_sim", "model_node"]
    ok = tmp_path / "ok.yaml"
    ok.write_text(
        "/**/camera_sim:\n  ros__parameters: {rate: 10.0}\nsome_other_node:\n  ros__parameters: {x: 1}\n"
    )
    check_params_file(ok, "/arm1", nodes)  # other programs' nodes are left alone
    bare = tmp_path / "bare.yaml"
    bare.write_text("model_node:\n  ros__parameters: {num_samples: 5}\n")
    check_params_file(bare, "", nodes)  # the root namespace: a bare key applies
    with pytest.raises(ConfigError, match="bare.yaml: model_node: does not match the node /arm1/model_node"):
        check_params_file(bare, "/arm1", nodes)
    for text, problem in (("- a\n- b\n", "not a ROS 2 parameters file"), ("a: [\n", "not valid YAML")):
        bad = tmp_path / "bad.yaml"
        bad.write_text(text)
        with pytest.raises(ConfigError, match=f"bad.yaml: file: .*{problem}"):
            check_params_file(bad, "/arm1", nodes)
    with pytest.raises(ConfigError, match="nope.yaml: file: cannot be read"):
        check_params_file(tmp_path / "nope.yaml", "", nodes)
    # the shipped files apply in any namespace
    for shipped in [CONFIG / "sim_realistic.yaml", *sorted((CONFIG / "sim_realistic").glob("*.yaml"))]:
        check_params_file(
            shipped, "/arm1", ["regulator_sim", "camera_sim", "model_node", "inverse_node", "fit_node"]
        )


def test_a_params_file_is_followed_by_its_overlay_for_the_arm(tmp_path):
    from cctm_sim_driver.bringup import arm_params_files

    base = tmp_path / "sim.yaml"
    base.write_text("camera_sim:\n  ros__parameters: {rate: 30.0}\n")
    (tmp_path / "sim").mkdir()
    overlay = tmp_path / "sim" / "helical_50mm.yaml"
    overlay.write_text("camera_sim:\n  ros__parameters: {truth_length_scatter: [0.01, 0.0, 0.0]}\n")
    assert arm_params_files(base, ARMS / "helical_50mm.yaml") == [base, overlay]
    assert arm_params_files(base, ARMS / "planar_50mm.yaml") == [base]  # no overlay: the file alone
    assert arm_params_files(None, ARMS / "helical_50mm.yaml") == []
    # the shipped one: only the helical arm has per-muscle settings
    shipped = ARMS.parent / "sim_realistic.yaml"
    assert arm_params_files(shipped, ARMS / "helical_50mm.yaml")[1].name == "helical_50mm.yaml"
    assert arm_params_files(shipped, ARMS / "planar_50mm.yaml") == [shipped]


def on_a_terminal(cmd, env):
    """Start ``cmd`` as the session leader of a new pseudo-terminal, as a shell in a terminal
    window runs it; returns (proc, master fd). Closing the master is closing the window: the
    kernel hangs up the session (SIGHUP to bringup) and the terminal is gone for its writes."""
    master, slave = pty.openpty()

    def take_terminal():  # after setsid (start_new_session): make the pty our controlling one
        fcntl.ioctl(0, termios.TIOCSCTTY, 0)

    proc = popen(cmd, env=env, stdin=slave, stdout=slave, stderr=slave, preexec_fn=take_terminal)
    os.close(slave)
    return proc, master


def read_terminal(master: int, lines: list) -> threading.Event:
    """Collect what bringup writes to the terminal into ``lines``; set the returned event to
    stop (and join the thread) before closing ``master``: a read still blocked on it would
    keep the terminal open."""
    done = threading.Event()

    def run():
        buf = b""
        while not done.is_set():
            if not select.select([master], [], [], 0.05)[0]:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:  # EIO: the other side has gone
                break
            if not data:
                break
            buf += data
            *full, buf = buf.split(b"\n")
            lines.extend(d.decode(errors="replace") + "\n" for d in full)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    done.thread = thread
    return done


@pytest.mark.parametrize("how", ["kill -HUP", "terminal closed", "kill -9"])
def test_whatever_ends_bringup_ends_its_children(tmp_path, how):
    """A hang-up (kill -HUP, or the terminal window closed) stops the suite as Ctrl-C does; a
    bringup killed outright (kill -9) cannot, and its children die with it. Either way no
    child is left running, orphaned to pid 1."""
    domain = next_domain_id()
    cmd = [
        executable("cctm_sim_driver", "bringup"),
        "--log-dir",
        str(tmp_path / "logs"),
        "--arm",
        str(ARMS / "planar_50mm.yaml"),
    ]
    if how == "kill -9":  # with a recorder, which is told to stop (SIGTERM), not killed
        cmd += ["--record", str(tmp_path / "bag")]
    lines: list[str] = []
    master = None
    if how == "terminal closed":
        proc, master = on_a_terminal(cmd, ros_env(domain))
        reading = read_terminal(master, lines)
    else:
        proc = popen(cmd, env=ros_env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        read_lines(proc.stdout, lines)
    try:
        wait_for_line(lines, "all nodes up", proc)
        children = children_of(proc.pid)
        # regulator_sim, camera_sim, model_node, inverse_node, fit_node (and the recorder)
        assert len(children) == (6 if how == "kill -9" else 5), children
        if how == "terminal closed":
            reading.set()
            reading.thread.join(5)
            os.close(master)
            master = None
        else:
            os.kill(proc.pid, {"kill -HUP": signal.SIGHUP, "kill -9": signal.SIGKILL}[how])
        code = proc.wait(30)
        assert code == (-signal.SIGKILL if how == "kill -9" else 0), "".join(lines)
        wait_until(
            lambda: not any(alive(pid) for pid in children), 5.0, f"the children {sorted(children)} to end"
        )
        if how == "kill -HUP":
            assert any("stopped (" in line for line in lines), "".join(
                lines
            )  # the clean stop, every child stopped by bringup
        if how == "kill -9":  # the recorder closed its bag
            assert "wrote " in (tmp_path / "logs" / "recorder.log").read_text()
            assert (tmp_path / "bag" / "metadata.yaml").is_file()
    finally:
        if master is not None:
            os.close(master)
        kill_if_running(proc)
        for pid in pids_on_domain(domain):  # what a failing run left
            os.kill(pid, signal.SIGKILL)
    assert pids_on_domain(domain) == set()


def test_ctrl_c_during_start_up_leaves_no_traceback_in_the_logs(tmp_path):
    """Ctrl-C while the children are still starting (importing numpy, scipy and rclpy takes a
    few seconds): they stop quietly, with no KeyboardInterrupt traceback in their logs."""
    proc, domain = bringup(tmp_path, "--arm", str(ARMS / "helical_50mm.yaml"))
    lines: list[str] = []
    reader = read_lines(proc.stdout, lines)
    try:
        wait_for_line(lines, "started", proc)
        # every child running its own program (past fork and exec), none up yet: importing
        # numpy, scipy and rclpy takes seconds, the more on a loaded machine
        wait_until(
            lambda: running_programs(proc.pid) == NODE_NAMES | {"fit_node"}, 30, "the children to exec"
        )
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(60)
    finally:
        kill_if_running(proc)
    reader.join(5)
    out = "".join(lines)
    assert "all nodes up" not in out, out  # interrupted during the start-up, as meant
    assert code == 0, out
    logs = {p.name: p.read_text(errors="replace") for p in (tmp_path / "logs").glob("*.log")}
    assert len(logs) == 5, logs.keys()
    for name, text in logs.items():
        assert "Traceback" not in text and "KeyboardInterrupt" not in text, f"{name}:\n{text}"
    assert processes_on_domain(domain) == []


def get_parameters(probe: Probe, node: str, names: list[str]) -> dict:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    req = GetParameters.Request(names=names)
    values = probe.call(GetParameters, f"{node}/get_parameters", req, timeout=20.0).values
    return {n: parameter_value_to_python(v) for n, v in zip(names, values)}


def test_sim_realistic_applies_under_a_namespace(tmp_path):
    """config/sim_realistic.yaml and its overlay reach the nodes of a namespaced arm
    (/arm1/camera_sim...), not only those in the root namespace."""
    proc, domain = bringup(
        tmp_path,
        "--arm",
        str(ARMS / "helical_50mm.yaml"),
        "--namespace",
        "/arm1",
        "--params-file",
        str(CONFIG / "sim_realistic.yaml"),
    )
    lines: list[str] = []
    read_lines(proc.stdout, lines)
    probe = None
    try:
        wait_for_line(lines, "all nodes up", proc)
        probe = Probe(domain)
        camera = get_parameters(
            probe,
            "/arm1/camera_sim",
            ["truth_bending_stiffness", "truth_length_scatter", "dropout_probability"],
        )
        assert camera["truth_bending_stiffness"] == pytest.approx(1.4e-4)
        assert list(camera["truth_length_scatter"]) == pytest.approx(
            [0.01, -0.008, 0.005]
        )  # the arm's overlay
        assert camera["dropout_probability"] == pytest.approx(0.1)
        assert get_parameters(probe, "/arm1/model_node", ["sync_tolerance"])[
            "sync_tolerance"
        ] == pytest.approx(0.001)
        assert get_parameters(probe, "/arm1/regulator_sim", ["noise_stddev"])[
            "noise_stddev"
        ] == pytest.approx(300.0)
        assert get_parameters(probe, "/arm1/fit_node", ["use_orientations"])["use_orientations"] is True
    finally:
        if probe is not None:
            probe.close()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    assert processes_on_domain(domain) == [], "".join(lines)


def test_record_writes_the_chosen_topics_of_the_namespace_and_closes_the_bag_on_ctrl_c(tmp_path):
    """bringup --record with --record-topics (relative names, under --namespace): the recorder
    is one more child, up once it has subscribed; on Ctrl-C it closes a clean bag holding
    those topics only, naming the arm."""
    from helpers import flushed

    from cctm_model.bag import BagReader

    bag = tmp_path / "bag"
    proc, domain = bringup(
        tmp_path,
        "--arm",
        str(ARMS / "planar_50mm.yaml"),
        "--namespace",
        "/arm1",
        "--record",
        str(bag),
        "--record-topics",
        "equilibrium/state",
        "camera/tags",
    )
    lines: list[str] = []
    reader = read_lines(proc.stdout, lines)
    wanted = {"/arm1/equilibrium/state", "/arm1/camera/tags"}
    try:
        wait_for_line(lines, "all nodes up", proc)
        assert running_programs(proc.pid) == NODE_NAMES | {"fit_node", "cctm-bag"}
        wait_until(lambda: wanted <= {t for t, _, _ in flushed(bag)}, 60, "both topics on disk")
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(60)
    finally:
        kill_if_running(proc)
    reader.join(5)
    out = "".join(lines)
    assert code == 0 and "recorder=0" in out, out
    assert "wrote " in (tmp_path / "logs" / "recorder.log").read_text()
    with BagReader(bag) as r:
        assert r.report.clean, r.report.problems
        assert set(r.topics) == wanted and all(i.count > 0 for i in r.topics.values()), r.topics
        assert r.custom_data.get("cctm.arm_config", "").endswith("planar_50mm.yaml")
    assert processes_on_domain(domain) == [], out


@pytest.mark.parametrize("namespace", [None, "/arm1"], ids=["root", "namespace"])
def test_a_targets_scenario_drives_the_tip_through_inverse_node(tmp_path, namespace):
    """The nominal truth (no params file): inverse_node's pressures put the model's tip (of
    the measured pressures) on each target; the camera-measured error is printed (a single
    capture fitted from positions under 1 cm tag noise: a few cm on the helical arm). Under a
    namespace too: the targets go out stamped in model_node's <ns>/arm_base, which is
    inverse_node's frame there as well (a target in another frame would be refused)."""
    import re

    import numpy as np

    targets = [[0.3735, 0.0874, 0.0860], [0.3800, -0.0400, 0.0600]]
    scenario = tmp_path / "targets.yaml"
    scenario.write_text("targets:\n" + "".join(f"  - {{hold: 2.5, position: {t}}}\n" for t in targets))
    ns = [] if namespace is None else ["--namespace", namespace]
    proc, domain = bringup(
        tmp_path, "--arm", str(ARMS / "helical_50mm.yaml"), "--scenario", str(scenario), *ns
    )
    out = finish(proc, 120)
    assert proc.returncode == 0, out
    assert "refused" not in out, out
    lines = [line for line in out.splitlines() if line.startswith("tip ")]
    assert len(lines) == 2, out
    for line, target in zip(lines, targets):
        model = re.search(r"tip model \(([-+0-9.,]+)\)", line)
        assert model, line
        np.testing.assert_allclose([float(x) for x in model.group(1).split(",")], target, atol=2.5e-3)
        err = re.search(r"target err +([0-9.]+) mm", line)
        assert err and float(err.group(1)) < 100.0, line
    assert processes_on_domain(domain) == []


# Put first on the PYTHONPATH of a bringup, this makes its inverse_node (the real node, under
# run_node as always) deaf to SIGINT: the signal is blocked in every thread before anything
# runs, so the node neither stops nor arms its own 4-s stack dump. Every other process of the
# run, bringup included, is left as it is.
DEAF_TO_SIGINT = """
import os, signal
_argv = open("/proc/self/cmdline", "rb").read().split(b"\\0")
if len(_argv) > 1 and os.path.basename(_argv[1]) == b"inverse_node":
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
"""


def blocked_signals(pid: int) -> int:
    """The SigBlk mask of the process's main thread (bit n-1 is signal n)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigBlk:"):
            return int(line.split()[1], 16)
    raise AssertionError(f"no SigBlk in /proc/{pid}/status")


def test_a_child_stuck_on_stop_has_its_stacks_logged_and_is_killed(tmp_path):
    """A child that does not stop on Ctrl-C (inverse_node deaf to SIGINT): 10 s after telling
    it, bringup says so, asks for its stacks (SIGUSR1), which land in its log, SIGKILLs it and
    exits with code 1; the others stop cleanly and no process is left on the domain."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(DEAF_TO_SIGINT)
    domain = next_domain_id()
    env = ros_env(domain)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *filter(None, [env.get("PYTHONPATH")])])
    cmd = [
        executable("cctm_sim_driver", "bringup"),
        "--log-dir",
        str(tmp_path / "logs"),
        "--arm",
        str(ARMS / "planar_50mm.yaml"),
    ]
    proc = popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = read_lines(proc.stdout, lines)
    try:
        wait_for_line(lines, "all nodes up", proc)
        by_name = {}
        for child in children_of(proc.pid):
            argv = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
            by_name[Path(argv[1].decode()).name] = child
        assert set(by_name) == NODE_NAMES | {"fit_node"}, by_name
        stuck = by_name.pop("inverse_node")
        assert blocked_signals(stuck) & (1 << (signal.SIGINT - 1))  # the set-up took: it is deaf
        assert not any(blocked_signals(pid) & (1 << (signal.SIGINT - 1)) for pid in by_name.values())
        os.killpg(proc.pid, signal.SIGINT)
        code = proc.wait(60)
    finally:
        kill_if_running(proc)
    reader.join(5)
    out = "".join(lines)
    assert code == 1, out
    assert (
        "inverse_node still running 10 s after being told to stop: its stacks (SIGUSR1) are in its log; "
        "killing it" in out
    ), out
    stopped = next(line for line in lines if "stopped (" in line)
    assert f"inverse_node={-signal.SIGKILL}" in stopped, stopped
    assert all(f"{name}=0" in stopped for name in by_name), stopped  # the others stopped cleanly
    log = (tmp_path / "logs" / "inverse_node.log").read_text(errors="replace")
    # the dump bringup asked for (the node's own 4-s one was never armed: no "Timeout")
    assert "(most recent call first)" in log and "in run_node" in log, log
    assert "Timeout (" not in log, log
    assert not alive(stuck)
    assert processes_on_domain(domain) == [], out
