import dataclasses

import numpy as np
import pytest

from usvopt.params import SET_A, SET_B, VesselParams


def test_frozen_and_defaults_are_set_b():
    assert VesselParams() == SET_B
    with pytest.raises(dataclasses.FrozenInstanceError):
        SET_B.m = 1.0
    assert SET_A.Y_r == -7.25 and SET_B.Y_r == 0.1079
    assert SET_B.tau_max == (2.0, 1.5, 1.5)


@pytest.mark.parametrize("field, value, message", [
    ("m", -1.0, r"VesselParams.m must be in \(0, inf\); got -1.0"),
    ("Iz", 0.0, r"VesselParams.Iz must be in \(0, inf\); got 0.0"),
    ("X_u", 0.5, r"VesselParams.X_u must be in \(-inf, 0\]; got 0.5"),
    ("N_r", float("nan"), r"VesselParams.N_r must be in"),
    ("tau_max", (2.0, -1.0, 1.0), r"VesselParams.tau_max\[1\] must be in \(0, inf\); got -1.0"),
    ("tau_max", (2.0, 1.0), r"VesselParams.tau_max must have shape \(3,\)"),
    ("Y_vdot", 30.0, r"mass matrix M = M_RB \+ M_A must be positive definite"),
])
def test_bad_parameters_name_field_range_and_value(field, value, message):
    with pytest.raises(ValueError, match=message):
        VesselParams(**{field: value})


def test_keyword_only():
    with pytest.raises(TypeError):
        VesselParams(23.8)  # type: ignore[misc]


def test_scaled():
    p = SET_B.scaled({"X_u": 1.1, "N_r": 0.9})
    assert p.X_u == pytest.approx(1.1 * SET_B.X_u)
    assert p.N_r == pytest.approx(0.9 * SET_B.N_r)
    with pytest.raises(ValueError, match="unknown coefficients"):
        SET_B.scaled({"X_zz": 1.0})
    np.testing.assert_array_equal(SET_B.tau_max_array, [2.0, 1.5, 1.5])
