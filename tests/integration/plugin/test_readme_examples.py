"""The example tests for the pytest plugin in docs/testing.md (once the README's) run as written
(through pytester)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
ROOT = next(p for p in Path(__file__).resolve().parents if (p / "pyproject.toml").exists())  # wherever the test lives
EXAMPLES = ROOT / "docs" / "testing.md"  # "Writing integration tests: the `mwcv` pytest plugin"


def _block(marker: str) -> str:
    text = EXAMPLES.read_text()
    for block in re.findall(r"```python\n(.*?)```", text, flags=re.S):
        if marker in block:
            return block
    raise AssertionError(f"no python block with {marker!r} in {EXAMPLES.relative_to(ROOT)}")


def test_readme_heading_loop_example_passes(pytester, monkeypatch):
    """The first example (its second test needs a bag maker the page leaves to the reader)."""
    code = _block("PLANT_AND_CTRL = ")
    path = pytester.path / "test_readme_heading.py"
    path.write_text(code)
    result = pytester.runpytest_subprocess(str(path), "-p", "no:cacheprovider", "-p", "no:xdist",
                                           "-k", "test_heading_loop_settles", f"--rootdir={pytester.path}", timeout=120)
    result.assert_outcomes(passed=1, deselected=1)


@pytest.mark.timeout(360)  # longer than the pytester run's own 300 s, so its report comes first
def test_readme_fusion_and_planner_examples_pass(pytester, monkeypatch):
    code = _block("FUSION = ")
    monkeypatch.chdir(ROOT)  # the examples use repository-relative paths
    path = pytester.path / "test_readme_example.py"
    path.write_text(code)
    result = pytester.runpytest_subprocess(str(path), "-p", "no:cacheprovider", "-p", "no:xdist",
                                           f"--rootdir={pytester.path}", timeout=300)
    result.assert_outcomes(passed=2)


@pytest.mark.timeout(360)  # longer than the pytester run's own 300 s, so its report comes first
def test_readme_diagnostics_example_passes(pytester, monkeypatch):
    code = _block("DIAG = ")
    monkeypatch.chdir(ROOT)
    path = pytester.path / "test_readme_diag.py"
    path.write_text(code)
    result = pytester.runpytest_subprocess(str(path), "-p", "no:cacheprovider", "-p", "no:xdist",
                                           f"--rootdir={pytester.path}", timeout=300)
    result.assert_outcomes(passed=1)  # the IMU ERROR and the saturation WARN
