"""The suite's own scheduling (tests/conftest.py, issue 18): longest first, module by module,
from the measured table; unknown tests placed by a default; the table written back; xdist
taking the order as given, a module's users of a shared fixture as one group. Run in-process
through pytester on a copy of the conftest."""
from __future__ import annotations

import json
from pathlib import Path

CONFTEST = Path(__file__).resolve().parents[1] / "conftest.py"


def _suite(pytester, table: dict) -> None:
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makepyfile(
        test_a="def test_a1(): pass\ndef test_a2(): pass\ndef test_a3(): pass\n",
        test_b="def test_b1(): pass\ndef test_b2(): pass\n",
        test_c="def test_c1(): pass\n")
    (pytester.path / "durations.json").write_text(json.dumps(table))


def _order(pytester, *args) -> list[str]:
    r = pytester.runpytest_inprocess("--collect-only", "-q", "-p", "no:cacheprovider", *args)
    return [ln for ln in r.outlines if "::" in ln]


def test_longest_first_module_by_module_and_unknown_tests_by_default(pytester):
    # b holds the longest test, then a (3 s), then c (unknown: DEFAULT_UNIT_S 0.5 s, below a's
    # 1 s, above b2's 0.1 s); a3 is unknown too: after a1 (1 s), before nothing shorter
    _suite(pytester, {"test_a.py::test_a1": 1.0, "test_a.py::test_a2": 3.0,
                      "test_b.py::test_b1": 0.1, "test_b.py::test_b2": 5.0})
    assert _order(pytester) == ["test_b.py::test_b2", "test_b.py::test_b1",
                                "test_a.py::test_a2", "test_a.py::test_a1", "test_a.py::test_a3",
                                "test_c.py::test_c1"]


def test_without_a_table_the_collection_order_stands(pytester):
    _suite(pytester, {})
    (pytester.path / "durations.json").unlink()
    assert _order(pytester) == ["test_a.py::test_a1", "test_a.py::test_a2", "test_a.py::test_a3",
                                "test_b.py::test_b1", "test_b.py::test_b2", "test_c.py::test_c1"]


def test_durations_table_merges_what_ran_into_the_table(pytester):
    _suite(pytester, {"test_gone.py::test_old": 7.0, "test_a.py::test_a1": 99.0})
    out = pytester.path / "durations.json"
    r = pytester.runpytest_inprocess("-p", "no:cacheprovider", "test_a.py", "--durations-table", str(out))
    r.assert_outcomes(passed=3)
    table = json.loads(out.read_text())
    assert table["test_gone.py::test_old"] == 7.0  # a test that did not run keeps its entry
    assert set(table) == {"test_gone.py::test_old", "test_a.py::test_a1", "test_a.py::test_a2", "test_a.py::test_a3"}
    assert all(0.0 <= table[f"test_a.py::test_a{i}"] < 5.0 for i in (1, 2, 3))  # measured, not the old 99


def test_xdist_takes_the_order_as_given_with_groups_unless_told(pytester):
    _suite(pytester, {})
    cfg = pytester.parseconfigure("--dist", "load")  # what -n N means
    assert (cfg.getoption("dist"), cfg.getoption("loadscopereorder")) == ("loadgroup", False)
    assert pytester.parseconfigure("--dist", "loadfile").getoption("dist") == "loadfile"


def test_tests_sharing_a_module_fixture_are_one_group_weighed_by_their_total(pytester):
    _suite(pytester, {"test_a.py::test_a1": 1.0, "test_b.py::test_b1": 2.0,
                      "test_d.py::test_d1": 1.5, "test_d.py::test_d2": 1.5, "test_d.py::test_d3": 9.0})
    pytester.makepyfile(test_d="""
import pytest

@pytest.fixture(scope="module")
def built():
    return 1

def test_d1(built): pass
def test_d2(built): pass
def test_d3(): pass
""")
    # d's group (d1 + d2: 3 s) comes first in d, d3 (9 s, no shared fixture) after it; d weighs 9
    assert _order(pytester)[:3] == ["test_d.py::test_d1", "test_d.py::test_d2", "test_d.py::test_d3"]
    r = pytester.runpytest_inprocess("-p", "no:cacheprovider", "test_d.py", "-m", "xdist_group")
    r.assert_outcomes(passed=2, deselected=1)  # the marker is on the fixture's users only


def test_tests_marked_as_one_group_are_one_unit_each_weighed_by_its_total(pytester):
    # a module's own xdist groups (tests sharing a process-level cache, tests/conftest.py): each
    # group's tests together, the heavier group first (e:x: 2 + 2 s, e:y: 2.5 s), the lone test
    # after them although longer than e:y; the module weighs its heaviest group (4 s), before a
    _suite(pytester, {"test_a.py::test_a1": 3.5, "test_e.py::test_e[x]": 2.0, "test_e.py::test_e[y]": 2.5,
                      "test_e.py::test_f[x]": 2.0, "test_e.py::test_g": 3.0})
    pytester.makepyfile(test_e="""
import pytest

def _g(c):
    return pytest.mark.xdist_group(f"e:{c}")

@pytest.mark.parametrize("c", [pytest.param(c, marks=_g(c)) for c in "xy"])
def test_e(c): pass

@pytest.mark.parametrize("c", [pytest.param("x", marks=_g("x"))])
def test_f(c): pass

def test_g(): pass
""")
    assert _order(pytester)[:5] == ["test_e.py::test_e[x]", "test_e.py::test_f[x]", "test_e.py::test_e[y]",
                                    "test_e.py::test_g", "test_a.py::test_a1"]
    r = pytester.runpytest_inprocess("-p", "no:cacheprovider", "test_e.py", "-m", "xdist_group")
    r.assert_outcomes(passed=3, deselected=1)
