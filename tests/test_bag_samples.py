"""The sample bags in bags/: two independent readers, offline evaluation, and live replay into
a running model_node whose output equals the offline model on the same recorded pressures."""

from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from helpers import REPO
from ros_harness import executable, wait_until

from cctm_model import ArmModel
from cctm_model.bag import BagReader
from cctm_model.bag.evaluate import EvaluateOptions, evaluate_bag
from cctm_model.topics import stamp_to_ns

BAGS = sorted((REPO / "bags").glob("*_sweep"))
ATM = 101325.0


def test_there_are_three_small_sample_bags():
    names = {b.name for b in BAGS}
    assert {"planar_50mm_sweep", "spatial_50mm_sweep", "helical_50mm_sweep"} <= names
    total = sum(f.stat().st_size for b in BAGS for f in b.iterdir())
    assert total < 10e6
    assert (REPO / "bags" / "README.md").exists()


@pytest.mark.parametrize("bag", BAGS, ids=lambda b: b.name)
def test_two_independent_readers_agree(bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with BagReader(bag) as reader:
        assert reader.report.clean, reader.report.summary()
        ours = defaultdict(list)
        for m, msg in reader.decoded():
            ours[m.topic].append((m.timestamp, msg))
    theirs = defaultdict(list)
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        for _, channel, message, decoded in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            theirs[channel.topic].append((message.log_time, decoded))
    assert set(ours) == set(theirs)
    for topic in ours:
        assert len(ours[topic]) == len(theirs[topic]), topic
    for topic in [t for t in ours if t.endswith("/pressure")]:
        a = np.array([m.fluid_pressure for _, m in ours[topic]])
        b = np.array([m.fluid_pressure for _, m in theirs[topic]])
        np.testing.assert_array_equal(a, b)
    # capture by capture (a capture holds the tags seen: their number varies with dropout)
    for (_, a), (_, b) in zip(ours["/camera/tags"], theirs["/camera/tags"]):
        assert list(a.tag_ids) == list(b.tag_ids) and tuple(a.arc_positions) == tuple(b.arc_positions)
        assert a.header.frame_id == b.header.frame_id
        np.testing.assert_array_equal(
            [[p.position.x, p.position.y, p.position.z] for p in a.poses],
            [[p.position.x, p.position.y, p.position.z] for p in b.poses],
        )


@pytest.mark.parametrize("bag", BAGS, ids=lambda b: b.name)
def test_offline_evaluation_is_within_the_papers_error(bag, tmp_path):
    ev = evaluate_bag(bag, None, report_dir=tmp_path, options=EvaluateOptions(progress=False))
    arm = ev.arm
    assert len(ev.steps) >= 4 * arm.n_actuators
    err = np.array([s.normalized_tip_error for s in ev.steps])
    assert np.all(np.isfinite(err)) and np.all(err < 0.10)  # the paper: < 10 % of the length
    assert {p.name for p in tmp_path.iterdir()} >= {
        "summary.csv",
        "curvature.png",
        "tip_error.png",
        "backbones.png",
    }


@pytest.mark.parametrize("bag", BAGS, ids=lambda b: b.name)
def test_the_viewer_topics_are_there_throttled_in_the_arm_base_frame(bag):
    """backbone, markers and tip at ~10 Hz (sample_bags' VISUALIZATION_RATE), in arm_base (the
    display frame to pick in Foxglove / RViz), recorded with their latched QoS."""
    import yaml

    viewer = {
        "/equilibrium/backbone": "geometry_msgs/msg/PoseArray",
        "/equilibrium/markers": "visualization_msgs/msg/MarkerArray",
        "/equilibrium/tip": "geometry_msgs/msg/PoseStamped",
    }
    with BagReader(bag) as reader:
        assert {t: reader.topics[t].msgtype for t in viewer if t in reader.topics} == viewer
        msgs = defaultdict(list)
        for m, msg in reader.decoded(list(viewer) + ["/equilibrium/state"]):
            msgs[m.topic].append((m.timestamp, msg))
    state_by_stamp = {stamp_to_ns(st.header.stamp): st for _, st in msgs["/equilibrium/state"]}
    for topic in viewer:
        times = np.array([t for t, _ in msgs[topic]])
        rate = (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)
        assert 7.0 < rate < 11.0, (topic, rate)  # throttled: the state comes at 100 Hz
    # (matched by stamp: the recorder may have joined between a set's backbone and its markers)
    backbone_by_stamp = {stamp_to_ns(bb.header.stamp): bb for _, bb in msgs["/equilibrium/backbone"]}
    markers_by_stamp = {stamp_to_ns(mk.markers[0].header.stamp): mk for _, mk in msgs["/equilibrium/markers"]}
    for _, tip in msgs["/equilibrium/tip"]:
        bb, mk = (
            backbone_by_stamp[stamp_to_ns(tip.header.stamp)],
            markers_by_stamp[stamp_to_ns(tip.header.stamp)],
        )
        assert bb.header.frame_id == tip.header.frame_id == "arm_base"
        assert all(m.header.frame_id == "arm_base" for m in mk.markers)
        st = state_by_stamp.get(stamp_to_ns(tip.header.stamp))
        if st is not None:  # the shape of a set whose state was recorded: its tip
            assert tip.pose == st.tip_pose == bb.poses[-1]
        strip = next(m for m in mk.markers if m.ns == "backbone")
        np.testing.assert_allclose(
            [[p.x, p.y, p.z] for p in strip.points],
            [[p.position.x, p.position.y, p.position.z] for p in bb.poses],
        )
    assert sum(
        1 for _, tip in msgs["/equilibrium/tip"] if stamp_to_ns(tip.header.stamp) in state_by_stamp
    ) > 0.9 * len(msgs["/equilibrium/tip"])
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    for t in meta["topics_with_message_count"]:
        if t["topic_metadata"]["name"] in viewer:
            (qos,) = yaml.safe_load(t["topic_metadata"]["offered_qos_profiles"])
            assert qos["durability"] == 1 and qos["reliability"] == 1, qos  # transient local, reliable


def recorded_pressures(bag: Path, arm: ArmModel) -> dict[str, dict[int, float]]:
    """actuator -> {header stamp [ns]: gauge pressure [Pa]} of the recorded measurements."""
    out = {a: {} for a in arm.actuator_names}
    with BagReader(bag) as reader:
        topics = [f"/regulators/{a}/pressure" for a in arm.actuator_names]
        for m, msg in reader.decoded(topics):
            a = m.topic.split("/")[2]
            out[a][msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = msg.fluid_pressure - ATM
    return out


@pytest.mark.parametrize("sync_tolerance", [0.0, 0.001], ids=["latest", "synced"])
@pytest.mark.parametrize("bag", BAGS, ids=lambda b: b.name)
def test_replay_into_model_node_equals_the_offline_model(ros, bag, sync_tolerance):  # noqa: F811
    from cctm_msgs.msg import EquilibriumState

    procs, probe = ros
    ev = evaluate_bag(bag, None, options=EvaluateOptions(progress=False))
    arm = ev.arm
    recorded = recorded_pressures(bag, arm)
    states = probe.collect(EquilibriumState, "equilibrium/state", qos=1000)
    node = procs.start(
        "cctm_model",
        "model_node",
        {
            "arm_config": str(REPO / "config" / "arms" / f"{arm.name}.yaml"),
            "stale_timeout": 2.0,
            "sync_tolerance": sync_tolerance,
        },
    )
    wait_until(lambda: probe.node.count_publishers("equilibrium/state") >= 1, 30, "model_node")
    topics = [f"/regulators/{a}/pressure" for a in arm.actuator_names]
    play = procs.run(
        [
            executable("cctm_model", "cctm-bag"),
            "play",
            str(bag),
            "--topics",
            *topics,
            "--wait-for-subscribers",
            "10",
        ],
        "play",
    )
    assert play.wait(120) == 0, procs.log_of(play)
    wait_until(lambda: len(states) > 0, 10, "live equilibrium states")
    n_recorded = min(len(v) for v in recorded.values())
    assert len(states) > 0.5 * n_recorded, (len(states), n_recorded)

    lo, hi = arm.pressure_limits
    stamps_by_value = {a: defaultdict(list) for a in arm.actuator_names}
    for a, series in recorded.items():
        for stamp, p in series.items():
            stamps_by_value[a][float(np.clip(p, lo, hi))].append(stamp)
    for st in states:
        p = np.array(st.pressures)
        # each pressure the node used is one the regulators reported, bit for bit
        used_stamps = []
        for a, x in zip(arm.actuator_names, p):
            assert float(x) in stamps_by_value[a], (a, x)
            used_stamps.append(stamps_by_value[a][float(x)])
        # the live twist is the offline model at those recorded pressures
        xi = arm.equilibrium_twist(p)
        live = np.array(
            [
                st.twist.linear.x,
                st.twist.linear.y,
                st.twist.linear.z,
                st.twist.angular.x,
                st.twist.angular.y,
                st.twist.angular.z,
            ]
        )
        np.testing.assert_allclose(live, xi, rtol=0, atol=1e-9)
        stamp = st.header.stamp.sec * 10**9 + st.header.stamp.nanosec
        assert any(stamp in s for s in used_stamps)  # stamped with one of its inputs
        if sync_tolerance > 0:
            # the recorded regulators stamp each tick alike: a synced set is one tick
            assert all(any(abs(t - stamp) <= sync_tolerance * 1e9 for t in s) for s in used_stamps), (
                used_stamps
            )
    # and step by step: the live outputs at each step's pressures (within 2 kPa) agree with the
    # offline evaluation's model prediction for that step (from its median pressures)
    live_p = np.array([s.pressures for s in states])
    live_k = np.array([s.curvature for s in states])
    compared = 0
    for step in ev.steps:
        sel = np.all(np.abs(live_p - step.pressures) < 2000.0, axis=1)
        if sel.sum() >= 5:
            assert np.median(live_k[sel]) == pytest.approx(step.model_curvature, abs=5e-3), step.index
            compared += 1
    assert compared >= 0.8 * len(ev.steps)
    assert procs.stop(node) == 0
