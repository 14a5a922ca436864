"""The calibration's grids and fit (scripts/calibrate_operator.py) on made-up con trials whose
failures follow a known log-linear model, and the log analyses of releases
(scripts/released_blocks.py) and of the ghosts taken (scripts/offered_ghosts.py) on made-up logs,
without simulating."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from script_modules import load_script

from teleop_drake.operators.person import parse_skill
from teleop_drake.study.data.metrics import write_metrics_csv

# Failures per second: exp(intercept + slopes . parameters), as the fit's GLMs model them.
TRUTH = {"pick_failures": (-6.5, {"perception_noise": 100.0, "place_noise": 0.0, "early_close": 1.0}),
         "place_failures": (-6.2, {"perception_noise": -20.0, "place_noise": 80.0, "early_close": 0.5})}


@pytest.fixture(scope="module")
def calibration():
    return load_script("calibrate_operator")


def rate(metric: str, parameters: dict) -> float:
    intercept, slopes = TRUTH[metric]
    return float(np.exp(intercept + sum(slopes[n] * parameters[n] for n in slopes)))


def test_a_later_round_keeps_the_earlier_rounds_points_and_their_names(calibration):
    """Round 2 adds points after round 1's, which keep their specs (the trial names): a run of
    both rounds in round 1's directory runs only round 2's trials."""
    first, both = calibration.grid(1), calibration.grid()
    assert len(first) == 8 and both[:8] == first and len(set(both)) == len(both)
    for spec in both:
        skill = parse_skill(spec)  # every point is a valid spec of the base person
        assert all(getattr(skill, name) >= 0 for name in calibration.PARAMETERS)


def test_the_fit_recovers_the_model_and_refines_within_every_rounds_box(calibration, tmp_path):
    """Trials at every point of both rounds, 100 per point (each slope then within about three
    standard errors of the tolerances below):
    the fitted models are the generating ones, and the chosen point gives the paper's rates on
    them where the box allows it."""
    rng = np.random.default_rng(3)
    rows = []
    for spec in calibration.grid():
        parameters = calibration._parameters(spec)
        for k in range(100):
            counts = {m: int(rng.poisson(rate(m, parameters) * 300.0)) for m in TRUTH}
            rows.append({"skill": spec, "condition": "con", "config": str(1 + k % 2), "error": None,
                         "duration": 300.0, "trial": f"t{len(rows)}", **counts})
    write_metrics_csv(rows, tmp_path / "summary.csv")
    result = calibration.fit(tmp_path)
    for metric, (intercept, slopes) in TRUTH.items():
        fitted = result["models"][metric]
        assert fitted["Intercept"] == pytest.approx(intercept, abs=0.2)
        for name, slope in slopes.items():
            assert fitted[name] == pytest.approx(slope, abs=25.0 if "noise" in name else 0.6)
    chosen = calibration._parameters(result["chosen"])
    for name in calibration.PARAMETERS:
        levels = [v for g in calibration.GRIDS for v in g[name]]
        assert min(levels) <= chosen[name] <= max(levels)
    # The truth reaches 4.22 and 1.22 per 7 minutes inside the box: the refined point does too.
    for metric, target in calibration.PAPER_CON.items():
        assert rate(metric, chosen) * calibration.TRIAL_S == pytest.approx(target, rel=0.15)


def test_a_release_reports_how_the_held_block_hung_and_what_followed(tmp_path):
    """A block held 30 degrees tilted about x, 5 mm off the gripper's centre and 12 mm off its
    support's, let go of 3 mm up and fallen: one row that says so (the poses as a log keeps them,
    quaternions scalar first, made by Drake)."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

    q_tilted = RotationMatrix(RollPitchYaw(np.deg2rad(30), 0.0, 0.0)).ToQuaternion().wxyz()
    support = np.r_[0.5, 0.0, 0.016, 1.0, 0.0, 0.0, 0.0]
    held = np.r_[0.512, 0.0, 0.051, q_tilted]
    X_WG = np.r_[0.507, 0.0, 0.06, 0.0, 1.0, 0.0, 0.0]
    events = {1: [{"code": "release", "block": "blue_1", "meant_for": "blue_0", "gap_below": 0.003}],
              2: [{"code": "erfal", "block": "blue_1", "meant_for": "blue_0"}]}
    path = tmp_path / "trials" / "sim_con_c1_x.arrows"
    path.parent.mkdir()
    blocks = [{"name": f"blue_{k}", "color": "blue", "size": [0.032] * 3} for k in range(2)]
    with TrialLogWriter(path, {"blocks": blocks}) as writer:
        for i in range(3):
            writer.write_row({"t": 0.05 * i, "X_WG": X_WG, "block_poses": np.r_[support, held],
                              "events": encode_events(events.get(i, []), t=0.05 * i)})
    [row] = load_script("released_blocks").releases(path)
    assert row["outcome"] == "erfal" and row["event"] == "release" and row["gap_mm"] == pytest.approx(3.0)
    assert row["tilt_deg"] == pytest.approx(30.0, abs=1e-3)
    assert row["off_gripper_mm"] == pytest.approx(5.0, abs=1e-3)
    assert row["off_support_mm"] == pytest.approx(12.0, abs=1e-3)


