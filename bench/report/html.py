"""The HTML report: one self-contained page per run, readable offline and printable.

The page has no script, no stylesheet, font or image from elsewhere: the plots are inline SVG
(`bench.report.svg`). The template is rendered with autoescaping on and every string of the
report first goes through `printable`, so a serial like `<script>` is shown, never run.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jinja2
from markupsafe import Markup

from bench.angles import heading_deg
from bench.report import printable_tree
from bench.report.svg import BandPoint, band_scatter, decision_path, histogram
from bench.run.records import MeasurementRecord, UnitRecord, run_from_json

TEMPLATE = "report.html.j2"


def render_html(report: Mapping[str, Any]) -> str:
    """The report (a report.json document, schema northbench.report/1) as an HTML page; it
    is read strictly into its records (bench.run.records), which the template reads."""
    safe = run_from_json(printable_tree(dict(report)))
    plots = {unit.slot: unit_plots(unit) for unit in safe.units}
    return _environment().get_template(TEMPLATE).render(report=safe, plots=plots)


def write_html(report: Mapping[str, Any], path: Path) -> Path:
    path = Path(path)
    path.write_text(render_html(report), encoding="utf-8")
    return path


def unit_plots(unit: UnitRecord) -> dict[str, Markup]:
    """Azimuth error against heading and against tilt, with the predicted band; its histogram."""
    rows = [row for row in map(plot_row, unit.measurements) if row is not None]
    slot = unit.slot
    by_heading = [BandPoint(r["heading"], r["error"], r["band"], r["label"]) for r in rows]
    by_tilt = [BandPoint(r["tilt"], r["error"], r["band"], r["label"]) for r in rows]
    predicted = [(r["mean"], r["sigma"]) for r in rows if r["band"]]
    return {
        "heading": band_scatter(
            by_heading,
            title=f"Slot {slot}: azimuth error against heading",
            x_label="true heading of the case [deg]",
            y_label="azimuth error [deg]",
            x_range=(0.0, 360.0),
            x_ticks=[0, 45, 90, 135, 180, 225, 270, 315, 360],
        ),
        "tilt": band_scatter(
            by_tilt,
            title=f"Slot {slot}: azimuth error against tilt",
            x_label="tilt of the case from level [deg]",
            y_label="azimuth error [deg]",
            x_range=(0.0, max([1.0, *(r["tilt"] for r in rows)]) * 1.08),
        ),
        "histogram": histogram(
            [r["error"] for r in rows],
            predicted,
            title=f"Slot {slot}: azimuth errors",
            x_label="azimuth error [deg]",
        ),
        "decision": decision_path(
            (unit.decision or {}).get("path") or [],
            title=f"Slot {slot}: sequential test after each block",
        ),
    }


def tilt_deg(pitch_deg: float, roll_deg: float) -> float:
    """Angle between the case's z axis and the vertical: cos(tilt) = cos(pitch) cos(roll)."""
    cosine = math.cos(math.radians(pitch_deg)) * math.cos(math.radians(roll_deg))
    return math.degrees(math.acos(max(-1.0, min(1.0, cosine))))


def plot_row(measurement: MeasurementRecord) -> dict[str, Any] | None:
    """The numbers one measurement puts on the plots, or None when it has no azimuth error."""
    error = measurement.error["azimuth_deg"]
    truth = measurement.truth
    heading, pitch, roll = (truth[k] for k in ("azimuth_deg", "pitch_deg", "roll_deg"))
    if error is None or heading is None or pitch is None or roll is None:
        return None
    mean, sigma = measurement.predicted["mean_deg"], measurement.predicted["sigma_deg"]
    band = (mean - sigma, mean + sigma) if mean is not None and sigma is not None else None
    label = (
        f"#{measurement.index} heading {heading:.1f}° pitch {pitch:.1f}° roll {roll:.1f}°:"
        f" error {error:+.4f}°"
    )
    if band:
        label += f", predicted {mean:+.4f} ± {sigma:.4f}°"
    return {
        "heading": heading_deg(heading),
        "tilt": tilt_deg(pitch, roll),
        "error": error,
        "band": band,
        "mean": mean,
        "sigma": sigma,
        "label": label,
    }


def format_value(value: Any, digits: int = 4) -> str:
    """A report value as table text: numbers to `digits` significant digits, null as a dash."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f"{value:.{digits}g}" if math.isfinite(value) else str(value)
    if isinstance(value, dict | list):
        return json.dumps(value, ensure_ascii=False)
    return str(value)


def format_fixed(value: Any, decimals: int = 4) -> str:
    """Angles and rates in columns, with a fixed number of decimals so they line up."""
    if isinstance(value, float | int) and not isinstance(value, bool):
        text = f"{value:.{decimals}f}"
        # -0.0000 reads like a sign that means something; it does not at this resolution.
        return text[1:] if text.startswith("-") and float(text) == 0.0 else text
    return format_value(value)


@functools.cache
def _environment() -> jinja2.Environment:
    env = jinja2.Environment(
        loader=jinja2.PackageLoader("bench", "templates"),
        # On for every template whatever its name: the report is all data from outside.
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["value"] = format_value
    env.filters["fixed"] = format_fixed
    return env
