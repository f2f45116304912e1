"""The project's own tests use the mwcv pytest plugin (mwcv_bringup.testing, loaded by its
entry point) for graphs and domains, and pytester for the plugin's own tests."""
import os

import pytest

# The planner compiles its NLP in a detached background process on a cache miss (mwcv_planner
# core/direct.py). A test must stop every process it starts, and a gcc run per interval count
# would load the suite's 2 cores: the suite (and every node it starts, through the environment)
# solves uncompiled; test_planner_speed.py sets the mode itself to test the compiled path.
os.environ.setdefault("MWCV_PLANNER_COMPILE", "0")

pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def netns_capable() -> None:
    """Skip (with the reason) unless network namespaces can really be made here.

    Decision: the check creates and removes a scratch namespace (``try_create``), since root
    without CAP_SYS_ADMIN (an unprivileged container, a user namespace) passes the cheaper
    checks and then fails inside the test. It runs once per session, when the first test that
    needs it starts, never at collection time: collecting (``pytest --collect-only``, ``-k`` on
    other tests) creates nothing."""
    from mwcv_bringup.launch.placement import netns_unavailable_reason
    reason = netns_unavailable_reason(try_create=True)
    if reason is not None:
        pytest.skip(f"network namespaces unavailable: {reason}")
