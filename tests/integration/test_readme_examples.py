"""The README's example tests for the pytest plugin run as written (through pytester)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]


def _block(marker: str) -> str:
    text = (ROOT / "README.md").read_text()
    for block in re.findall(r"```python\n(.*?)```", text, flags=re.S):
        if marker in block:
            return block
    raise AssertionError(f"no README python block with {marker!r}")


def test_readme_fusion_and_planner_examples_pass(pytester, monkeypatch):
    code = _block("FUSION = ")
    monkeypatch.chdir(ROOT)  # the examples use repository-relative paths
    path = pytester.path / "test_readme_example.py"
    path.write_text(code)
    result = pytester.runpytest_subprocess(str(path), "-p", "no:cacheprovider", "-p", "no:xdist",
                                           f"--rootdir={pytester.path}", timeout=300)
    result.assert_outcomes(passed=2)


def test_readme_diagnostics_example_passes(pytester, monkeypatch):
    code = _block("DIAG = ")
    monkeypatch.chdir(ROOT)
    path = pytester.path / "test_readme_diag.py"
    path.write_text(code)
    result = pytester.runpytest_subprocess(str(path), "-p", "no:cacheprovider", "-p", "no:xdist",
                                           f"--rootdir={pytester.path}", timeout=300)
    result.assert_outcomes(passed=1)  # the IMU ERROR and the saturation WARN
