"""Inline SVG plots for the HTML report: no JavaScript, no external files.

The plots are built as ElementTree elements, so every label and tooltip is escaped by the XML
serialiser; the result is wrapped in `Markup` only after serialisation, which is what lets the
template insert it without `|safe`. Colours are presentation attributes rather than CSS classes
so a plot copied out of the page still renders the same.
"""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

from markupsafe import Markup

from bench.report import printable

WIDTH, HEIGHT = 640, 320
LEFT, RIGHT, TOP, BOTTOM = 72, 16, 50, 46
POINT_COLOUR = "#1f5fbf"
BAND_COLOUR = "#9aa5b1"
BAR_COLOUR = "#7fa7e0"
EXPECTED_COLOUR = "#c0392b"


@dataclass(frozen=True)
class BandPoint:
    """One measurement: where it is, its error, and the predicted (low, high) band if any."""

    x: float
    y: float
    band: tuple[float, float] | None
    label: str


def nice_ticks(low: float, high: float, count: int = 5) -> list[float]:
    """Round tick positions (1, 2 or 5 times a power of ten) covering [low, high]."""
    if not high > low:
        return [low]
    raw_step = (high - low) / count
    power = 10.0 ** math.floor(math.log10(raw_step))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw_step)
    first = math.ceil(low / step - 1e-9)
    last = math.floor(high / step + 1e-9)
    # Rounded to the step's own decimals, so 0.1 * 3 is labelled 0.3, not 0.30000000000000004.
    decimals = max(0, 1 - math.floor(math.log10(step)))
    return [round(i * step, decimals) for i in range(first, last + 1)]


def _tick_label(value: float) -> str:
    return f"{value:.6g}"


class _Axes:
    """Linear mapping of data coordinates onto the plot area, and the frame around it."""

    def __init__(self, x_range: tuple[float, float], y_range: tuple[float, float]):
        self.x0, self.x1 = x_range
        self.y0, self.y1 = y_range

    def px(self, x: float) -> float:
        return LEFT + (x - self.x0) / (self.x1 - self.x0) * (WIDTH - LEFT - RIGHT)

    def py(self, y: float) -> float:
        return HEIGHT - BOTTOM - (y - self.y0) / (self.y1 - self.y0) * (HEIGHT - TOP - BOTTOM)

    def draw(self, svg: ET.Element, x_label: str, y_label: str, x_ticks: Sequence[float]) -> None:
        frame = _sub(svg, "g", {"class": "axes", "font-size": "12", "fill": "#333"})
        for x in x_ticks:
            _sub(frame, "line", _line(self.px(x), TOP, self.px(x), HEIGHT - BOTTOM, "#e3e6ea"))
            label = _sub(frame, "text", {"x": _f(self.px(x)), "y": _f(HEIGHT - BOTTOM + 15)})
            label.set("text-anchor", "middle")
            label.text = _tick_label(x)
        for y in nice_ticks(self.y0, self.y1):
            colour = "#9aa0a6" if y == 0 else "#e3e6ea"
            _sub(frame, "line", _line(LEFT, self.py(y), WIDTH - RIGHT, self.py(y), colour))
            label = _sub(frame, "text", {"x": _f(LEFT - 6), "y": _f(self.py(y) + 4)})
            label.set("text-anchor", "end")
            label.text = _tick_label(y)
        box = {"x": _f(LEFT), "y": _f(TOP), "fill": "none", "stroke": "#5f6368"}
        box |= {"width": _f(WIDTH - LEFT - RIGHT), "height": _f(HEIGHT - TOP - BOTTOM)}
        _sub(frame, "rect", box)
        x_title = _sub(frame, "text", {"x": _f((LEFT + WIDTH - RIGHT) / 2), "y": _f(HEIGHT - 10)})
        x_title.set("text-anchor", "middle")
        x_title.text = printable(x_label)
        y_middle = (TOP + HEIGHT - BOTTOM) / 2
        y_title = _sub(frame, "text", {"x": "16", "y": _f(y_middle)})
        y_title.set("text-anchor", "middle")
        y_title.set("transform", f"rotate(-90 16 {_f(y_middle)})")
        y_title.text = printable(y_label)


