"""The GP residual model: CasADi export vs scikit-learn, ARD, save/load, errors, data."""

import hashlib
import json

import casadi as ca
import numpy as np
import pytest

from usvopt import scenarios
from usvopt.gp import (FEATURES, GPResidual, Transitions, _summaries, feature_columns,
                       feature_expr, transitions)
from usvopt.model import VesselModel
from usvopt.params import SET_A
from usvopt.simulate import simulate


def synthetic(n=500, seed=0, noise=0.05):
    """Two outputs of four features; feature 3 is irrelevant to both."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 4)) * [1.0, 2.0, 1.5, 3.0]
    Y = np.column_stack([0.5 * np.sin(2 * X[:, 0]) + 0.1 * X[:, 1], 0.3 * X[:, 2] ** 2])
    return X, Y + noise * rng.standard_normal(Y.shape)


@pytest.fixture(scope="module")
def fitted():
    X, Y = synthetic()
    gp = GPResidual(n_active=40, n_hyper=120, n_restarts_optimizer=0, random_state=3)
    return gp.fit(X, Y, provenance={"source": "synthetic", "seed": 0}), X, Y


def test_casadi_mean_and_variance_equal_predict(fitted):
    gp, X, _ = fitted
    # Inside and well outside the data.
    Z = np.random.default_rng(1).uniform(-4, 4, (300, 4))
    mu, sd = gp.predict(Z, return_std=True)
    z = ca.SX.sym("z", 4)
    f = ca.Function("f", [z], [gp.casadi_mean(z), gp.casadi_variance(z)])
    m_ca, v_ca = (np.asarray(a).T for a in f(Z.T))
    np.testing.assert_allclose(m_ca, mu, rtol=0, atol=1e-8)
    np.testing.assert_allclose(v_ca, sd**2, rtol=0, atol=1e-8)
    # The ready-made Function, and the latent variance = predictive minus the white level.
    g_mean, g_var = (np.asarray(a).T for a in gp.casadi_function(latent=True)(Z.T))
    np.testing.assert_allclose(g_mean, mu, rtol=0, atol=1e-8)
    white = gp.noise_std_**2
    np.testing.assert_allclose(g_var, np.maximum(sd**2 - white, 0.0), rtol=0, atol=1e-8)
    # DM / numpy inputs work too (single point).
    np.testing.assert_allclose(np.asarray(gp.casadi_mean(Z[0])).ravel(), mu[0], atol=1e-8)


def test_mean_is_differentiable_and_matches_finite_differences(fitted):
    gp, _, _ = fitted
    z = ca.SX.sym("z", 4)
    m = gp.casadi_mean(z)
    J = ca.Function("J", [z], [ca.jacobian(m, z)])
    z0 = np.array([0.3, -0.5, 0.7, 1.0])
    eps = 1e-4
    fd = np.column_stack([(gp.predict((z0 + eps * e)[None]) - gp.predict((z0 - eps * e)[None]))[0]
                          / (2 * eps) for e in np.eye(4)])
    np.testing.assert_allclose(np.asarray(J(z0)), fd, atol=1e-6, rtol=1e-5)


def test_ard_fits_a_length_scale_per_feature(fitted):
    gp, _, _ = fitted
    ls = gp.length_scale_
    assert ls.shape == (2, 4)
    # Output 0 depends on x0 (strongly) and x1; output 1 on x2 only; x3 on neither.
    assert ls[0, 3] > 10 * ls[0, 0]
    assert ls[1, 3] > 10 * ls[1, 2] and ls[1, 0] > 10 * ls[1, 2]
    assert not np.allclose(ls[0], ls[0, 0])
    rel = gp.relevant_features(1e-3)
    assert rel[0, 0] and rel[1, 2] and not rel[0, 3] and not rel[1, 3]


def test_pruned_mean_is_close_and_smaller(fitted):
    gp, X, _ = fitted
    z = ca.SX.sym("z", 4)
    exact = ca.Function("e", [z], [gp.casadi_mean(z)])
    pruned = ca.Function("p", [z], [gp.casadi_mean(z, relevance_tol=1e-3)])
    assert pruned.n_instructions() < exact.n_instructions()
    d = np.abs(np.asarray(pruned(X.T)) - np.asarray(exact(X.T)))
    assert d.max() < 1e-2 * np.abs(np.asarray(exact(X.T))).max()


def test_learns_the_function(fitted):
    gp, _, _ = fitted
    Xt, _ = synthetic(n=300, seed=9, noise=0.0)
    truth = np.column_stack([0.5 * np.sin(2 * Xt[:, 0]) + 0.1 * Xt[:, 1], 0.3 * Xt[:, 2] ** 2])
    err = np.sqrt(np.mean((gp.predict(Xt) - truth) ** 2, axis=0))
    assert np.all(err < 0.3 * np.sqrt(np.mean(truth**2, axis=0)))
    assert gp.n_active_.tolist() == [40, 40]
    assert sum(gp.cluster_sizes_[0]) == 500


def test_kmeans_active_set_beats_random_subset_on_noisy_data():
    X, Y = synthetic(n=1500, seed=4, noise=0.4)
    Xt, _ = synthetic(n=400, seed=5, noise=0.0)
    truth = np.column_stack([0.5 * np.sin(2 * Xt[:, 0]) + 0.1 * Xt[:, 1], 0.3 * Xt[:, 2] ** 2])
    errs = {}
    for mode in ("kmeans", "random"):
        gp = GPResidual(n_active=30, n_hyper=100, active_set=mode, n_restarts_optimizer=0).fit(X, Y)
        errs[mode] = np.sqrt(np.mean((gp.predict(Xt) - truth) ** 2))
    assert errs["kmeans"] < 0.7 * errs["random"]


def test_save_load_roundtrip(fitted, tmp_path):
    gp, X, _ = fitted
    npz, js = gp.save(tmp_path / "model.npz")
    assert npz.name == "model.npz" and js.name == "model.json"
    meta = json.loads(js.read_text())
    assert meta["provenance"] == {"source": "synthetic", "seed": 0}
    assert meta["params"]["random_state"] == 3
    with np.load(npz, allow_pickle=False) as a:  # plain arrays only
        assert "alpha_0" in a.files and a["X_active_1"].shape == (40, 4)
    back = GPResidual.load(tmp_path / "model")
    Z = np.random.default_rng(2).normal(size=(50, 4))
    for a, b in zip(gp.predict(Z, return_std=True), back.predict(Z, return_std=True)):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(back.length_scale_, gp.length_scale_)
    assert back.provenance_ == gp.provenance_ and back.get_params() == gp.get_params()
    z = ca.SX.sym("z", 4)
    f1 = ca.Function("a", [z], [gp.casadi_mean(z)])
    f2 = ca.Function("b", [z], [back.casadi_mean(z)])
    np.testing.assert_allclose(np.asarray(f1(Z.T)), np.asarray(f2(Z.T)), atol=1e-12)


def test_load_rejects_tampered_or_missing_files(fitted, tmp_path):
    gp, _, _ = fitted
    npz, js = gp.save(tmp_path / "m")
    with pytest.raises(ValueError, match="no such file"):
        GPResidual.load(tmp_path / "missing")
    with np.load(npz) as a:
        arrays = {k: a[k] for k in a.files}
    arrays["alpha_0"] = arrays["alpha_0"] * 2
    np.savez(npz, **arrays)
    with pytest.raises(ValueError, match="sha256 differs"):
        GPResidual.load(tmp_path / "m")
    meta = json.loads(js.read_text())
    meta["arrays_sha256"] = None  # the hash is mandatory (tests/usvopt/test_gp_load.py)
    js.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="records no valid sha256"):
        GPResidual.load(tmp_path / "m")
    # A hash that matches the tampered arrays: the posterior check still catches them.
    meta["arrays_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="rebuilt here differs"):
        GPResidual.load(tmp_path / "m")


def test_fit_is_deterministic():
    X, Y = synthetic(n=300, seed=7)
    g = np.repeat(np.arange(6), 50)
    a = GPResidual(n_active=20, n_hyper=60, random_state=5).fit(X, Y, groups=g)
    b = GPResidual(n_active=20, n_hyper=60, random_state=5).fit(X, Y, groups=g)
    for ea, eb in zip(a.estimators_, b.estimators_):
        np.testing.assert_array_equal(ea.X_train_, eb.X_train_)
        np.testing.assert_array_equal(ea.alpha_, eb.alpha_)
        assert ea.kernel_ == eb.kernel_


@pytest.mark.parametrize("params, match", [
    ({"n_active": 0}, r"GPResidual.n_active must be an integer in \[1, 2000\]; got 0"),
    ({"n_hyper": 1}, r"GPResidual.n_hyper must be an integer"),
    ({"active_set": "greedy"}, r"GPResidual.active_set must be one of 'kmeans', 'random'"),
    ({"random_state": None}, r"GPResidual.random_state must be an integer"),
    ({"n_restarts_optimizer": -1}, r"GPResidual.n_restarts_optimizer"),
    ({"length_scale_bounds": (1.0, 0.5)}, r"GPResidual.length_scale_bounds must satisfy"),
    ({"noise_level_bounds": "x"}, r"GPResidual.noise_level_bounds must be a pair"),
    ({"feature_names": ("a",)}, r"GPResidual.feature_names must have 4 names"),
])
def test_bad_parameters_name_the_field(params, match):
    X, Y = synthetic(n=50)
    with pytest.raises(ValueError, match=match):
        GPResidual(**params).fit(X, Y)


def test_bad_data_name_the_field(fitted):
    X, Y = synthetic(n=50)
    gp = GPResidual(n_active=5, n_hyper=10)
    with pytest.raises(ValueError, match="GPResidual.fit: X must be a 2-D array"):
        gp.fit(X[:, 0], Y)
    with pytest.raises(ValueError, match="Y has 49 rows but X has 50"):
        gp.fit(X, Y[:-1])
    Xn = X.copy()
    Xn[3, 1] = np.nan
    with pytest.raises(ValueError, match="X contains NaN or inf"):
        gp.fit(Xn, Y)
    with pytest.raises(ValueError, match="Y contains NaN or inf"):
        gp.fit(X, np.where(Y > 0, np.inf, Y))
    with pytest.raises(ValueError, match="groups has 3 entries but X has 50"):
        gp.fit(X, Y, groups=[0, 1, 2])
    with pytest.raises(ValueError, match="provenance must be JSON-able"):
        gp.fit(X, Y, provenance={"x": object()})
    with pytest.raises(ValueError, match="not fitted yet"):
        gp.predict(X)
    trained = fitted[0]
    with pytest.raises(ValueError, match="X has 3 features; the model was fitted with 4"):
        trained.predict(X[:, :3])
    with pytest.raises(ValueError, match="z must have 4 elements"):
        trained.casadi_mean(ca.SX.sym("z", 3))
    with pytest.raises(ValueError, match="relevance_tol must be in"):
        trained.casadi_mean(ca.SX.sym("z", 4), relevance_tol=-1.0)


def test_summaries_estimate_shared_group_errors():
    """One cluster, 40 groups with offsets of std 0.3 and sample noise of std 1: the ANOVA
    estimates recover both, and the mean's noise is about 1/n + 0.09/40."""
    rng = np.random.default_rng(0)
    g = np.repeat(np.arange(40), 100)
    y = rng.normal(0, 0.3, 40)[g] + rng.normal(0, 1.0, g.size)
    X = rng.normal(size=(g.size, 2)) * 1e-3
    _, ym, noise, counts = _summaries(X, y[:, None], np.zeros(g.size, int), g)
    assert counts.tolist() == [4000]
    assert noise[0, 0] == pytest.approx(1 / 4000 + 0.09 / 40, rel=0.4)
    _, _, noise0, _ = _summaries(X, y[:, None], np.zeros(g.size, int), None)
    assert noise0[0, 0] == pytest.approx((1 + 0.09) / 4000, rel=0.15)  # independent samples


