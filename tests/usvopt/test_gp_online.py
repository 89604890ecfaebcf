"""usvopt.gp_online: the recursive update is the batch posterior; targets; reset; errors."""

import numpy as np
import pytest

from usvopt.gp_online import N_BASIS, OnlineResidual, WindowTargets, online_targets


def _data(n=300, seed=0):
    rng = np.random.default_rng(seed)
    psi = rng.uniform(-np.pi, np.pi, n)
    Z = np.column_stack([0.3 + 0.03 * rng.normal(size=n), 0.05 * rng.normal(size=(n, 2)),
                         rng.uniform(-1, 1, (n, 3)), np.cos(psi), np.sin(psi)])
    W = rng.normal(size=(3, N_BASIS)) * 0.02
    return Z, W, rng


def _est(**kw):
    base = dict(z_mean=(0.3, 0, 0, 0, 0, 0), z_scale=(0.03, 0.05, 0.05, 0.6, 0.6, 0.6),
                prior_std=(0.01, 0.02, 0.05), noise_std=(0.05, 0.07, 0.09), forgetting=0.99)
    base.update(kw)
    return OnlineResidual(**base)


@pytest.mark.parametrize("forgetting", [1.0, 0.99, 0.9])
@pytest.mark.parametrize("with_prior_mean", [False, True])
def test_recursive_update_equals_the_batch_posterior(forgetting, with_prior_mean):
    Z, W, rng = _data()
    prior = (lambda X: np.column_stack([np.sin(X[:, 0]), X[:, 1] ** 2, 0.1 * X[:, 3]])) \
        if with_prior_mean else None
    w0 = 0.01 * rng.normal(size=(3, N_BASIS)) if with_prior_mean else None
    est = _est(forgetting=forgetting, prior_mean=prior, coef_prior=w0)
    Y = est.basis(Z) @ W.T + 0.05 * rng.normal(size=(len(Z), 3))
    rec = _est(forgetting=forgetting, prior_mean=prior, coef_prior=w0)
    for i in range(0, len(Z), 7):  # uneven chunks: one sample at a time inside
        rec.partial_fit(Z[i:i + 7], Y[i:i + 7])
    batch = _est(forgetting=forgetting, prior_mean=prior, coef_prior=w0).fit(Z, Y)
    # The batch posterior by its formula: J = J_0 + sum_i l^(n-1-i) phi phi^T / s^2,
    # b = J_0 W_0 + sum_i l^(n-1-i) phi e / s^2.
    Phi = est.basis(Z)
    E = Y - (prior(Z) if prior else 0.0)
    lw = forgetting ** np.arange(len(Z) - 1, -1, -1)
    for c in range(3):
        s0, sn = est.prior_std[c], est.noise_std[c]
        J = np.eye(N_BASIS) / s0**2 + (Phi * lw[:, None]).T @ Phi / sn**2
        b = (0 if w0 is None else w0[c] / s0**2) + (lw * E[:, c]) @ Phi / sn**2
        np.testing.assert_allclose(batch.coef_[c], np.linalg.solve(J, b), atol=1e-10)
    np.testing.assert_allclose(rec.coef_, batch.coef_, rtol=0, atol=1e-8)
    np.testing.assert_allclose(rec.cov_, batch.cov_, rtol=1e-8, atol=1e-12)
    m1, s1 = rec.predict(Z[:20], return_std=True)
    m2, s2 = batch.predict(Z[:20], return_std=True)
    np.testing.assert_allclose(m1, m2, atol=1e-8)
    np.testing.assert_allclose(s1, s2, atol=1e-8)
    assert rec.n_updates_ == batch.n_updates_ == len(Z)


def test_batch_posterior_known_answer():
    """Without forgetting it is ridge regression: (Phi^T Phi / s^2 + I / s0^2)^-1 Phi^T y / s^2."""
    Z, W, rng = _data(200, 1)
    est = _est(forgetting=1.0)
    Phi = est.basis(Z)
    Y = Phi @ W.T + 0.05 * rng.normal(size=(200, 3))
    est.fit(Z, Y)
    for c, (s0, sn) in enumerate(zip(est.prior_std, est.noise_std)):
        A = Phi.T @ Phi / sn**2 + np.eye(N_BASIS) / s0**2
        np.testing.assert_allclose(est.coef_[c], np.linalg.solve(A, Phi.T @ Y[:, c] / sn**2),
                                   atol=1e-10)


def test_noise_free_affine_residual_is_learned_and_forgotten():
    Z, W, _ = _data(2000, 2)
    est = _est(prior_std=(10.0,) * 3, noise_std=(1e-3,) * 3, forgetting=0.98)
    est.partial_fit(Z, est.basis(Z) @ W.T)
    np.testing.assert_allclose(est.coef_, W, atol=1e-6)
    # After a change of the true weights, forgetting tracks the new ones.
    est.partial_fit(Z[:1000], est.basis(Z[:1000]) @ (-W).T)
    np.testing.assert_allclose(est.coef_, -W, atol=1e-5)


def test_reset_returns_to_the_prior():
    Z, W, rng = _data()
    est = _est().partial_fit(Z, est_y := _est().basis(Z) @ W.T)
    assert np.abs(est.coef_).max() > 0 and est_y.shape == (len(Z), 3)
    est.reset()
    assert np.all(est.coef_ == 0) and est.n_updates_ == 0
    np.testing.assert_allclose(est.cov_, np.stack([np.eye(N_BASIS) * s**2 for s in est.prior_std]))
    assert est.parameters().shape == (3 * N_BASIS,)


