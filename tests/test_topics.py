"""The shared contract: topic names, namespaces, pressure units and stamps."""

from __future__ import annotations

import pytest

from cctm_model import topics as c


def test_regulator_topics_follow_the_contract_and_parse_back():
    assert c.regulator_topic("m1", c.PRESSURE) == "regulators/m1/pressure"
    assert c.regulator_topics(["a", "b"], c.SETPOINT) == ["regulators/a/setpoint", "regulators/b/setpoint"]
    with pytest.raises(ValueError, match="kind"):
        c.regulator_topic("m1", "pressures")
    assert c.parse_regulator_topic("/regulators/m2/pressure") == ("", "m2", "pressure")
    assert c.parse_regulator_topic("regulators/m2/setpoint") == ("", "m2", "setpoint")
    assert c.parse_regulator_topic("/lab/arm1/regulators/m3/pressure") == ("/lab/arm1", "m3", "pressure")
    for bad in (
        "/arm1regulators/m1/pressure",
        "/regulators/m1/flow",
        "/regulators/pressure",
        "/regulators/m1/pressure/x",
    ):
        assert c.parse_regulator_topic(bad) is None, bad


@pytest.mark.parametrize(
    "ns, want", [(None, ""), ("", ""), ("/", ""), ("arm1", "/arm1"), ("/arm1/", "/arm1"), ("/a/b", "/a/b")]
)
def test_namespaces_normalise(ns, want):
    assert c.normalize_namespace(ns) == want


def test_names_resolve_like_ros():
    assert c.resolve_name("camera/tags", "/arm1") == "/arm1/camera/tags"
    assert c.resolve_name("camera/tags", "/") == "/camera/tags"
    assert c.resolve_name(c.DIAGNOSTICS, "/arm1") == "/diagnostics"  # absolute names stay
    with pytest.raises(ValueError):
        c.resolve_name("", "/")


def test_gauge_and_absolute_are_inverse_and_default_to_the_standard_atmosphere():
    assert c.STANDARD_ATMOSPHERE == 101325.0
    assert c.absolute_from_gauge(200e3) == 301325.0
    assert c.gauge_from_absolute(301325.0) == 200e3
    assert c.gauge_from_absolute(c.absolute_from_gauge(1234.5, 95e3), 95e3) == 1234.5


class _Stamp:
    def __init__(self, sec, nanosec):
        self.sec, self.nanosec = sec, nanosec


@pytest.mark.parametrize("ns", [0, 1, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789, -1])
def test_stamps_round_trip_through_sec_nanosec(ns):
    sec, nanosec = c.ns_to_sec_nanosec(ns)
    assert 0 <= nanosec < 1_000_000_000
    assert c.stamp_to_ns(_Stamp(sec, nanosec)) == ns
    assert c.seconds_to_ns(c.ns_to_seconds(ns)) == ns or abs(ns) > 2**53


@pytest.mark.parametrize(
    "ns, base, camera",
    [
        (None, "arm_base", "camera"),
        ("/", "arm_base", "camera"),
        ("arm1", "arm1/arm_base", "arm1/camera"),
        ("/arm1/", "arm1/arm_base", "arm1/camera"),
        ("/lab/arm2", "lab/arm2/arm_base", "lab/arm2/camera"),
    ],
)
def test_frames_are_per_namespace_without_a_leading_slash(ns, base, camera):
    assert c.arm_base_frame(ns) == base
    assert c.camera_frame(ns) == camera
    assert c.frame_in_namespace("tip", ns) == base.replace("arm_base", "tip")
    assert c.frame_id_problem(base) is None and c.frame_id_problem(camera) is None


@pytest.mark.parametrize(
    "bad, words",
    [
        ("", "non-empty"),
        ("  ", "non-empty"),
        ("/arm_base", "must not start with '/'"),
        ("/arm1/arm_base", "use 'arm1/arm_base'"),
        ("arm base", "white space"),
        ("arm1//arm_base", "empty path component"),
        ("arm1/", "empty path component"),
        (None, "non-empty"),
    ],
)
def test_frame_ids_tf2_would_refuse_are_named(bad, words):
    assert words in c.frame_id_problem(bad)
    if bad is not None:
        with pytest.raises(ValueError, match="frame"):
            c.frame_in_namespace(bad, "/arm1")


def test_diagnostics_names_of_two_arms_never_collide():
    items = ("equilibrium", "m1", "solver")
    names = {
        ns: {c.diagnostic_name(ns, node, i) for node in ("model_node", "inverse_node") for i in items}
        for ns in ("/", "/arm1", "/arm2")
    }
    assert names["/"].isdisjoint(names["/arm1"]) and names["/arm1"].isdisjoint(names["/arm2"])
    assert c.diagnostic_name("/", "model_node", "equilibrium") == "model_node: equilibrium"
    assert c.diagnostic_name("/arm1", "model_node", "equilibrium") == "arm1/model_node: equilibrium"
    assert c.diagnostic_name("/lab/arm2/", "regulator_sim", "m1") == "lab/arm2/regulator_sim: m1"
    assert c.diagnostic_hardware_id("/", "helical_50mm") == "helical_50mm"
    assert c.diagnostic_hardware_id("/arm1", "helical_50mm") == "arm1/helical_50mm"
    assert c.diagnostic_hardware_id("/arm1", "helical_50mm") != c.diagnostic_hardware_id(
        "/arm2", "helical_50mm"
    )
    for bad in ("", "arm1/model_node"):
        with pytest.raises(ValueError, match="node name"):
            c.diagnostic_name("/", bad, "x")
    with pytest.raises(ValueError, match="arm name"):
        c.diagnostic_hardware_id("/arm1", "")
