"""The parameter checks strategies and constraints share (qprender/validation.py)."""

from __future__ import annotations

import numpy as np
import pytest

import qprender as qr
from qprender.validation import Broadcasts, broadcast, positive_parameter


@pytest.mark.parametrize("value", [0.5, [0.5, 2.0], np.array([1e-9])])
def test_positive_parameters_become_1d_arrays(value: object) -> None:
    arr = positive_parameter(value, "stiffness")
    assert arr.ndim == 1 and np.all(arr > 0)


@pytest.mark.parametrize(("value", "words"), [
    ("soft", "must be a number or a list of numbers"),
    ([[1.0, 2.0]], "must be a scalar or a vector"),
    ([], "must be a scalar or a vector"),
    (0.0, "must be finite and > 0"),
    ([1.0, np.nan], "must be finite and > 0"),
    (-np.inf, "must be finite and > 0"),
])
def test_bad_parameters_name_the_field(value: object, words: str) -> None:
    with pytest.raises(qr.ConfigurationError, match=f"stiffness: {words}"):
        positive_parameter(value, "stiffness")


def test_broadcast_expands_one_value_checks_a_vector_and_copies() -> None:
    one = np.array([0.5])
    np.testing.assert_array_equal(broadcast(one, 3, "k"), [0.5, 0.5, 0.5])
    vector = np.array([1.0, 2.0])
    out = broadcast(vector, 2, "k")
    np.testing.assert_array_equal(out, vector)
    assert out is not vector
    with pytest.raises(qr.ConfigurationError, match="k: has 2 entries but the device needs 3"):
        broadcast(vector, 3, "k")


def test_broadcasts_are_made_once_per_size_and_read_only() -> None:
    per_size = Broadcasts(np.array([0.5]), "limit")
    three = per_size(3)
    assert per_size(3) is three and three.tolist() == [0.5, 0.5, 0.5]
    assert per_size(1).tolist() == [0.5]
    with pytest.raises(ValueError, match="read-only"):
        three[0] = 1.0
    with pytest.raises(qr.ConfigurationError, match="limit: has 2 entries"):
        Broadcasts(np.array([0.5, 1.0]), "limit")(3)