def test_feature_helpers():
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    z = ca.Function("z", [x, u], [feature_expr(x, u)])
    np.testing.assert_array_equal(np.asarray(z(np.arange(6), [6, 7, 8])).ravel(), [3, 4, 5, 6, 7, 8])
    assert feature_columns(("v", "tau_r")) == [1, 5] and len(FEATURES) == 6
    with pytest.raises(ValueError, match="unknown feature 'w'"):
        feature_expr(x, u, ("u", "w"))


# ---------------------------------------------------------------------------- data
def _run(plant=None, noise=True):
    import controllers

    kw = {"duration": 8.0, "disturbance": None, "obstacles": None, "uncertainty": None}
    if plant is not None:
        kw["plant"] = plant
    if not noise:
        kw["noise"] = None
    sc = scenarios.make("sports-boundary-v1", **kw)
    model = VesselModel()
    trial = sc.draw(3, 0)
    res = simulate(sc, controllers.make("ctpd", model, sc.dt, period_steps=10), trial=trial)
    return sc, trial, res, model


def test_transitions_of_an_exact_model_have_no_residual():
    sc, trial, res, model = _run(noise=False)
    for est in ("midpoint", "difference"):
        d = transitions(sc, trial, res, model, estimator=est)
        assert isinstance(d, Transitions) and len(d) == 80 and d.h == pytest.approx(0.1)
        # The plant's 10 x RK4(0.01) vs the OCP's RK4(0.1): the discretisation gap only.
        assert np.abs(d.r_true).max() < 1e-4
        np.testing.assert_allclose(d.r_model, d.r_true, atol=1e-12)
        assert np.abs(d.r).max() < (1e-4 if est == "difference" else 5e-3)
        np.testing.assert_allclose(d.z[:, 3:], res.tau[::10][:80])


def test_midpoint_estimator_recovers_a_plant_mismatch():
    sc, trial, res, model = _run(plant=SET_A, noise=False)
    d = transitions(sc, trial, res, model)
    diff = transitions(sc, trial, res, model, estimator="difference")
    np.testing.assert_allclose(diff.r, diff.r_true, atol=1e-10)  # the definition, noise-free
    assert np.sqrt(np.mean(d.r_true[:, 1] ** 2)) > 5e-3          # Set A's sway mismatch
    # The midpoint estimate matches the definition up to O(h^2) terms.
    assert np.sqrt(np.mean((d.r - d.r_true) ** 2)) < 0.1 * np.sqrt(np.mean(d.r_true**2))


def test_transitions_bad_arguments():
    sc, trial, res, model = _run()
    with pytest.raises(ValueError, match="transitions.estimator must be one of"):
        transitions(sc, trial, res, model, estimator="kalman")
    with pytest.raises(ValueError, match="transitions.n_sub must be an integer"):
        transitions(sc, trial, res, model, n_sub=0)
