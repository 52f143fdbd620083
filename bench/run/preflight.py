"""Checks of a plan against the table before anything moves.

A target outside the table's travel would only show up as a table fault in the middle of a
run, after the unit has spent minutes powering up: it is bad input, and said so at once.
"""

from __future__ import annotations

from pathlib import Path

from bench.config.plan import Plan
from bench.config.table_map import TableMap
from bench.decision.blocks import balanced_blocks
from bench.errors import BadInput
from bench.run import steps as registry

TILT_AXES = ("pitch", "roll")


def check_plan_fits_table(plan: Plan, plan_path: Path, table_map: TableMap) -> None:
    """BadInput naming the plan, the orientation and the value if a tilt is out of travel.

    Axes the table lacks are not checked: the run skips what needs them and says so.
    A sequential plan's orientations (those the table reaches) must split into its blocks.
    """
    if plan.decision.sequential and "orientations" in plan.steps:
        tilts = all(table_map.has_axis(axis) for axis in TILT_AXES)
        reachable = plan.orientation_list() if tilts else plan.level_only()
        try:
            balanced_blocks(reachable, plan.decision.block_size)
        except ValueError as problem:
            raise BadInput(f"{plan_path}: decision.block_size: {problem}") from None
    for where, target in registry.table_targets(plan, plan.steps):
        for axis in TILT_AXES:
            if not table_map.has_axis(axis):
                continue
            travel = table_map.axes.travel(axis)
            value = getattr(target, f"{axis}_deg")
            if not travel.allows(value):
                raise BadInput(
                    f"{plan_path}: {where}: {axis}_deg outside the table's travel "
                    f"{travel.min_deg:g}..{travel.max_deg:g} (value: {value!r})"
                )