def test_an_engagement_on_a_ghost_reports_whether_it_collided_and_how_the_pick_ended(tmp_path):
    """An exp-nofilter log of one block alone on the table, a row every 1.5 s: an engagement on
    the top-down grasp of it (free) and a close, a pick; one on the same hand pose 3 cm lower (the
    fingers in the table) and a close, an air grasp; then a close by hand, the assist off for the
    2 s before it and the ghost still on offer, and the block slips out."""
    from pydrake.math import RollPitchYaw, RotationMatrix

    from teleop_drake.scenario import resolve_scenario_path
    from teleop_drake.study.data.trial_log import TrialLogWriter, encode_events

    block = np.r_[0.5, 0.0, 0.016, 1.0, 0.0, 0.0, 0.0]
    q_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, np.pi / 2)).ToQuaternion().wxyz()
    free, low = np.r_[0.5, 0.0, 0.026, q_down], np.r_[0.5, 0.0, -0.004, q_down]
    engaged = [0, 1, 1, 0, 1, 1, 0, 0, 0]
    closed = [0, 0, 1, 0, 0, 1, 0, 0, 1]
    ghost = [free, free, free, low, low, low, low, low, low]
    events = {2: [{"code": "pickt", "block": "blue_0"}], 5: [{"code": "erair", "block": None}],
              8: [{"code": "erpop", "block": "blue_0"}]}
    path = tmp_path / "trials" / "sim_p00_1_exp-nofilter_c1_x.arrows"
    path.parent.mkdir()
    metadata = {"condition": "exp", "blocks": [{"name": "blue_0", "color": "blue", "size": [0.032] * 3}],
                "scenario_yaml": resolve_scenario_path("study").read_text()}
    with TrialLogWriter(path, metadata) as writer:
        for i in range(9):
            writer.write_row({"t": 1.5 * i, "assist_engaged": bool(engaged[i]),
                              "gripper_closed": bool(closed[i]), "suggestion_kind": "grasp",
                              "suggestion_pose": ghost[i], "block_poses": block,
                              "events": encode_events(events.get(i, []), t=1.5 * i)})
    script = load_script("offered_ghosts")
    rows = script.engagements(path)
    assert [(r["condition"], r["collides"], r["outcome"]) for r in rows] == [
        ("exp-nofilter", False, "pickt"), ("exp-nofilter", True, "erair")]
    picks = script.pick_outcomes(path)
    assert [(r["outcome"], r["close"]) for r in picks] == [
        ("pickt", "assisted"), ("erair", "assisted"), ("erpop", "by hand, ghost on offer")]
    assert script.main([str(tmp_path), "--csv", str(tmp_path / "engagements.csv")]) == 0
    with open(tmp_path / "engagements.csv", newline="") as f:
        written = list(csv.DictReader(f))
    assert [(r["collides"], r["outcome"]) for r in written] == [("False", "pickt"), ("True", "erair")]
