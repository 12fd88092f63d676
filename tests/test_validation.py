"""The one set of input checks (skillseq.validation): numbers, integers, positive vectors, log tables."""

import numpy as np
import pytest

from skillseq import validation
from skillseq.errors import InvalidInput


@pytest.mark.parametrize("value", [0, -3, 2.5, True, "4", None])
def test_positive_integer_refuses_what_is_not_a_count(value):
    with pytest.raises(InvalidInput, match="^n: expected a positive integer"):
        validation.positive_integer(value, "n")


def test_positive_integer_and_horizon_accept_python_and_numpy_integers():
    assert validation.positive_integer(np.int64(3), "n") == 3 and type(validation.horizon(np.int32(7))) is int


@pytest.mark.parametrize("value, allow_zero", [(0.0, False), (-1e-9, True), (float("nan"), True), (float("inf"), False),
                                               ("x", False)])
def test_positive_number_names_the_bound(value, allow_zero):
    with pytest.raises(InvalidInput, match="^r: expected a (finite number|real number)"):
        validation.positive_number(value, "r", allow_zero)
    assert validation.positive_number(0.0, "r", allow_zero=True) == 0.0


def test_positive_vector_checks_length_and_sign():
    np.testing.assert_array_equal(validation.positive_vector([1, 2.5], "v"), [1.0, 2.5])
    with pytest.raises(InvalidInput, match=r"v: expected shape \(K,\) with K = 3"):
        validation.positive_vector([1.0, 2.0], "v", 3)
    with pytest.raises(InvalidInput, match="v: entries must be > 0, got -1.0 at index 1"):
        validation.positive_vector([1.0, -1.0], "v")


def test_log_table_allows_minus_infinity_but_not_probabilities():
    table = validation.log_table([[0.0, -np.inf]], "t", (1, None), "one row", True)
    assert table[0, 1] == -np.inf
    with pytest.raises(InvalidInput, match="t: 0.5 at index \\(0, 0\\) is not a log-probability"):
        validation.log_table([[0.5, 0.5]], "t", (1, 2), "one row", True)
    with pytest.raises(InvalidInput, match=r"t: expected shape \(2,\) \(two\), got shape \(3,\)"):
        validation.log_table([0.0, 0.0, 0.0], "t", (2,), "two", False)
