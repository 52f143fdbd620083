"""The inline plots: well-formed SVG, one mark per value, bins that count what they hold."""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.report.svg import BandPoint, band_scatter, histogram, nice_ticks


@settings(max_examples=200, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(1e-6, 1e3))
def test_nice_ticks_are_round_evenly_spaced_and_inside(low, relative_width):
    """Any range a plot could have: not narrower than a millionth of its own offset."""
    high = low + relative_width * max(1.0, abs(low))
    ticks = nice_ticks(low, high)
    assert 2 <= len(ticks) <= 6
    slack = 1e-9 * max(1.0, abs(low), abs(high))
    assert low - slack <= ticks[0] and ticks[-1] <= high + slack
    steps = np.diff(ticks)
    assert np.allclose(steps, steps[0], rtol=1e-6)
    mantissa = steps[0] / 10 ** math.floor(math.log10(steps[0]))
    # 10 is 1 of the next decade, seen through rounding of the step.
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6


def _parse(markup) -> ET.Element:
    return ET.fromstring(str(markup))


def test_band_scatter_has_one_point_and_one_band_per_value_in_the_right_places():
    rng = np.random.default_rng(3)
    points = [
        BandPoint(float(x), float(y), (float(y) - 0.1, float(y) + 0.1), f"#{i}")
        for i, (x, y) in enumerate(
            zip(rng.uniform(0, 360, 17), rng.normal(0, 0.05, 17), strict=True)
        )
    ]
    points.append(BandPoint(10.0, 0.02, None, "no prediction"))
    svg = _parse(band_scatter(points, title="t", x_label="x", y_label="y", x_range=(0, 360)))
    circles = svg.findall(".//circle[@class='point']")
    assert len(circles) == len(points)
    assert len(svg.findall(".//g[@class='bands']/line")) == len(points) - 1
    # SVG's y axis points down: a larger error is drawn higher up, a larger x further right.
    by_y = sorted(zip((p.y for p in points), (float(c.get("cy")) for c in circles), strict=True))
    assert all(a[1] > b[1] for a, b in itertools.pairwise(by_y))
    by_x = sorted(zip((p.x for p in points), (float(c.get("cx")) for c in circles), strict=True))
    assert all(a[1] < b[1] for a, b in itertools.pairwise(by_x))


def test_plot_text_is_escaped_by_the_serialiser():
    label = '<script>alert(1)</script> & "quotes"'
    markup = str(
        band_scatter([BandPoint(1, 1, None, label)], title=label, x_label="x", y_label="y")
    )
    assert "<script>" not in markup
    svg = _parse(markup)
    assert svg.find(".//circle/title").text == label
    assert svg.find("title").text == label


def test_empty_plots_are_still_valid_svg():
    scatter = _parse(band_scatter([], title="t", x_label="x", y_label="y"))
    assert scatter.findall(".//circle[@class='point']") == []
    bars = _parse(histogram([], title="t", x_label="x")).findall(".//rect[@class='bar']")
    assert bars and all(bar.get("data-count") == "0" for bar in bars)


def test_histogram_bins_count_the_values_they_hold():
    values = [float(v) for v in np.random.default_rng(5).normal(0.01, 0.04, 60)]
    svg = _parse(histogram(values, title="t", x_label="x"))
    bars = svg.findall(".//rect[@class='bar']")
    assert sum(int(bar.get("data-count")) for bar in bars) == len(values)
    for i, bar in enumerate(bars):
        low, high = float(bar.get("data-lo")), float(bar.get("data-hi"))
        last = i == len(bars) - 1
        inside = [v for v in values if low <= v < high or (last and v == high)]
        assert int(bar.get("data-count")) == len(inside)


def test_histogram_expected_counts_hold_the_predicted_probability():
    """Bins span 3 sigma of every prediction: the expected counts add up to 99.73 % of them."""
    predicted = [(0.002, 0.04), (0.0, 0.05), (-0.01, 0.03)]
    svg = _parse(histogram([0.01, -0.02], predicted, title="t", x_label="x"))
    polyline = svg.find(".//polyline[@class='expected']")
    assert polyline is not None
    bars = svg.findall(".//rect[@class='bar']")
    # Pixel heights of the step curve against the bars' pixel scale give the expected counts.
    y_values = [float(pair.split(",")[1]) for pair in polyline.get("points").split()][::2]
    bar_zero = float(bars[0].get("y")) + float(bars[0].get("height"))
    tall = max(bars, key=lambda bar: int(bar.get("data-count")))
    per_count = float(tall.get("height")) / int(tall.get("data-count"))
    expected_total = sum((bar_zero - y) / per_count for y in y_values)
    inside_3_sigma = math.erf(3 / math.sqrt(2))
    assert expected_total >= len(predicted) * inside_3_sigma - 0.01
    assert expected_total <= len(predicted) + 0.01
