"""Shared test configuration; each area keeps its fixtures in its own conftest.py.

The exceptions are what costs seconds to start and is shared by several folders, started
once per test run (once per pytest-xdist worker): the real ROS 1 graph ``real_ros1``
(tests/integration/bridge, tests/e2e/bridge) and the design services ``open_service`` and
``secured_service`` (tests/unit/clients, tests/e2e/web, tests/e2e/client). Tests on a shared
service make sites of their own names (tests/support/names.py).
"""

import pytest

from tests.support.services import open_service, secured_service  # noqa: F401 (fixtures)

# EMBANK_TEST_CPU_REPORT=path sums the CPU seconds by test file (tests/support/cpu_report.py)
pytest_plugins = ["tests.support.cpu_report"]


@pytest.fixture(scope="session")
def real_ros1(tmp_path_factory):
    """roscore + the real rosbridge_server (ROS 1) on free ports, started once for the run."""
    from tests.support.ros1 import RealRos1, unavailable_reason

    reason = unavailable_reason()
    if reason is not None:
        pytest.skip(f"the real rosbridge_server cannot run: {reason}")
    graph = RealRos1(tmp_path_factory.mktemp("ros1")).start()
    yield graph
    graph.stop()
