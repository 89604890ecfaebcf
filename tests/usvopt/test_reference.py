"""References: AD derivatives, smoothness, closure and constant speed of the course."""

import numpy as np
import pytest

from usvopt.angles import wrap
from usvopt.reference import BoundaryCourse, FigureEightPath, WavePath

REFS = [WavePath(), FigureEightPath(), BoundaryCourse()]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_derivatives_match_finite_differences(ref):
    t = np.linspace(1.0, 100.0, 37)
    h = 1e-4
    s, sp, sm = ref.sample(t), ref.sample(t + h), ref.sample(t - h)
    d_eta = (sp.eta - sm.eta) / (2 * h)
    d_eta[:, 2] = wrap(sp.eta[:, 2] - sm.eta[:, 2]) / (2 * h)
    np.testing.assert_allclose(s.eta_dot, d_eta, atol=1e-6)
    np.testing.assert_allclose(s.eta_ddot, (sp.eta_dot - sm.eta_dot) / (2 * h), atol=1e-6)


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_heading_is_path_tangent(ref):
    s = ref.sample(np.linspace(0, 90, 50))
    np.testing.assert_allclose(wrap(s.eta[:, 2] - np.arctan2(s.eta_dot[:, 1], s.eta_dot[:, 0])), 0, atol=1e-12)
    assert np.all(np.abs(s.eta[:, 2]) <= np.pi)


def test_boundary_course_closed_c2_and_constant_speed():
    c = BoundaryCourse()
    T = c.lap_time
    s0, s1 = c.sample(0.0), c.sample(T)
    np.testing.assert_allclose(s0.eta[0, :2], s1.eta[0, :2], atol=1e-3)
    np.testing.assert_allclose(s0.eta_dot[0], s1.eta_dot[0], atol=1e-3)
    np.testing.assert_allclose(s0.eta_ddot[0], s1.eta_ddot[0], atol=1e-3)
    s = c.sample(np.linspace(0, T, 2000))
    speed = np.hypot(s.eta_dot[:, 0], s.eta_dot[:, 1])
    np.testing.assert_allclose(speed, c.speed, rtol=2e-3)
    # Second derivative continuous: no jumps between neighbouring samples.
    assert np.max(np.abs(np.diff(s.eta_ddot[:, :2], axis=0))) < 2e-3
    # The course stays inside its a x b bounding box.
    assert np.all(np.abs(s.eta[:, 0]) <= c.a + 1e-9) and np.all(np.abs(s.eta[:, 1]) <= c.b + 1e-9)


def test_time_offset_shifts_path():
    a, b = BoundaryCourse(), BoundaryCourse(time_offset=30.0)
    np.testing.assert_allclose(b.sample(10.0).eta, a.sample(40.0).eta)


@pytest.mark.parametrize("cls, kwargs, msg", [
    (WavePath, {"speed": 0.0}, r"WavePath.speed must be in \(0, inf\); got 0.0"),
    (BoundaryCourse, {"n": 3}, r"BoundaryCourse.n must be an even integer"),
    (FigureEightPath, {"omega": -1.0}, r"FigureEightPath.omega must be in \(0, inf\)"),
])
def test_bad_reference_parameters(cls, kwargs, msg):
    with pytest.raises(ValueError, match=msg):
        cls(**kwargs)


def test_sample_rejects_nan():
    with pytest.raises(ValueError, match="t must be finite"):
        WavePath().sample([0.0, float("nan")])
