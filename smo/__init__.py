"""Batched sliding-mode observers (FOSMO, SOSMO) with streaming metrics."""
