"""The log-log Allan deviation plot of one sensor channel, as inline SVG.

Built like the report's other plots (`bench.report.svg`, whose frame, legend and escaping
helpers it uses): points with their confidence bars, the fitted -1/2 and +1/2 slope lines
and the flat floor, the read-off points, and the plan's limits drawn in the same coordinates
(a white-noise limit as its -1/2 line, a bias instability limit as its 0.664 B floor).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from markupsafe import Markup

from bench.report import svg
from bench.report.svg import BOTTOM, HEIGHT, LEFT, RIGHT, TOP, WIDTH
from bench.sensor_noise import BIAS_INSTABILITY_FACTOR

FIT_COLOUR = "#2e7d32"
LIMIT_COLOUR = "#c0392b"
READ_OFF_COLOUR = "#e67e22"


@dataclass(frozen=True)
class Limit:
    """A limit on the plot: a -1/2 line through `value` at tau = 1 (`kind` "white") or a
    flat line at 0.664 `value` (`kind` "flicker")."""

    label: str
    kind: str
    value: float


class _LogAxes:
    """Decades of tau across, decades of the deviation up."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float]):
        self.x0, self.x1 = (math.log10(v) for v in x_range)
        self.y0, self.y1 = (math.log10(v) for v in y_range)

    def px(self, x: float) -> float:
        return LEFT + (math.log10(x) - self.x0) / (self.x1 - self.x0) * (WIDTH - LEFT - RIGHT)

    def py(self, y: float) -> float:
        span = HEIGHT - TOP - BOTTOM
        return HEIGHT - BOTTOM - (math.log10(y) - self.y0) / (self.y1 - self.y0) * span

    def draw(self, root: ET.Element, x_label: str, y_label: str) -> None:
        frame = svg._sub(root, "g", {"class": "axes", "font-size": "12", "fill": "#333"})
        for power in range(math.ceil(self.x0), math.floor(self.x1) + 1):
            x = self.px(10.0**power)
            svg._sub(frame, "line", svg._line(x, TOP, x, HEIGHT - BOTTOM, "#e3e6ea"))
            label = svg._sub(frame, "text", {"x": svg._f(x), "y": svg._f(HEIGHT - BOTTOM + 15)})
            label.set("text-anchor", "middle")
            label.text = f"{10.0**power:g}"
        for power in range(math.ceil(self.y0), math.floor(self.y1) + 1):
            y = self.py(10.0**power)
            svg._sub(frame, "line", svg._line(LEFT, y, WIDTH - RIGHT, y, "#e3e6ea"))
            label = svg._sub(frame, "text", {"x": svg._f(LEFT - 6), "y": svg._f(y + 4)})
            label.set("text-anchor", "end")
            label.text = f"1e{power}"
        box = {"x": svg._f(LEFT), "y": svg._f(TOP), "fill": "none", "stroke": "#5f6368"}
        box |= {"width": svg._f(WIDTH - LEFT - RIGHT), "height": svg._f(HEIGHT - TOP - BOTTOM)}
        svg._sub(frame, "rect", box)
        middle = (LEFT + WIDTH - RIGHT) / 2
        x_title = svg._sub(frame, "text", {"x": svg._f(middle), "y": svg._f(HEIGHT - 10)})
        x_title.set("text-anchor", "middle")
        x_title.text = x_label
        y_middle = (TOP + HEIGHT - BOTTOM) / 2
        y_title = svg._sub(frame, "text", {"x": "16", "y": svg._f(y_middle)})
        y_title.set("text-anchor", "middle")
        y_title.set("transform", f"rotate(-90 16 {svg._f(y_middle)})")
        y_title.text = y_label


def _decades(values: Sequence[float]) -> tuple[float, float]:
    positive = [v for v in values if v > 0 and math.isfinite(v)] or [1.0]
    return 10.0 ** math.floor(math.log10(min(positive))), 10.0 ** math.ceil(
        math.log10(max(positive)) + 1e-9
    )


def _polyline(
    root: ET.Element, axes: _LogAxes, points: Sequence[tuple[float, float]], attrs: dict[str, str]
) -> None:
    shown = [(x, y) for x, y in points if y > 0]
    if len(shown) > 1:
        path = " ".join(f"{svg._f(axes.px(x))},{svg._f(axes.py(y))}" for x, y in shown)
        svg._sub(root, "polyline", {"points": path, "fill": "none", **attrs})