def band_scatter(
    points: Sequence[BandPoint],
    *,
    title: str,
    x_label: str,
    y_label: str,
    x_range: tuple[float, float] | None = None,
    x_ticks: Sequence[float] | None = None,
) -> Markup:
    """Errors as points over grey bars of their predicted mean +- 1 sigma."""
    svg = _svg(title)
    xs = [p.x for p in points]
    if x_range is None:
        x_range = _padded(min(xs, default=0.0), max(xs, default=1.0))
    ys = [p.y for p in points] + [end for p in points if p.band for end in p.band]
    axes = _Axes(x_range, _padded(min([0.0, *ys]), max([0.0, *ys])))
    axes.draw(svg, x_label, y_label, x_ticks or nice_ticks(*x_range))
    bands = _sub(svg, "g", {"class": "bands", "stroke": BAND_COLOUR, "stroke-width": "7"})
    bands.set("stroke-opacity", "0.6")
    for point in points:
        if point.band:
            low, high = point.band
            _sub(
                bands,
                "line",
                _line(axes.px(point.x), axes.py(low), axes.px(point.x), axes.py(high)),
            )
    dots = _sub(svg, "g", {"class": "points", "fill": POINT_COLOUR})
    for point in points:
        circle = _sub(dots, "circle", {"class": "point", "r": "3.5"})
        circle.set("cx", _f(axes.px(point.x)))
        circle.set("cy", _f(axes.py(point.y)))
        _sub(circle, "title").text = printable(point.label)
    if not points:
        _note(svg, "no measurement with an azimuth error to plot")
    _legend(
        svg, [("circle", POINT_COLOUR, "measured error"), ("bar", BAND_COLOUR, "predicted ±1σ")]
    )
    return _markup(svg)


def histogram(
    values: Sequence[float],
    predicted: Sequence[tuple[float, float]] = (),
    *,
    title: str,
    x_label: str,
) -> Markup:
    """Counts of `values` per bin, with the counts the predicted normals (mean, sigma) expect."""
    svg = _svg(title)
    edges = _bin_edges(values, predicted)
    counts = [0] * (len(edges) - 1)
    for value in values:
        # numpy's convention: bins are half-open except the last, which holds its upper edge.
        index = next(i for i in range(len(counts)) if value < edges[i + 1] or i == len(counts) - 1)
        counts[index] += 1
    expected = [
        sum(
            _normal_cdf(high, mean, sigma) - _normal_cdf(low, mean, sigma)
            for mean, sigma in predicted
        )
        for low, high in itertools.pairwise(edges)
    ]
    axes = _Axes((edges[0], edges[-1]), (0.0, max([1.0, *counts, *expected]) * 1.1))
    axes.draw(svg, x_label, "measurements per bin", nice_ticks(edges[0], edges[-1]))
    bars = _sub(svg, "g", {"class": "bars", "fill": BAR_COLOUR, "stroke": "#3d6fb6"})
    for low, high, count in zip(edges, edges[1:], counts, strict=False):
        bar = _sub(bars, "rect", {"class": "bar", "data-lo": repr(low), "data-hi": repr(high)})
        bar.set("data-count", str(count))
        bar.set("x", _f(axes.px(low)))
        bar.set("y", _f(axes.py(count)))
        bar.set("width", _f(axes.px(high) - axes.px(low)))
        bar.set("height", _f(axes.py(0) - axes.py(count)))
        _sub(bar, "title").text = f"{count} in [{low:.4g}, {high:.4g})"
    legend = [("bar", BAR_COLOUR, "measured")]
    if predicted:
        step = []
        for low, high, count in zip(edges, edges[1:], expected, strict=False):
            step += [f"{_f(axes.px(low))},{_f(axes.py(count))}"]
            step += [f"{_f(axes.px(high))},{_f(axes.py(count))}"]
        line = _sub(svg, "polyline", {"class": "expected", "points": " ".join(step)})
        line.set("fill", "none")
        line.set("stroke", EXPECTED_COLOUR)
        line.set("stroke-width", "2")
        legend.append(("line", EXPECTED_COLOUR, "expected from the error budget"))
    if not values:
        _note(svg, "no measurement with an azimuth error")
    _legend(svg, legend)
    return _markup(svg)


PASS_COLOUR = "#2e7d32"


