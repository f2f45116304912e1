"""Every arrow points down (issue 19): the import-linter contracts of pyproject.toml hold.

The contracts ([tool.importlinter]): mwcv_msgs_py (foundation) < mwcv_sim | mwcv_planner |
mwcv_localization | mwcv_heading_ctrl < mwcv_bringup; each core imports nothing else of its
package; no rclpy (nor a generated message) in any core; no circle between the modules of any
package. grimp reads every import statement, so function-level imports count too.

The second test checks that the check has teeth: a copy of the sources with one upward,
function-level import added (a core importing its package's node) must break the contracts.
"""
from __future__ import annotations

import contextlib
import io
import os
import shutil
import sys
from pathlib import Path

from importlinter import cli

ROOT = Path(__file__).resolve().parents[2]


def _lint(src: Path) -> tuple[int, str]:
    """``lint-imports`` through its Python API on the packages under ``src`` (no cache)."""
    old_path, old_cwd = list(sys.path), os.getcwd()
    saved = {k: v for k, v in sys.modules.items() if k.split(".")[0].startswith("mwcv_")}
    out = io.StringIO()
    try:
        sys.path.insert(0, str(src))
        for k in saved:  # grimp finds the packages through the import system: this copy's
            del sys.modules[k]
        os.chdir(ROOT)
        with contextlib.redirect_stdout(out):
            code = cli.lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True)
    finally:
        sys.path[:] = old_path
        os.chdir(old_cwd)
        for k in [k for k in sys.modules if k.split(".")[0].startswith("mwcv_")]:
            del sys.modules[k]
        sys.modules.update(saved)
    return code, out.getvalue()


def test_contracts_hold():
    code, text = _lint(ROOT / "src")
    assert code == 0, text


def test_an_upward_function_level_import_breaks_the_contracts(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__", "*.mcap", "*.npz"))
    core = src / "mwcv_localization" / "core" / "frames.py"
    core.write_text(core.read_text() + "\n\ndef _upward():\n    from mwcv_localization.node import main  # noqa\n")
    code, text = _lint(src)
    assert code != 0
    assert "mwcv_localization.core.frames -> mwcv_localization.node" in text, text
