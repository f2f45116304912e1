"""The project's own tests use the mwcv pytest plugin (mwcv_bringup.testing, loaded by its
entry point) for graphs and domains, and pytester for the plugin's own tests."""
import json
import os
import threading
from pathlib import Path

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


# ---------------------------------------------------------------- longest first (issue 18 aim 4)
# Decision: the suite is a few long integration tests (a 60 s mission, 20-30 s controller graphs
# at 1x) and many short ones; in collection order xdist gave a worker a long test near the end
# and the other worker idled while it ran. Tests now start longest first (LPT scheduling),
# from a shipped table of measured durations (tests/durations.json: setup + call + teardown
# seconds per test id, from one whole-suite run), handed to a worker as it frees up (xdist
# loadgroup, below). A module's tests stay together, ordered by the module's longest test (or
# its shared-fixture group's total), longest first inside it. A test the table does not
# know counts as DEFAULT_S (integration) or DEFAULT_UNIT_S: new tests need no table update to
# run, only to be placed well; refresh the table with
#   python -m pytest -n 4 --durations-table tests/durations.json
# (any subset: entries of tests not run are kept).
DURATIONS = Path(__file__).with_name("durations.json")
DEFAULT_S, DEFAULT_UNIT_S = 5.0, 0.5


def pytest_configure(config):
    # xdist's `loadgroup` in the order given (no reordering by group size): each worker takes
    # its next test (or group) as it frees up, up to 3 queued (xdist's `load` sends each worker
    # a block of consecutive tests up front: with the longest first, one worker would get them
    # all), and the tests of a module that share a module-scoped fixture are one group, run by
    # one worker (built once: one at a time, three workers built test_tight_fusion's 20 s
    # fixtures three times). Set here rather than in addopts so that `pytest -p no:xdist`
    # still parses; an explicit --dist other than load is kept.
    if config.pluginmanager.hasplugin("xdist") and getattr(config.option, "dist", "no") == "load":
        config.option.dist = "loadgroup"
        config.option.loadscopereorder = False
    if getattr(config, "workerinput", {}).get("mwcv_loadgroup"):
        config.option.loadgroup = True  # a worker reports its tests' groups (xdist sets it from argv)


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """(controller of an ``-n 2``-or-more run, before the workers start) The fusion's numba kernels
    loaded from their cache, or compiled into it once. ``make test``'s bootstrap warms them after
    an install, but an edit of a kernel's module (or a checkout tested without the bootstrap)
    left every worker to compile the same kernels at once: the five compiled test files at
    ``-n 3`` on a cold cache spent 32.9 + 41.6 + 39.1 CPU s compiling and two of their tests ran
    past the 300 s timeout at load 17 (utest13, docs/testing.md). Here: one compile, in a thread of
    the controller (which only hands out tests), so the workers start at once and the warm cache
    costs no wall time (~0.5-1.1 CPU s to load); a worker that reaches a compiled test before the
    compile ends compiles too, as before. A failure only costs the compile later (the tests
    compile on demand)."""
    config = session.config
    n = getattr(config.option, "numprocesses", None)
    if hasattr(config, "workerinput") or n in (None, 0, 1):
        return

    def warm() -> None:
        try:
            from mwcv_localization.core.factory import warm_kernels

            warm_kernels()
        except Exception as exc:  # noqa: BLE001 - a warm-up, never a reason not to run the tests
            print(f"conftest: the fusion kernels were not warmed ({exc!r}); the compiled tests compile them")

    threading.Thread(target=warm, name="mwcv-warm-kernels", daemon=True).start()


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """(xdist, controller) Tell each worker that the run is loadgroup."""
    node.workerinput["mwcv_loadgroup"] = node.config.getoption("dist") == "loadgroup"


def pytest_addoption(parser):
    parser.addoption("--durations-table", metavar="PATH", default=None,
                     help="write each test's measured seconds (setup + call + teardown) into this "
                          "JSON table (merged with what it holds), the order tests/conftest.py uses")
    parser.addoption("--cpu-table", metavar="PATH", default=None,
                     help="write each test's CPU seconds (its worker's process time plus the processes "
                          "it started and waited for: graph nodes, CLI runs) into this JSON table")


def _known_durations() -> dict[str, float]:
    try:
        return {str(k): float(v) for k, v in json.loads(DURATIONS.read_text()).items()}
    except (OSError, ValueError):
        return {}


