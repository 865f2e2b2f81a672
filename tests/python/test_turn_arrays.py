"""Turn labels given as a NumPy unicode array are read from its buffer
(``convert.rs`` ``unicode_array_turns``, issue 16 item 3: one Python string
per sample cost more than calibrating 10^6 samples): the same labels, the
same calibration and the same errors as a list of strings."""

from __future__ import annotations

import numpy as np
import pytest

import magcal


def test_unicode_arrays_give_what_lists_give() -> None:
    sim = magcal.simulate(seed=5)
    labels = [str(t) for t in sim.turns]
    ref = magcal.calibrate(sim.mag, turns=labels, method="mle", bootstrap_runs=0)
    wide = np.array([f" {t} " if t else "" for t in labels], dtype="<U3")  # padded, trimmed
    upper = np.char.upper(np.asarray(sim.turns))
    for turns in (sim.turns, np.asarray(labels, dtype="<U1"), wide, upper):
        assert isinstance(turns, np.ndarray) and turns.dtype.kind == "U"
        cal = magcal.calibrate(sim.mag, turns=turns, method="mle", bootstrap_runs=0)
        np.testing.assert_array_equal(cal.matrix, ref.matrix)
        np.testing.assert_array_equal(cal.offset, ref.offset)
    # A strided view is read in its own order, not the buffer's.
    rev = magcal.calibrate(sim.mag[::-1], turns=sim.turns[::-1], method="mle", bootstrap_runs=0)
    rev_list = magcal.calibrate(sim.mag[::-1], turns=labels[::-1], method="mle", bootstrap_runs=0)
    np.testing.assert_array_equal(rev.matrix, rev_list.matrix)


def test_a_bad_label_in_an_array_names_its_index() -> None:
    sim = magcal.simulate(seed=5)
    bad = np.array(sim.turns, dtype="<U2")
    bad[7] = "q"
    with pytest.raises(ValueError) as from_array:
        magcal.calibrate(sim.mag, turns=bad)
    with pytest.raises(ValueError) as from_list:
        magcal.calibrate(sim.mag, turns=[str(t) for t in bad])
    assert str(from_array.value) == str(from_list.value)
    assert "turns[7] is 'q'" in str(from_array.value)