def decision_path(path: Sequence[dict], *, title: str) -> Markup:
    """The sequential test's path: the sum of squared errors after each block against the
    number of orientations, between its pass line (below) and fail line (above)."""
    svg = _svg(title)
    looks = [look for look in path if look.get("orientations")]
    lines = [look for look in looks if look.get("pass_below_deg2") is not None]
    xs = [float(look["orientations"]) for look in looks]
    ys = [float(look["sum_sq_deg2"]) for look in looks]
    ys += [float(look[key]) for look in lines for key in ("pass_below_deg2", "fail_above_deg2")]
    x_range = (0.0, max(xs, default=1.0) + 1.0)
    axes = _Axes(x_range, _padded(min([0.0, *ys]), max([0.0, *ys])))
    axes.draw(svg, "orientations", "sum of squared errors (deg²)", nice_ticks(*x_range))
    for key, colour in (("fail_above_deg2", EXPECTED_COLOUR), ("pass_below_deg2", PASS_COLOUR)):
        for left, right in itertools.pairwise(lines):
            edge = _line(
                axes.px(left["orientations"]),
                axes.py(left[key]),
                axes.px(right["orientations"]),
                axes.py(right[key]),
                colour,
            )
            _sub(svg, "line", {"class": key, **edge}).set("stroke-width", "2")
        for look in lines[:1] if len(lines) == 1 else ():
            mark = {"cx": _f(axes.px(look["orientations"])), "cy": _f(axes.py(look[key]))}
            _sub(svg, "circle", {"class": key, "r": "3", "fill": colour, **mark})
    dots = _sub(svg, "g", {"class": "points", "fill": POINT_COLOUR})
    for look, x, y in zip(looks, xs, ys, strict=False):
        circle = _sub(dots, "circle", {"class": "point", "r": "4"})
        circle.set("cx", _f(axes.px(x)))
        circle.set("cy", _f(axes.py(y)))
        _sub(circle, "title").text = printable(
            f"after {look['orientations']}: {look['decision']} ({look['reason']})"
        )
    if not looks:
        _note(svg, "no look at the sequential test")
    _legend(
        svg,
        [
            ("circle", POINT_COLOUR, "after each block"),
            ("line", EXPECTED_COLOUR, "fail above"),
            ("line", PASS_COLOUR, "pass below"),
        ],
    )
    return _markup(svg)


def _bin_edges(values: Sequence[float], predicted: Sequence[tuple[float, float]]) -> list[float]:
    """sqrt(n) bins (5 to 25) spanning the values and 3 sigma of every prediction."""
    ends = list(values) + [m + k * s for m, s in predicted for k in (-3.0, 3.0)]
    low, high = min(ends, default=-1.0), max(ends, default=1.0)
    if not high > low:
        low, high = low - 1.0, high + 1.0
    bins = min(25, max(5, math.ceil(math.sqrt(len(values)))))
    return [low + (high - low) * i / bins for i in range(bins)] + [high]


def _normal_cdf(x: float, mean: float, sigma: float) -> float:
    if sigma <= 0:
        return 1.0 if x >= mean else 0.0
    return 0.5 * (1.0 + math.erf((x - mean) / (sigma * math.sqrt(2.0))))


def _padded(low: float, high: float) -> tuple[float, float]:
    if not high > low:
        return low - 1.0, high + 1.0
    margin = (high - low) * 0.06
    return low - margin, high + margin


def _svg(title: str) -> ET.Element:
    svg = ET.Element("svg", {"class": "plot", "viewBox": f"0 0 {WIDTH} {HEIGHT}", "role": "img"})
    svg.set("font-family", "sans-serif")
    _sub(svg, "title").text = printable(title)
    heading = _sub(svg, "text", {"x": _f(LEFT), "y": "18", "font-size": "15"})
    heading.set("font-weight", "bold")
    heading.text = printable(title)
    return svg


def _legend(svg: ET.Element, entries: Sequence[tuple[str, str, str]]) -> None:
    """One row under the title, left to right: a swatch, then what it means."""
    group = _sub(svg, "g", {"class": "legend", "font-size": "12"})
    x, y = LEFT + 6.0, 36.0
    for shape, colour, text in entries:
        if shape == "circle":
            _sub(group, "circle", {"cx": _f(x), "cy": _f(y), "r": "3.5", "fill": colour})
        elif shape == "bar":
            swatch = {"x": _f(x - 3), "y": _f(y - 7), "width": "7", "height": "14", "fill": colour}
            _sub(group, "rect", swatch)
        else:
            _sub(group, "line", _line(x - 6, y, x + 6, y, colour)).set("stroke-width", "2")
        _sub(group, "text", {"x": _f(x + 10), "y": _f(y + 4)}).text = text
        x += 24.0 + 7.0 * len(text)


def _note(svg: ET.Element, text: str) -> None:
    note = _sub(svg, "text", {"x": _f(WIDTH / 2), "y": _f(HEIGHT / 2), "fill": "#5f6368"})
    note.set("text-anchor", "middle")
    note.text = text


def _line(x1: float, y1: float, x2: float, y2: float, colour: str | None = None) -> dict[str, str]:
    attrs = {"x1": _f(x1), "y1": _f(y1), "x2": _f(x2), "y2": _f(y2)}
    return attrs | {"stroke": colour} if colour else attrs


def _sub(parent: ET.Element, tag: str, attrs: dict[str, str] | None = None) -> ET.Element:
    return ET.SubElement(parent, tag, attrs or {})


def _f(value: float) -> str:
    return f"{value:.2f}"


def _markup(svg: ET.Element) -> Markup:
    # ElementTree has escaped every text and attribute: this string is markup, not data.
    return Markup(ET.tostring(svg, encoding="unicode"))
