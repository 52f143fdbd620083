"""The acceptance decision: its rules (guarded, simple), their risks, and the truncated
sequential test that lets a unit stop as soon as its verdict is settled (docs/decision.md).

Pure functions of a unit's azimuth errors and the plan's limits: no I/O, no run state. Every
rule works on arrays of shape (..., n), so the Monte Carlo of the operating characteristic
runs the very code a run uses.
"""
