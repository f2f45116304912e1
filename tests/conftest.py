"""The project's own tests use the mwcv pytest plugin (mwcv_bringup.testing, loaded by its
entry point) for graphs and domains, and pytester for the plugin's own tests."""
import pytest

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
