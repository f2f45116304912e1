"""How every ``mwcv`` verb reports a user's mistake, pure Python (no rclpy).

One definition (issue 19: the ``print(f"error: ...", file=sys.stderr); return 2`` block stood in
every verb of ``mwcv_bringup.cli`` and ``mwcv up``): one line ``error: <message>`` on stderr,
and the exit code returned, so a verb reads ``except SomeError as exc: return fail(exc)``.
Exit codes: 2 for a wrong input (the argparse convention), 1 for a failed operation.
"""
from __future__ import annotations

import sys


def fail(message, code: int = 2) -> int:
    """Print ``error: <message>`` on stderr and return ``code`` (the verb's exit code)."""
    print(f"error: {message}", file=sys.stderr)
    return code