def allan_plot(
    channel: Mapping[str, Any], *, title: str, y_label: str, limits: Sequence[Limit] = ()
) -> Markup:
    """One channel of characterization.json as a log-log plot."""
    taus = [float(t) for t in channel["taus_s"]]
    adev, low, high = channel["adev"], channel["adev_lo"], channel["adev_hi"]
    fit = channel["fit"]
    minimum = channel["minimum"]
    floor = math.sqrt(fit["flicker"])
    lines = [float(v) for v in (*adev, *low, *high)]
    lines += [
        limit.value * (BIAS_INSTABILITY_FACTOR if limit.kind == "flicker" else 1.0)
        for limit in limits
    ]
    x_range = (min(taus) / 1.5, max(taus) * 1.5)
    axes = _LogAxes(x_range, _decades(lines))
    root = svg._svg(title)
    axes.draw(root, "averaging time tau [s]", y_label)
    grid = [x_range[0] * (x_range[1] / x_range[0]) ** (i / 40) for i in range(41)]
    white = [(t, math.sqrt(fit["white"] / t)) for t in grid]
    _polyline(
        root,
        axes,
        white,
        {"class": "slope-minus-half", "stroke": FIT_COLOUR, "stroke-dasharray": "6 4"},
    )
    if fit["walk"] > 0:
        walk = [(t, math.sqrt(fit["walk"] * t)) for t in grid]
        _polyline(
            root,
            axes,
            walk,
            {"class": "slope-plus-half", "stroke": FIT_COLOUR, "stroke-dasharray": "2 4"},
        )
    if floor > 0:
        _polyline(
            root,
            axes,
            [(x_range[0], floor), (x_range[1], floor)],
            {"class": "floor", "stroke": FIT_COLOUR, "stroke-dasharray": "1 3"},
        )
    total = [(t, math.sqrt(fit["white"] / t + fit["flicker"] + fit["walk"] * t)) for t in grid]
    _polyline(root, axes, total, {"class": "fit", "stroke": FIT_COLOUR, "stroke-width": "1.5"})
    for limit in limits:
        if limit.kind == "white":
            points = [(t, limit.value / math.sqrt(t)) for t in grid]
        else:
            level = BIAS_INSTABILITY_FACTOR * limit.value
            points = [(x_range[0], level), (x_range[1], level)]
        _polyline(
            root, axes, points, {"class": "limit", "stroke": LIMIT_COLOUR, "stroke-width": "1.5"}
        )
    bars = svg._sub(root, "g", {"class": "bars", "stroke": svg.BAND_COLOUR, "stroke-width": "3"})
    dots = svg._sub(root, "g", {"class": "points", "fill": svg.POINT_COLOUR})
    for tau, value, lo, hi in zip(taus, adev, low, high, strict=True):
        if value <= 0:
            continue
        x = axes.px(tau)
        svg._sub(bars, "line", svg._line(x, axes.py(max(lo, 1e-300)), x, axes.py(hi)))
        circle = svg._sub(dots, "circle", {"class": "point", "r": "3.5"})
        circle.set("cx", svg._f(x))
        circle.set("cy", svg._f(axes.py(value)))
        svg._sub(circle, "title").text = f"tau {tau:g} s: {value:.4g} ({lo:.4g} .. {hi:.4g})"
    marks = svg._sub(root, "g", {"class": "read-off", "fill": READ_OFF_COLOUR})
    read_offs = [(1.0, math.sqrt(fit["white"]), "-1/2 line at tau = 1 s")]
    read_offs.append((minimum["tau_s"], minimum["adev"], "lowest measured point"))
    for tau, value, text in read_offs:
        if value > 0:
            mark = svg._sub(marks, "rect", {"class": "mark", "width": "9", "height": "9"})
            mark.set("x", svg._f(axes.px(tau) - 4.5))
            mark.set("y", svg._f(axes.py(value) - 4.5))
            svg._sub(mark, "title").text = f"{text}: {value:.4g} at tau {tau:g} s"
    svg._legend(
        root,
        [
            ("circle", svg.POINT_COLOUR, "pooled ADEV ±1σ"),
            ("line", FIT_COLOUR, "fit, slopes, floor"),
            ("bar", READ_OFF_COLOUR, "read-off"),
            ("line", LIMIT_COLOUR, "limit"),
        ],
    )
    return svg._markup(root)
