"""Disturbances and noise: reproducible, bounded, with the intended statistics."""

import numpy as np
import pytest

from usvopt.disturbance import (
    Composite, GaussMarkovBias, Harmonic, JonswapWaves, OceanCurrent, SensorNoise,
    constant_complex, jonswap_spectrum, time_varying,
)

T = np.arange(0, 600, 0.01)


def _forces_body_bound(W):
    """Largest body-frame force any heading could see from W."""
    body = np.abs(W[:, 0:3]).max(axis=0)
    ned = np.hypot(W[:, 3], W[:, 4]).max()
    return body + np.array([ned, ned, np.abs(W[:, 5]).max()])


@pytest.mark.parametrize("model", [
    constant_complex(), time_varying(), JonswapWaves(), GaussMarkovBias(), OceanCurrent(),
    Composite(parts=(JonswapWaves(), GaussMarkovBias(), OceanCurrent())),
], ids=lambda m: type(m).__name__)
def test_bounded_and_reproducible(model):
    W1 = model.realize(T, np.random.default_rng(5))
    W2 = model.realize(T, np.random.default_rng(5))
    W3 = model.realize(T, np.random.default_rng(6))
    np.testing.assert_array_equal(W1, W2)
    assert W1.shape == (len(T), 8) and np.all(np.isfinite(W1))
    assert np.all(_forces_body_bound(W1) <= model.bound() + 1e-12)
    if not isinstance(model, Harmonic):
        assert not np.array_equal(W1, W3)


def test_constant_complex_matches_formula():
    W = constant_complex(0.1).realize(np.array([0.0, 10.0]), np.random.default_rng(0))
    t = 10.0
    expect = 0.1 * np.array([
        1.3 + 2 * np.sin(0.02 * t) + 1.5 * np.sin(0.1 * t),
        -0.9 + 2 * np.sin(0.02 * t - np.pi / 6) + 1.5 * np.sin(0.3 * t),
        -np.sin(0.09 * t + np.pi / 3) - 4 * np.sin(0.01 * t),
    ])
    np.testing.assert_allclose(W[1, :3], expect, atol=1e-14)


def test_jonswap_spectrum_gives_significant_height():
    w = np.linspace(0.1, 60, 200000)
    m0 = np.trapezoid(jonswap_spectrum(w, 0.029, 0.96), w)
    assert 4 * np.sqrt(m0) == pytest.approx(0.029, rel=1e-3)
    # Peak at the modal frequency 2 pi / Tp.
    assert w[np.argmax(jonswap_spectrum(w, 0.029, 0.96))] == pytest.approx(2 * np.pi / 0.96, rel=1e-3)


def test_jonswap_elevation_statistics():
    waves = JonswapWaves(force_gain_xy=1.0, direction=0.0, direction_spread=0.0)
    W = waves.realize(T, np.random.default_rng(1))
    # With beta = 0 the NED x force equals the elevation: 4 std ~ Hs (harmonics truncated to
    # [0.5, 3] omega_0 keep almost all energy).
    assert 4 * W[:, 3].std() == pytest.approx(0.029, rel=0.1)
    np.testing.assert_allclose(W[:, 4], 0, atol=1e-15)


def test_gauss_markov_correlation_time():
    gm = GaussMarkovBias(std=(1.0, 1.0, 1.0), T_b=5.0, mean_max=0.0, mean_max_n=0.0)
    t = np.arange(0, 20000, 0.1)
    b = gm.realize(t, np.random.default_rng(2))[:, 3]
    lag = 50  # 5 s
    rho = np.corrcoef(b[:-lag], b[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1), abs=0.03)
    assert b.std() == pytest.approx(1.0, rel=0.1)


def test_current_speed_within_limits():
    oc = OceanCurrent()
    W = oc.realize(T, np.random.default_rng(3))
    speed = np.hypot(W[:, 6], W[:, 7])
    assert speed.max() <= oc.speed_max + 1e-12
    assert np.all(W[:, :6] == 0)


def test_sensor_noise_std():
    n = SensorNoise().realize(200000, np.random.default_rng(4))
    np.testing.assert_allclose(n.std(axis=0), SensorNoise().std, rtol=0.02)


@pytest.mark.parametrize("ctor, msg", [
    (lambda: JonswapWaves(Hs=-1.0), r"JonswapWaves.Hs must be in \[0, inf\); got -1.0"),
    (lambda: GaussMarkovBias(T_b=0.0), r"GaussMarkovBias.T_b must be in \(0, inf\)"),
    (lambda: OceanCurrent(speed_range=(0.1, 0.0)), r"speed_range must have low <= high"),
    (lambda: Harmonic(terms=((5, 1.0, 1.0, 0.0),)), r"Harmonic.terms\[0\].channel must be an integer in \[0, 2\]"),
    (lambda: SensorNoise(std=(0.1, 0.1)), r"SensorNoise.std must have shape \(6,\)"),
    (lambda: Composite(parts=(1.0,)), r"Composite.parts\[0\] must be a disturbance model"),
])
def test_bad_disturbance_parameters(ctor, msg):
    with pytest.raises(ValueError, match=msg):
        ctor()
