import sys
from pathlib import Path

import pytest

# Tests import the helpers module beside them.
sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Keep each phase's report on the item (rep_setup, rep_call, rep_teardown) for fixtures."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"rep_{report.when}", report)


@pytest.fixture
def rng(request):
    """A random generator of the test's own, seeded from its name (with its parameters), so the
    draws do not depend on which tests ran before it or in which file it lives."""
    import zlib

    import numpy as np

    name = request.node.nodeid.split("::", 1)[-1]
    return np.random.default_rng(zlib.crc32(name.encode()))


@pytest.fixture(scope="session")
def arm_for():
    """arm_for(name): the ArmModel of config/arms/<name>.yaml, loaded once per session. ArmModel
    is immutable (its matrices are read-only), so the tests share one instance per file."""
    from helpers import ARMS

    from cctm_model import ArmModel

    arms = {}

    def arm(name):
        if name not in arms:
            arms[name] = ArmModel.from_yaml(ARMS / f"{name}.yaml")
        return arms[name]

    return arm


@pytest.fixture(scope="session")
def helical_arm(arm_for):
    """config/arms/helical_50mm.yaml."""
    return arm_for("helical_50mm")


@pytest.fixture(scope="session")
def spatial_arm(arm_for):
    """config/arms/spatial_50mm.yaml."""
    return arm_for("spatial_50mm")


@pytest.fixture(scope="session")
def two_section_arm(arm_for):
    """config/arms/two_section_spatial.yaml (a multi-section arm)."""
    return arm_for("two_section_spatial")


@pytest.fixture
def ros(request):
    """(processes, probe) on a fresh ROS_DOMAIN_ID; everything is stopped at teardown (see
    ros_harness: Processes starts the nodes under test, Probe is a node in the test process).
    ros_harness is imported here, when a test asks for it: importing it claims a block of
    domain ids for the run."""
    from ros_harness import Probe, Processes, next_domain_id

    domain = next_domain_id()
    procs = Processes(domain, request.node.name)
    probe = Probe(domain)
    try:
        yield procs, probe
    finally:
        probe.close()
        procs.stop_all()
        report = getattr(request.node, "rep_call", None)
        if report is not None and report.failed:
            procs.print_log_tails()  # shown with the failure, where a CI log has no log/ folder
