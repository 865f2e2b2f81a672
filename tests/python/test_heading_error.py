"""calibrate(turn_tilt=...) and Calibration.heading_error (issue 11, item 6)."""

from __future__ import annotations

import pytest

import magcal


def test_turn_tilt_sets_the_allowance(sim: magcal.Simulation) -> None:
    level = []
    for tilt in [0.0, 0.05, 1.0]:
        cal = magcal.calibrate(sim.mag, turns=sim.turns, method="mle", turn_tilt=tilt)
        h = cal.heading_error
        assert h is not None and h["observable"]
        assert [t["source"] for t in h["turn_tilts"]] == ["allowance"] * 3
        assert all(t["tilt_deg"] == tilt for t in h["turn_tilts"])
        assert h["all_attitudes_deg"] > 0
        level.append(h["level_turn_deg"])
    # 0: the noise alone; 1 deg of tilt: about 2 deg of heading at I = 71 deg
    assert level[0] < 0.05, level
    assert level[0] < level[1] < 0.2, level
    assert 1.5 < level[2] < 3.0, level
    # the default is the hand-held 1 deg
    default = magcal.calibrate(sim.mag, turns=sim.turns, method="mle")
    assert default.heading_error["level_turn_deg"] == level[2]
    # the JSON carries the same breakdown
    assert '"heading_error"' in default.to_json()


def test_a_bad_turn_tilt_is_refused(sim: magcal.Simulation) -> None:
    for bad in [-1.0, float("nan"), 45.0]:
        with pytest.raises(magcal.InvalidArgumentError, match="turn_tilt"):
            magcal.calibrate(sim.mag, turns=sim.turns, method="mle", turn_tilt=bad)


def test_fallbacks_predict_nothing_and_say_so(sim: magcal.Simulation) -> None:
    for method in ["sphere", "diag", "sym"]:
        cal = magcal.calibrate(sim.mag, method=method)
        h = cal.heading_error
        assert h is not None and not h["observable"], method
        assert h["level_turn_deg"] is None and h["all_attitudes_deg"] is None
        assert any("no heading-error prediction" in w for w in cal.warnings), method
