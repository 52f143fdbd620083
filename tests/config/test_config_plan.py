"""Plan files: the shipped plans meet their brief, expansion order, errors naming key and value."""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest
from tomlgen import toml_document

from bench.config.plan import Plan, load_plan
from bench.errors import BadInput
from bench.model import UnitSpec
from bench.orientation import Orientation

PLANS = Path(__file__).resolve().parents[2] / "fixtures" / "plans"
ALL_STEPS = {"power_on", "self_test", "latitude_range", "orientations", "motion", "tilt_alarm"}


def fixture_data(name: str) -> dict[str, Any]:
    return tomllib.loads((PLANS / name).read_text())


def write_plan(directory: Path, data: dict[str, Any]) -> Path:
    path = directory / "plan.toml"
    path.write_text(toml_document(data))
    return path


def total_tilt_deg(orientation: Orientation) -> float:
    """Angle between the case's z axis and the local vertical, from the 3-2-1 DCM.

    The NED down axis seen in the case frame is (-sin(pitch), sin(roll) cos(pitch),
    cos(roll) cos(pitch)); its z component is the cosine of the total tilt.
    """
    pitch, roll = math.radians(orientation.pitch_deg), math.radians(orientation.roll_deg)
    return math.degrees(math.acos(math.cos(roll) * math.cos(pitch)))


# --- the shipped plans -----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["acceptance.toml", "quick.toml", "calibration.toml"])
def test_shipped_plan_loads_with_the_hash_of_its_bytes(name: str) -> None:
    plan = load_plan(PLANS / name)
    assert plan.sha256 == hashlib.sha256((PLANS / name).read_bytes()).hexdigest()
    assert plan.orientation_list()


def test_acceptance_plan_covers_headings_tilts_and_every_step() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    orientations = plan.orientation_list()
    assert len(orientations) >= 12
    level_headings = sorted(o.azimuth_deg for o in plan.level_only())
    assert level_headings == [45.0 * k for k in range(8)]
    tilted = [o for o in orientations if o.tilted]
    assert tilted and max(max(abs(o.pitch_deg), abs(o.roll_deg)) for o in tilted) <= 10
    assert set(plan.steps) == ALL_STEPS and len(plan.steps) == 6
    # Power-on comes first: it is where the time to first north is measured.
    assert plan.steps[0] == "power_on"
    assert (plan.repeats, plan.sample_s) == (1, 50)


def test_acceptance_limits_are_the_specification() -> None:
    limits = load_plan(PLANS / "acceptance.toml").limits
    assert limits.time_to_first_north_s == 180  # ICD A.5: first result within 180 s
    assert (limits.azimuth_rms_deg, limits.azimuth_max_abs_deg, limits.azimuth_mean_deg) == (
        0.1,
        0.3,
        0.05,  # its own limit (issue 13): |mean| <= RMS, so the RMS's limit never binds it
    )
    assert (limits.pitch_max_abs_deg, limits.roll_max_abs_deg) == (0.05, 0.05)
    assert (limits.firmware_arithmetic_deg, limits.rms_confidence) == (0.001, 0.90)


def test_plans_without_limits_get_the_acceptance_specification() -> None:
    acceptance = load_plan(PLANS / "acceptance.toml")
    quick = load_plan(PLANS / "quick.toml")
    assert "limits" not in fixture_data("quick.toml")
    # The same, but for the mean: the default keeps what a plan without limits always meant,
    # the shipped plan tightens it.
    assert quick.limits == acceptance.limits.model_copy(update={"azimuth_mean_deg": 0.1})
    assert quick.unit_spec == acceptance.unit_spec


def test_the_unit_spec_section_is_the_models_unit_spec_a_missing_key_its_nominal_value(
    tmp_path: Path,
) -> None:
    # acceptance.toml states the nominal spec in full; quick.toml states none.
    stated = fixture_data("acceptance.toml")["unit_spec"]
    data = fixture_data("acceptance.toml")
    data["unit_spec"] = {"arw_dpsh": 0.002, "bias_instability_dph": 0.03}
    partial = load_plan(write_plan(tmp_path, data)).unit_spec
    assert type(partial) is UnitSpec
    assert partial == UnitSpec(**{**stated, "arw_dpsh": 0.002, "bias_instability_dph": 0.03})
    assert load_plan(PLANS / "quick.toml").unit_spec == UnitSpec(**stated)


def test_acceptance_checks_alarm_and_latitude_against_the_icd() -> None:
    plan = load_plan(PLANS / "acceptance.toml")
    assert plan.tilt_alarm is not None and plan.latitude_range is not None
    assert max(abs(plan.tilt_alarm.pitch_deg), abs(plan.tilt_alarm.roll_deg)) > 15  # A.5
    assert abs(plan.latitude_range.latitude_deg) > 80  # A.3 SET_LATITUDE -80..80
    assert plan.motion is not None and plan.motion.rate_dps != 0


