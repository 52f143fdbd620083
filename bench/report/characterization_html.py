"""characterization.html: one self-contained page with each channel's Allan deviation plot,
the noise read off it, the checks, and the azimuth noise floor it predicts.

Rendered like report.html (`bench.report.html`'s environment: autoescaping, every string of
the document through `printable` first, plots as inline SVG).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from markupsafe import Markup

from bench.characterization import CHANNELS, GYROS
from bench.report import printable_tree
from bench.report.allan_svg import Limit, allan_plot
from bench.report.html import _environment

TEMPLATE = "characterization.html.j2"


def channel_plots(document: Mapping[str, Any], limits: Mapping[str, Any]) -> dict[str, Markup]:
    """A log-log plot per channel, with the plan's limits in it."""
    plots = {}
    for name in CHANNELS:
        if name in GYROS:
            # ARW in deg/sqrt(h) is N / 60 with N the -1/2 line at tau = 1 s in deg/h.
            shown = [
                Limit("ARW", "white", limits["arw_dpsh"] * 60.0)
                if limits.get("arw_dpsh")
                else None,
                Limit("bias instability", "flicker", limits["bias_instability_dph"])
                if limits.get("bias_instability_dph")
                else None,
            ]
            y_label = "Allan deviation [deg/h]"
        else:
            shown = [
                Limit("white noise", "white", limits["accel_white_noise_g"])
                if limits.get("accel_white_noise_g")
                else None,
                Limit("bias instability", "flicker", limits["accel_bias_instability_g"])
                if limits.get("accel_bias_instability_g")
                else None,
            ]
            y_label = "Allan deviation [g]"
        plots[name] = allan_plot(
            document[name],
            title=f"{name}: overlapping Allan deviation, {document[name]['records']} records",
            y_label=y_label,
            limits=[limit for limit in shown if limit is not None],
        )
    return plots


def render_characterization_html(document: Mapping[str, Any], limits: Mapping[str, Any]) -> str:
    safe = printable_tree(dict(document))
    plots = channel_plots(safe, limits)
    template = _environment().get_template(TEMPLATE)
    return template.render(doc=safe, plots=plots, gyros=GYROS, channels=list(CHANNELS))


def write_characterization_html(
    document: Mapping[str, Any], limits: Mapping[str, Any], path: Path
) -> Path:
    path.write_text(render_characterization_html(document, limits), encoding="utf-8")
    return path
