"""One row of a node's parameter table (name, default, unit, description, range), pure Python.

Cores keep their tables here without importing rclpy (e.g. ``mwcv_localization.core.params``);
:func:`mwcv_msgs_py.node_util.declare_all` turns the same rows into ``declare_parameter`` calls.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Param:
    name: str
    default: Any
    unit: str
    description: str
    lo: float | None = None
    hi: float | None = None
    read_only: bool = False