def test_quick_plan_is_short() -> None:
    plan = load_plan(PLANS / "quick.toml")
    assert plan.steps == ["power_on", "self_test", "orientations"]
    assert len(plan.level_only()) == 4 and len(plan.orientation_list()) == 5
    assert plan.sample_s < 50


def test_calibration_plan_tilts_ten_degrees_in_eight_directions() -> None:
    plan = load_plan(PLANS / "calibration.toml")
    tilted = [o for o in plan.orientation_list() if o.tilted]
    assert len(tilted) >= 8 and len(plan.level_only()) == 4
    for orientation in tilted:
        assert 9.9 <= total_tilt_deg(orientation) <= 10.0 + 1e-9
    directions = sorted(
        round(math.degrees(math.atan2(o.roll_deg, o.pitch_deg)) % 360) for o in tilted
    )
    assert directions == [45 * k for k in range(8)]
    assert plan.steps == ["power_on", "orientations"]


# --- expansion ------------------------------------------------------------------------------


def test_grid_expands_headings_outer_tilts_inner_after_the_explicit_list(tmp_path: Path) -> None:
    headings = [10.0, 200.0, 350.5]
    tilts = [(0.0, 0.0), (5.0, -5.0)]
    explicit = [(1.0, 2.0, 3.0), (4.0, 0.0, 0.0)]
    data = {
        "schema": "northbench.plan/1",
        "name": "grid",
        "steps": ["orientations"],
        "orientations": [{"azimuth_deg": a, "pitch_deg": p, "roll_deg": r} for a, p, r in explicit],
        "grid": {
            "headings_deg": headings,
            "tilts": [{"pitch_deg": p, "roll_deg": r} for p, r in tilts],
        },
    }
    plan = load_plan(write_plan(tmp_path, data))
    expected = explicit + [(h, p, r) for h, (p, r) in itertools.product(headings, tilts)]
    got = [(o.azimuth_deg, o.pitch_deg, o.roll_deg) for o in plan.orientation_list()]
    assert got == expected
    assert len(got) == len(explicit) + len(headings) * len(tilts)
    assert [(o.azimuth_deg, o.pitch_deg, o.roll_deg) for o in plan.level_only()] == [
        o for o in expected if o[1:] == (0.0, 0.0)
    ]


def test_grid_without_tilts_is_level(tmp_path: Path) -> None:
    data = {"schema": "northbench.plan/1", "name": "g", "steps": ["orientations"]}
    data["grid"] = {"headings_deg": [0, 120, 240]}
    plan = load_plan(write_plan(tmp_path, data))
    assert plan.level_only() == plan.orientation_list()
    assert len(plan.orientation_list()) == 3


def test_hash_follows_the_bytes_not_the_meaning(tmp_path: Path) -> None:
    path = tmp_path / "plan.toml"
    text = (PLANS / "quick.toml").read_text()
    path.write_text(text)
    first = load_plan(path)
    assert load_plan(path).sha256 == first.sha256
    path.write_text(text + "# a comment changes the file\n")
    second = load_plan(path)
    assert second.sha256 != first.sha256
    assert second.orientation_list() == first.orientation_list()


def test_default_sample_time_is_the_units_default(tmp_path: Path) -> None:
    data = fixture_data("quick.toml")
    del data["sample_s"], data["settle_s"], data["repeats"]
    plan = load_plan(write_plan(tmp_path, data))
    assert plan.sample_s == 50  # ICD A.5: default sample time 50 s
    assert plan.sample_ms == 50_000
    assert plan.repeats == 1
    assert plan.after_reboot == "wait"  # a plan written before the key keeps working


def test_after_reboot_may_abort_the_automatic_measurement(tmp_path: Path) -> None:
    data = {**fixture_data("quick.toml"), "after_reboot": "abort"}
    assert load_plan(write_plan(tmp_path, data)).after_reboot == "abort"


# --- bad plan files --------------------------------------------------------------------------


def assert_one_line_naming(error: BadInput, path: Path, *parts: str) -> None:
    message = str(error)
    assert "\n" not in message and "\r" not in message
    assert message.startswith(f"{path}: ")
    for part in parts:
        assert part in message, (part, message)


