"""Fault injection: the fault file, its validation and the per-message decisions (pure)."""
