"""The shared contract: topic names, namespaces, pressure units and stamps."""

from __future__ import annotations

import pytest

from cctm_model import contract as c


def test_regulator_topics_follow_the_contract_and_parse_back():
    assert c.regulator_topic("m1", c.PRESSURE) == "regulators/m1/pressure"
    assert c.regulator_topics(["a", "b"], c.SETPOINT) == ["regulators/a/setpoint", "regulators/b/setpoint"]
    with pytest.raises(ValueError, match="kind"):
        c.regulator_topic("m1", "pressures")
    assert c.parse_regulator_topic("/regulators/m2/pressure") == ("", "m2", "pressure")
    assert c.parse_regulator_topic("regulators/m2/setpoint") == ("", "m2", "setpoint")
    assert c.parse_regulator_topic("/lab/arm1/regulators/m3/pressure") == ("/lab/arm1", "m3", "pressure")
    for bad in ("/arm1regulators/m1/pressure", "/regulators/m1/flow", "/regulators/pressure", "/regulators/m1/pressure/x"):
        assert c.parse_regulator_topic(bad) is None, bad


@pytest.mark.parametrize("ns, want", [(None, ""), ("", ""), ("/", ""), ("arm1", "/arm1"), ("/arm1/", "/arm1"), ("/a/b", "/a/b")])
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