def set_key(data: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, last = dotted.split(".")
    node: Any = data
    for part in parents:
        node = node[int(part)] if isinstance(node, list) else node[part]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("schema", "northbench.station/1"),
        ("sample_s", 0.5),
        ("sample_s", 601),
        ("sample_s", "50"),
        ("repeats", 0),
        ("repeats", 1.5),
        ("settle_s", -1),
        ("after_reboot", "ignore"),
        ("steps.2", "warm_up"),
        ("steps", []),
        ("steps", "power_on"),
        ("orientations.3.pitch_deg", 30.5),
        ("orientations.0.azimuth_deg", 360.0),
        ("orientations.1.azimuth_deg", -45.0),
        ("orientations.2.roll_deg", float("nan")),
        ("orientations.4.yaw_deg", 3.0),
        ("grid.headings_deg.1", 400.0),
        ("grid.tilts.1.roll_deg", -31.0),
        ("grid.tilts.0.heading", 0),
        ("grid.headings_deg", []),
        ("motion.rate_dps", 0.0),
        ("motion.rate_dps", 150.0),
        ("motion.sample_s", 0),
        ("tilt_alarm.pitch_deg", 40.0),
        ("latitude_range.latitude_deg", 80.0),
        ("latitude_range.latitude_deg", -80.0),
        ("latitude_range.latitude_deg", float("inf")),
        ("limits.azimuth_rms_deg", 0.0),
        ("limits.azimuth_rms_deg", -0.1),
        ("limits.rms_confidence", 1.0),
        ("limits.rms_confidence", 0.0),
        ("limits.azimuth_p95_deg", 0.2),
        ("unit_spec.arw_dpsh", -0.001),
        ("decision.rule", "lenient"),
        ("decision.alpha", 0.0),
        ("decision.bad_rms_ratio", 0.4),
        ("decision.invalid_retries", -1),
        ("limits.invalid_results", -1),
        ("unit_spec.residual_drift_dph", 0.01),
        ("priority", "high"),
    ],
)
def test_bad_value_names_file_key_and_value(tmp_path: Path, key: str, value: Any) -> None:
    data = fixture_data("acceptance.toml")
    data["orientations"][4:] = [{"azimuth_deg": 0.0, "pitch_deg": 1.0, "roll_deg": 2.0}]
    set_key(data, key, value)
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, f": {key}: ", f"(value: {value!r})")


@pytest.mark.parametrize(("pitch", "roll"), [(15.0, 0.0), (0.0, -15.0), (10.0, 10.0)])
def test_tilt_alarm_at_or_within_15_degrees_is_refused(
    tmp_path: Path, pitch: float, roll: float
) -> None:
    # ICD A.6: "Exactly 15 degrees of tilt is still valid", so it cannot trigger the alarm.
    data = fixture_data("acceptance.toml")
    data["tilt_alarm"] = {"azimuth_deg": 0.0, "pitch_deg": pitch, "roll_deg": roll}
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, ": tilt_alarm.roll_deg: ", "15")


@pytest.mark.parametrize(("pitch", "roll"), [(15.001, 0.0), (0.0, -16.0)])
def test_tilt_alarm_beyond_15_degrees_is_accepted(
    tmp_path: Path, pitch: float, roll: float
) -> None:
    data = fixture_data("acceptance.toml")
    data["tilt_alarm"] = {"pitch_deg": pitch, "roll_deg": roll}
    plan = load_plan(write_plan(tmp_path, data))
    assert plan.tilt_alarm is not None
    assert (plan.tilt_alarm.pitch_deg, plan.tilt_alarm.roll_deg) == (pitch, roll)


@pytest.mark.parametrize("step", ["motion", "tilt_alarm", "latitude_range"])
def test_step_without_its_section_is_refused(tmp_path: Path, step: str) -> None:
    data = fixture_data("acceptance.toml")
    del data[step]
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, ": steps: ", f"[{step}]", repr(data["steps"]))


def test_orientations_step_needs_orientations(tmp_path: Path) -> None:
    data = fixture_data("quick.toml")
    del data["orientations"]
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, ": steps: ", "[grid]")


def test_a_step_may_appear_once(tmp_path: Path) -> None:
    data = fixture_data("quick.toml")
    data["steps"] = ["power_on", "orientations", "power_on"]
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, ": steps: ", "once", repr(data["steps"]))


@pytest.mark.parametrize("key", ["schema", "name", "steps"])
def test_missing_required_key_is_named(tmp_path: Path, key: str) -> None:
    data = fixture_data("quick.toml")
    del data[key]
    path = write_plan(tmp_path, data)
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, f": {key}: ", "Field required")


def test_missing_file_is_bad_input(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, "cannot read")


def test_malformed_toml_is_bad_input(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text('schema = "northbench.plan/1"\n[grid\n')
    with pytest.raises(BadInput) as caught:
        load_plan(path)
    assert_one_line_naming(caught.value, path, "malformed TOML", "line 2")


def test_plan_validated_without_a_file_has_no_hash() -> None:
    plan = Plan.model_validate(fixture_data("quick.toml"))
    assert plan.sha256 == ""


def test_decision_section_is_optional_and_the_shipped_plan_is_sequential_guarded() -> None:
    quick = load_plan(PLANS / "quick.toml")
    assert "decision" not in fixture_data("quick.toml")
    assert (quick.decision.rule, quick.decision.sequential) == ("guarded", False)
    shipped = load_plan(PLANS / "acceptance.toml").decision
    assert (shipped.rule, shipped.sequential, shipped.block_size) == ("guarded", True, 4)
    assert (shipped.alpha, shipped.beta, shipped.good_rms_ratio, shipped.bad_rms_ratio) == (
        0.01,
        0.05,
        0.5,
        1.0,
    )
    assert shipped.invalid_retries == 1
