"""Paper Eq. 1: q = 9 (r/R)^2 is 1 for the regular tet and 9/10 for the BCC tet (Table I)."""
import numpy as np
import pytest

from mesher import _core_testing


def test_regular_tet_has_q_one():
    p = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], dtype=float)
    assert _core_testing.tet_quality(p) == pytest.approx(1.0, abs=1e-12)


def test_bcc_tet_has_q_nine_tenths():
    # Two long edges of length 2 (the cube edges of the two interlaced grids), four of sqrt(3).
    p = np.array([[0, 0, 0], [2, 0, 0], [1, 1, 1], [1, -1, 1]], dtype=float)
    assert _core_testing.tet_quality(p) == pytest.approx(0.9, abs=1e-12)


def test_inverted_tet_has_q_zero():
    p = np.array([[0, 0, 0], [2, 0, 0], [1, -1, 1], [1, 1, 1]], dtype=float)
    assert _core_testing.tet_quality(p) == 0.0