def test_window_targets_stream_equals_the_batch_and_the_definition():
    rng = np.random.default_rng(4)
    n, h, m = 40, 0.1, 5
    nu = 0.3 + 0.01 * rng.normal(size=(n + 1, 3))
    tau = rng.uniform(-1, 1, (n, 3))
    psi = np.cumsum(rng.normal(scale=0.3, size=n + 1))

    def a_nom(v, t):
        return -0.5 * v + 0.1 * t

    z, y = online_targets(nu, tau, h, a_nom, psi=psi, window=m)
    assert z.shape == (n - m + 1, 8)
    # One window by its definition.
    j = 7
    mid = 0.5 * (nu[j:j + m] + nu[j + 1:j + m + 1])
    cmid = 0.5 * (np.cos(psi[j:j + m]) + np.cos(psi[j + 1:j + m + 1]))
    smid = 0.5 * (np.sin(psi[j:j + m]) + np.sin(psi[j + 1:j + m + 1]))
    np.testing.assert_allclose(z[j], np.r_[mid.mean(0), tau[j:j + m].mean(0), cmid.mean(),
                                           smid.mean()], atol=1e-14)
    np.testing.assert_allclose(
        y[j], (nu[j + m] - nu[j]) / (m * h) - a_nom(mid, tau[j:j + m]).mean(0), atol=1e-12)
    wt = WindowTargets(h, a_nom, window=m)
    x = np.column_stack([np.zeros((n + 1, 2)), psi, nu])
    out = [wt.push(x[0], None)] + [wt.push(x[k + 1], tau[k]) for k in range(n)]
    assert all(o is None for o in out[:m])
    zs = np.vstack([o[0] for o in out[m:]])
    ys = np.vstack([o[1] for o in out[m:]])
    np.testing.assert_allclose(zs, z, atol=1e-12)
    np.testing.assert_allclose(ys, y, atol=1e-12)
    wt.reset()
    assert wt.push(x[0], tau[0]) is None


def test_window_target_of_an_exact_model_is_its_residual():
    """A plant nu_dot = a_nom + c (constant residual c) sampled exactly: every target is c."""
    h, c = 0.1, np.array([0.01, -0.02, 0.03])
    a = lambda v, t: -0.2 * v + 0.0 * t  # noqa: E731 - linear nominal: exact midpoint rule
    nu = [np.array([0.3, 0.0, 0.0])]
    tau = np.zeros((30, 3))
    A = -0.2
    for _ in range(30):  # exact solution of nu_dot = A nu + c over h
        nu.append(np.exp(A * h) * nu[-1] + (np.exp(A * h) - 1) / A * c)
    _, y = online_targets(np.array(nu), tau, h, a, psi=np.zeros(31), window=4)
    np.testing.assert_allclose(y, np.tile(c, (len(y), 1)), atol=2e-6)


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match=r"OnlineResidual.forgetting"):
        _est(forgetting=0.0).reset()
    with pytest.raises(ValueError, match=r"OnlineResidual.prior_std must be 3 positive"):
        _est(prior_std=(1.0, 0.0, 1.0)).reset()
    with pytest.raises(ValueError, match=r"OnlineResidual.z_scale must be 6"):
        _est(z_scale=(1.0,) * 5).reset()
    with pytest.raises(ValueError, match=r"OnlineResidual.partial_fit: Y must be finite"):
        _est().partial_fit(np.zeros((2, 8)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"OnlineResidual.fit: X must be finite, shape \(n, 8\)"):
        _est().fit(np.zeros((2, 6)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"OnlineResidual: call reset"):
        _est().predict(np.zeros((1, 8)))
    with pytest.raises(ValueError, match=r"OnlineResidual.gate must be a positive number"):
        _est(gate=0.0).reset()
    with pytest.raises(ValueError, match=r"online_targets.window"):
        online_targets(np.zeros((3, 3)), np.zeros((2, 3)), 0.1, lambda v, t: v, psi=np.zeros(3),
                       window=0)


def test_gate_skips_outliers_and_equals_the_batch_on_the_rest():
    Z, W, rng = _data(400, 5)
    est = _est(forgetting=0.995)
    Y = est.basis(Z) @ W.T + 0.05 * rng.normal(size=(400, 3))
    bad = rng.choice(np.arange(50, 400), 20, replace=False)
    Y[bad, 1] += 5.0  # 70 noise sd away
    gated = _est(forgetting=0.995, gate=5.0).partial_fit(Z, Y)
    assert gated.n_rejected_ == 20 and gated.n_updates_ == 380
    keep = np.ones(400, bool)
    keep[bad] = False
    # Exactly the outliers are skipped; what the gate kept is a batch posterior on it.
    batch = _est(forgetting=0.995).fit(Z[keep], Y[keep])
    np.testing.assert_allclose(gated.coef_, batch.coef_, atol=1e-8)
    ungated = _est(forgetting=0.995).partial_fit(Z, Y)
    assert np.abs(gated.coef_ - W).max() < np.abs(ungated.coef_ - W).max()


def test_window_targets_copy_a_reused_output_buffer():
    """a_nom may return the same array each call (usvopt.fastcall.FastFunction does)."""
    buf = np.zeros(3)

    def a_nom(v, t):
        buf[:] = -0.5 * v.ravel() + 0.1 * t.ravel()
        return buf

    rng = np.random.default_rng(6)
    nu, tau, psi = rng.normal(size=(12, 3)), rng.normal(size=(11, 3)), rng.normal(size=12)
    _, y = online_targets(nu, tau, 0.1, lambda v, t: -0.5 * v + 0.1 * t, psi=psi, window=4)
    wt = WindowTargets(0.1, a_nom, window=4)
    x = np.column_stack([np.zeros((12, 2)), psi, nu])
    out = [wt.push(x[0], None)] + [wt.push(x[k + 1], tau[k]) for k in range(11)]
    np.testing.assert_allclose(np.vstack([o[1] for o in out[4:]]), y, atol=1e-12)