def pytest_collection_modifyitems(session, config, items):
    if config.getoption("failedfirst", False) or config.getoption("newfirst", False):
        return  # the cache's --ff / --nf order wins
    table = _known_durations()

    def seconds(item) -> float:
        s = table.get(item.nodeid)
        if s is None:
            s = DEFAULT_S if "/integration/" in f"/{item.nodeid}" else DEFAULT_UNIT_S
        return s

    by_module: dict[str, list] = {}
    for item in items:  # dicts keep the collection order: the sorts below are stable
        by_module.setdefault(item.nodeid.split("::", 1)[0], []).append(item)
    groups = []
    for module, its in by_module.items():
        unit = {}  # test -> its xdist group (one work unit under --dist loadgroup) or None
        for it in its:
            mark = it.get_closest_marker("xdist_group")
            if mark is not None:  # the module's own group (a shared cache: below)
                unit[it] = str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
            elif _shares_a_fixture(it):  # its module fixtures built once, on one worker
                it.add_marker(pytest.mark.xdist_group(module))
                unit[it] = module
            else:
                unit[it] = None
        totals: dict[str, float] = {}
        for it, name in unit.items():
            if name is not None:
                totals[name] = totals.get(name, 0.0) + seconds(it)
        its.sort(key=lambda it: (unit[it] is None, -totals.get(unit[it], 0.0), unit[it] or "", -seconds(it)))
        weight = max(list(totals.values()) + [seconds(it) for it in its if unit[it] is None])
        groups.append((weight, its))
    groups.sort(key=lambda g: -g[0])
    items[:] = [it for _w, its in groups for it in its]


# A result shared through a process-level cache (functools.cache on a helper: a drive, a fusion
# prefix, a closed-loop run that several tests assert on) is invisible to the fixture check
# below: dispatched one test at a time, every worker that ran one of its tests computed it again
# (tests/unit/localization/test_fusion_drives.py: each case's drive and fused prefix, 9.4 of its
# 22 CPU s in one process, built on two or three workers). Such tests say so with xdist's own
# marker, ``pytestmark = pytest.mark.xdist_group("<module path>")`` (or on the tests that share
# it), and are one group like the users of a module fixture: weighed by their total, first in
# their module, on one worker.


def _shares_a_fixture(item) -> bool:
    """The test uses a fixture of module, package or class scope (session ones are per worker)."""
    info = getattr(item, "_fixtureinfo", None)
    return info is not None and any(d.scope in ("module", "package", "class")
                                    for defs in info.name2fixturedefs.values() for d in defs)


_measured: dict[str, float] = {}


def _cpu_now() -> float:
    import resource
    import time
    from mwcv_bringup.launch.preload import forked_cpu_s  # graph nodes forked by the preload zygote
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime + forked_cpu_s()


_CPU0 = pytest.StashKey[float]()
_cpu_measured: dict[str, float] = {}


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if item.config.getoption("--cpu-table"):
        item.stash[_CPU0] = _cpu_now()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """CPU per test for --cpu-table (issue 18: the suite is CPU-bound on 2 cores, so what to cut
    is read in CPU seconds, not wall): setup + call + teardown of the worker's own process time
    plus its waited-for children's (every node a graph starts is waited for at its shutdown; a
    module fixture counts to the tests that build and tear it down), carried to the controller
    in the teardown report's user_properties."""
    outcome = yield
    if call.when == "teardown" and _CPU0 in item.stash:
        outcome.get_result().user_properties.append(("cpu_s", round(_cpu_now() - item.stash[_CPU0], 3)))


def pytest_runtest_logreport(report):
    _measured[report.nodeid] = _measured.get(report.nodeid, 0.0) + float(report.duration)
    if report.when == "teardown":
        cpu = dict(report.user_properties or ()).get("cpu_s")
        if cpu is not None:
            _cpu_measured[report.nodeid] = cpu


def pytest_sessionfinish(session):
    cpu_path = session.config.getoption("--cpu-table")
    if cpu_path and not hasattr(session.config, "workerinput") and _cpu_measured:
        Path(cpu_path).write_text(json.dumps(dict(sorted(_cpu_measured.items())), indent=0) + "\n")
    path = session.config.getoption("--durations-table")
    if not path or hasattr(session.config, "workerinput") or not _measured:
        return  # written once, by the controller (xdist replays every worker's reports to it)
    p = Path(path)
    try:
        old = json.loads(p.read_text())
    except (OSError, ValueError):
        old = {}
    old.update({k: round(v, 2) for k, v in _measured.items()})
    p.write_text(json.dumps(dict(sorted(old.items())), indent=0) + "\n")
