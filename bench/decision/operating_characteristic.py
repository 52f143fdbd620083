"""The operating characteristic of a procedure: how often it accepts, and after how many
orientations it stops, for simulated units of a given true RMS.

A procedure is a rule (`guarded` or `simple`) applied either once to the plan's full list
(`fixed`) or as the truncated sequential test (`sequential`). Every procedure is judged on
the same simulated errors (common random numbers), so their differences are not noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.decision.rules import RULES, AccuracyLimits, Decision, rule_codes
from bench.decision.sequential import SequentialDesign, sequential_codes


@dataclass(frozen=True)
class Procedure:
    kind: str  # "sequential" or "fixed"
    rule: str

    @property
    def name(self) -> str:
        return f"{self.kind}_{self.rule}"


PROCEDURES = tuple(Procedure(kind, rule) for kind in ("sequential", "fixed") for rule in RULES)


def run_procedure(
    errors: NDArray[np.floating[Any]],
    procedure: Procedure,
    design: SequentialDesign,
    limits: AccuracyLimits,
) -> tuple[NDArray[np.bool_], NDArray[np.integer[Any]]]:
    """(accepted, orientations used) for each row of errors (runs, full)."""
    if procedure.kind == "fixed":
        codes = rule_codes(procedure.rule, errors[:, : design.full_orientations], limits)
        return codes == Decision.PASS, np.full(codes.shape, design.full_orientations)
    decision, _, stopped_at = sequential_codes(errors, replace(design, rule=procedure.rule), limits)
    return decision == Decision.PASS, stopped_at


def proportion(hits: NDArray[np.bool_]) -> dict[str, float]:
    """A Monte Carlo proportion and its binomial standard error."""
    p = float(np.mean(hits))
    return {"value": p, "se": math.sqrt(p * (1.0 - p) / hits.size)}


def average(values: NDArray[Any]) -> dict[str, float]:
    """A Monte Carlo mean and its standard error."""
    values = np.asarray(values, dtype=np.float64)
    return {"value": float(values.mean()), "se": float(values.std(ddof=1) / math.sqrt(values.size))}


def oc_point(
    errors: NDArray[np.floating[Any]], design: SequentialDesign, limits: AccuracyLimits
) -> dict[str, dict[str, dict[str, float]]]:
    """For each procedure: the probability of acceptance and the average orientations."""
    point = {}
    for procedure in PROCEDURES:
        accepted, used = run_procedure(errors, procedure, design, limits)
        point[procedure.name] = {
            "p_accept": proportion(accepted),
            "average_orientations": average(used),
        }
    return point
