"""mwcv_bringup.launch.domains: machine-wide domain leases, shared by the test plugin
(`next_domain_id`) and every run that picks its own domain (`pick_domain_id`: `mwcv up/replay
--isolated`, the benchmarks)."""
import collections
import fcntl
import os
import subprocess
import sys
import textwrap

import pytest

from mwcv_bringup.launch import domains as D
from mwcv_bringup.launch.orchestrator import pick_domain_id
from mwcv_bringup.testing import next_domain_id


@pytest.fixture
def leases(tmp_path, monkeypatch):
    monkeypatch.setenv("MWCV_DOMAIN_LEASE_DIR", str(tmp_path))
    monkeypatch.setenv("MWCV_TEST_DOMAIN_BASE", "2")
    monkeypatch.setattr(D, "_leases", collections.OrderedDict())
    return tmp_path


def _holder(tmp_path, code: str) -> subprocess.Popen:
    """Another process that leases ids with ``code`` (printing them) and holds them until told."""
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code) + "\nsys.stdin.readline()\n"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env=dict(os.environ, MWCV_DOMAIN_LEASE_DIR=str(tmp_path), MWCV_TEST_DOMAIN_BASE="2"))


def _release(p: subprocess.Popen) -> None:
    p.stdin.write("\n")
    p.stdin.flush()
    p.wait(timeout=30)


def test_domain_ids_are_leased_machine_wide(leases):
    """Two processes (two suites side by side, same base) never get the same domain while they
    hold it; a process keeps its newest LEASES_PER_PROCESS leases and gives the older back."""
    other = _holder(leases, """
        import sys
        from mwcv_bringup.testing import next_domain_id
        print(" ".join(str(next_domain_id()) for _ in range(4)), flush=True)
    """)
    try:
        theirs = {int(x) for x in other.stdout.readline().split()}
        assert len(theirs) == 4
        mine = [next_domain_id() for _ in range(6)]
        assert not theirs & set(mine), (theirs, mine)
        assert all(d in D.DOMAIN_RANGE for d in mine) and len(set(mine)) == 6
        assert list(D._leases) == mine[-D.LEASES_PER_PROCESS:]  # the two oldest were given back
    finally:
        _release(other)
    # the other process ended: its leases ended with it (each of its lock files can be taken)
    for dom in theirs:
        fd = os.open(leases / f"{dom}.lock", os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)


@pytest.mark.parametrize("seed", [None, 0, 1, 17, 100000 - 1])
def test_an_isolated_run_never_lands_in_a_tests_domain(leases, seed):
    """`mwcv up --isolated` beside a test suite: the run's id (from its pid or seed hash) skips the
    ids the suite holds. Before the shared lease the CLI hashed into 1..101 unleased, and a mission
    started beside `make test` published into a test's domain. Here the other process holds EVERY
    id the hash could give but one, so an unleased pick would collide."""
    start = D.DOMAIN_RANGE.start + ((os.getpid() if seed is None else seed) * 7919) % len(D.DOMAIN_RANGE)
    ids = list(D.DOMAIN_RANGE)
    free = ids[(ids.index(start) + 5) % len(ids)]
    held = [d for d in ids if d != free]
    other = _holder(leases, f"""
        import sys
        from mwcv_bringup.launch import domains as D
        D.LEASES_PER_PROCESS = 10 ** 6
        got = [D.lease_domain_id(d) for d in {held!r}]
        print(len(set(got)), flush=True)
    """)
    try:
        assert int(other.stdout.readline()) == len(held)
        assert pick_domain_id(seed) == free
        with pytest.raises(RuntimeError, match="every ROS domain id"):
            pick_domain_id(seed)  # this process holds the last free one itself
    finally:
        _release(other)


def test_a_lease_is_not_inherited_by_the_nodes_a_run_starts(leases):
    """The nodes an orchestrator starts must not keep its lease after it ends (a killed `mwcv up`
    would otherwise leave its id taken while an orphaned node lives)."""
    dom = pick_domain_id(3)
    fd = D._leases[dom]
    assert not os.get_inheritable(fd)
