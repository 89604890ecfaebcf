"""gpmpc: the NMPC with a GP residual in its prediction model (conformance runs in the
registry test)."""

import casadi as ca
import numpy as np
import pytest

import controllers
from controllers import gpmpc as G
from controllers.ocp import nominal_dynamics
from usvopt import scenarios
from usvopt.gp import GPResidual
from usvopt.model import VesselModel
from usvopt.params import SET_A
from usvopt.simulate import simulate

MODEL = VesselModel()


@pytest.mark.parametrize("name", sorted(G.MODELS))
def test_committed_models_load_with_their_provenance(name):
    gp = G.load_model(name)
    assert gp.n_outputs_ == 3 and gp.feature_names_ == ["u", "v", "r", "tau_u", "tau_v", "tau_r"]
    prov = gp.provenance_
    assert prov["h"] == pytest.approx(0.1) and prov["n_sub"] == 1
    assert prov["train_seed"] == 3003 and prov["valid_seed"] == 3004
    assert prov["variant"] == {"table5": "table5", "set-a": "set-a"}[name]
    assert gp.n_active_.max() <= 300


def test_prediction_model_is_nominal_plus_h_times_gp_mean():
    ctrl = G.GPMPC(MODEL, 0.01, gp_model="set-a", relevance_tol=0.0, n_obstacles=0, horizon=3,
                   online=False, compile=False)
    nominal = ca.Function("nom", *(lambda x, u: ([x, u], [nominal_dynamics(MODEL, 0.1)(x, u)]))(
        ca.SX.sym("x", 6), ca.SX.sym("u", 3)))
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = np.r_[rng.normal(size=3), 0.3 + 0.05 * rng.normal(), 0.1 * rng.normal(size=2)]
        u = rng.uniform(-1, 1, 3)
        d = np.asarray(ctrl.ocp.F(x, u)).ravel() - np.asarray(nominal(x, u)).ravel()
        mu = ctrl.gp.predict(np.r_[x[3:6], u][None])[0]
        np.testing.assert_allclose(d, np.r_[0, 0, 0, 0.1 * mu], atol=1e-12)


def test_default_pruned_mean_stays_close_to_the_exact_one():
    ctrl = G.GPMPC(MODEL, 0.01, gp_model="set-a", n_obstacles=0, horizon=3, online=False, compile=False)
    gp = ctrl.gp
    rng = np.random.default_rng(1)
    Z = np.column_stack([0.3 + 0.03 * rng.normal(size=200), 0.05 * rng.normal(size=(200, 2)),
                         rng.uniform(-1, 1, (200, 3))])
    x = np.zeros((200, 6))
    x[:, 3:6] = Z[:, :3]
    nom = np.asarray(MODEL.rk4_step(0.1).map(200)(x.T, Z[:, 3:].T, np.zeros((3, 200)),
                                                  np.zeros((2, 200)))).T
    got = np.array([np.asarray(ctrl.ocp.F(xi, ui)).ravel() for xi, ui in zip(x, Z[:, 3:])])
    mu = gp.predict(Z)
    err = (got - nom)[:, 3:6] / 0.1 - mu
    assert np.abs(err).max() < 0.1 * np.abs(mu).max()


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match=r"GPMPCParams.gp_model must be one of 'table5', 'set-a'"):
        G.GPMPC(MODEL, 0.01, gp_model="nope")
    with pytest.raises(ValueError, match=r"GPMPCParams.period_steps: the GP was trained on 0.1 s"):
        G.GPMPC(MODEL, 0.01, period_steps=5)
    with pytest.raises(ValueError, match=r"GPMPCParams.n_sub: the GP learned"):
        G.GPMPC(MODEL, 0.01, n_sub=2)
    with pytest.raises(ValueError, match=r"GPMPCParams.cautious_beta must be in \[0, inf\)"):
        G.GPMPC(MODEL, 0.01, cautious_beta=-1.0)
    with pytest.raises(ValueError, match=r"GPMPCParams.cautious must be True or False"):
        G.GPMPC(MODEL, 0.01, cautious=1)
    with pytest.raises(ValueError, match=r"GPMPCParams.gp_model_sha256 does not match"):
        G.GPMPC(MODEL, 0.01, gp_model_sha256="0" * 64)
    with pytest.raises(ValueError, match=r"GPMPCParams.online must be True or False"):
        G.GPMPC(MODEL, 0.01, online="yes")
    with pytest.raises(ValueError, match=r"GPMPCParams.online_window"):
        G.GPMPC(MODEL, 0.01, online_window=0)
    with pytest.raises(ValueError, match=r"GPMPCParams.online_forget_time"):
        G.GPMPC(MODEL, 0.01, online_forget_time=0.0)
    with pytest.raises(ValueError, match=r"GPMPCParams.online_prior_std"):
        G.GPMPC(MODEL, 0.01, online_prior_std=(0.1, -1.0, 0.1))


def test_get_params_pins_the_model():
    ctrl = G.GPMPC(MODEL, 0.01, n_obstacles=0, horizon=3, compile=False)
    p = ctrl.get_params()
    assert p["gp_model"] == "table5"
    assert p["gp_model_sha256"] == G.model_sha256(G.model_path("table5"))
    assert G.GPMPC(MODEL, 0.01, **p).get_params() == p


def test_user_model_by_path(tmp_path):
    rng = np.random.default_rng(0)
    X = np.column_stack([0.3 + 0.02 * rng.normal(size=200), 0.05 * rng.normal(size=(200, 2)),
                         rng.uniform(-1, 1, (200, 3))])
    Y = np.column_stack([np.zeros(200), -0.2 * X[:, 2], 0.1 * X[:, 1]])
    gp = GPResidual(n_active=15, n_hyper=40, n_restarts_optimizer=0).fit(
        X, Y + 1e-3 * rng.normal(size=Y.shape), provenance={"h": 0.1, "n_sub": 1})
    gp.save(tmp_path / "mine")
    ctrl = controllers.make("gpmpc", MODEL, 0.01, gp_model=str(tmp_path / "mine.npz"),
                            n_obstacles=0, horizon=4, compile=False)
    assert ctrl.gp.n_active_.tolist() == [15, 15, 15]
    assert ctrl.get_params()["gp_model"].endswith("mine.npz")


def _static_obstacle_scenario(duration):
    from usvopt.obstacles import StaticObstacle
    from usvopt.scenarios import ObstacleLayout, course_point

    sc = scenarios.make("sports-boundary-v1", plant=SET_A)
    p, n = course_point(sc.reference, 4.0)
    obs = ObstacleLayout(static=(StaticObstacle(position=tuple(p + 0.1 * n), radius=0.2),))
    return sc.replace(duration=duration, obstacles=obs, initial_error={"position_radius": (0.0, 0.0)})


def test_short_closed_loop_and_cautious_margins():
    """On the Set A plant with an obstacle on the path: both variants run without raising,
    keep the nmpc telemetry, and the cautious one tightens by a positive, capped margin that
    grows along the horizon."""
    sc = _static_obstacle_scenario(5.0)
    plain = controllers.make("gpmpc", MODEL, sc.dt, gp_model="set-a", compile=False)
    careful = controllers.make("gpmpc", MODEL, sc.dt, gp_model="set-a", compile=False,
                               cautious=True,
                               cautious_beta=3.0, cautious_max=0.4)
    r0, r1 = simulate(sc, plain, 11), simulate(sc, careful, 11)
    assert r0.ok and r1.ok
    for key in ("solver_ok", "iterations", "fallbacks", "clearance_pred", "gp_margin_max"):
        assert key in r0.telemetry
    assert np.all(r0.telemetry["gp_margin_max"] == 0.0)
    m = r1.telemetry["gp_margin_max"]
    assert m[0] == 0.0 and np.all(m[1:] > 0.0) and np.all(m <= 0.4)
    margin = careful.clearance_margin(_obs_now(sc, r1), careful._w)
    assert margin[0] == 0.0 and np.all(np.diff(margin[margin < 0.4]) >= -1e-12)
    # The tightened plan keeps the extra clearance (predicted clearance beyond requirement).
    ok = r1.telemetry["solver_ok"] > 0
    assert np.nanmin(r1.telemetry["clearance_pred"][ok]) > np.nanmin(r0.telemetry["clearance_pred"][ok]) - 1e-9


def _obs_now(sc, res):
    from usvopt.interface import Observation

    i = len(res.t) - 1
    ref = sc.ref
    return Observation(t=float(res.t[i]), x=res.x[i], eta_d=ref.eta[i], eta_d_dot=ref.eta_dot[i],
                       eta_d_ddot=ref.eta_ddot[i], reference=sc.reference,
                       obstacles=res.obstacles.snapshot(i), tau_applied=res.tau[-1],
                       tau_max=sc.tau_max)


@pytest.mark.parametrize("hold", [True, False])
def test_stage_map_holds_or_repeats_the_residual(hold):
    """A 0.3 s stage: residual held (one RK4 step over the stage + H mu at its start) or the
    learned 0.1 s transition applied three times."""
    ctrl = G.GPMPC(MODEL, 0.01, gp_model="set-a", relevance_tol=0.0, n_obstacles=0,
                   residual_hold=hold, online=False, compile=False)
    assert ctrl.get_params()["residual_hold"] is hold
    F3 = ctrl.ocp.F_stage[3]
    nominal3 = nominal_dynamics(MODEL, 0.1)
    xs, us = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    nom3 = ca.Function("nom3", [xs, us], [nominal3(xs, us, h=0.3)])
    rng = np.random.default_rng(2)
    for _ in range(3):
        x = np.r_[rng.normal(size=3), 0.3 + 0.05 * rng.normal(), 0.1 * rng.normal(size=2)]
        u = rng.uniform(-1, 1, 3)
        got = np.asarray(F3(x, u)).ravel()
        if hold:
            mu = ctrl.gp.predict(np.r_[x[3:6], u][None])[0]
            want = np.asarray(nom3(x, u)).ravel() + np.r_[0, 0, 0, 0.3 * mu]
        else:
            want = x
            for _ in range(3):
                want = np.asarray(ctrl.ocp.F(want, u)).ravel()
        np.testing.assert_allclose(got, want, atol=1e-12)


# ---------------------------------------------------------------------- online learning
def _short_table5(duration=3.0):
    return scenarios.make("sports-boundary-v1", duration=duration)


def test_online_weights_enter_the_prediction_model_as_parameters():
    """F(x, u, p) - F(x, u, 0) = [0, 0, 0, h W phi(z)]: the weights are NLP parameters."""
    ctrl = G.GPMPC(MODEL, 0.01, n_obstacles=0, horizon=3)
    assert ctrl.ocp.dynamics_params and ctrl.ocp.n_user == 27
    rng = np.random.default_rng(3)
    W = 0.05 * rng.normal(size=(3, 9))
    for _ in range(3):
        x = np.r_[rng.normal(size=3), 0.3 + 0.05 * rng.normal(), 0.1 * rng.normal(size=2)]
        u = rng.uniform(-1, 1, 3)
        d = np.asarray(ctrl.ocp.F(x, u, W.ravel()) - ctrl.ocp.F(x, u, np.zeros(27))).ravel()
        phi = ctrl.learner.basis(np.r_[x[3:6], u, np.cos(x[2]), np.sin(x[2])][None])[0]
        np.testing.assert_allclose(d, np.r_[0, 0, 0, 0.1 * W @ phi], atol=1e-12)


def test_online_learning_reaches_the_solver_without_a_rebuild(monkeypatch):
    """Builds counted at casadi.nlpsol: none during a run, while the solver gets the learner's
    changing weights in its parameter vector at every step."""
    sc = _short_table5()
    calls = []
    real = ca.nlpsol
    monkeypatch.setattr(ca, "nlpsol", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    ctrl = controllers.make("gpmpc", MODEL, sc.dt)
    n_built = len(calls)
    assert n_built >= 1
    seen = []
    solve = ctrl.solver.solve

    def spy(w0, lam_g0, lam_x0, p, lbw, ubw, **kw):
        seen.append((p[ctrl.ocp.p_slices["user"]].copy(), ctrl.learner.parameters()))
        return solve(w0, lam_g0, lam_x0, p, lbw, ubw, **kw)

    monkeypatch.setattr(ctrl.solver, "solve", spy)
    res = simulate(sc, ctrl, trial=sc.draw(1001, 0))
    assert res.ok and len(calls) == n_built
    assert len(seen) == len(res.t_ctrl)
    for got, want in seen:
        np.testing.assert_array_equal(got, want)
    W = np.array([g for g, _ in seen])
    np.testing.assert_array_equal(W[0], ctrl.learner._w0.ravel())  # the prior, before any sample
    assert len({w.tobytes() for w in W}) > len(W) // 2  # updated step after step
    lr = ctrl.learner
    assert lr.n_updates_ + lr.n_rejected_ == len(res.t_ctrl) - ctrl.params.online_window
    assert res.telemetry["gp_online_rejected"][-1] == lr.n_rejected_


def test_online_reset_clears_and_runs_repeat_bit_for_bit():
    sc = _short_table5()
    ctrl = controllers.make("gpmpc", MODEL, sc.dt)
    trial = sc.draw(1001, 1)
    r1 = simulate(sc, ctrl, trial=trial)
    w0 = ctrl.learner._w0.copy()
    assert np.any(ctrl.learner.coef_ != w0)
    ctrl.reset(seed=0)
    assert np.all(ctrl.learner.coef_ == w0) and ctrl.learner.n_updates_ == 0
    np.testing.assert_array_equal(ctrl.learner.info_, ctrl.learner._J0)
    r2 = simulate(sc, ctrl, trial=trial)
    np.testing.assert_array_equal(r1.x, r2.x)
    np.testing.assert_array_equal(r1.tau, r2.tau)
    # A fresh controller gives the same closed loop too.
    r3 = simulate(sc, controllers.make("gpmpc", MODEL, sc.dt), trial=trial)
    np.testing.assert_array_equal(r1.x, r3.x)


def test_offline_choice_has_no_user_parameters():
    ctrl = G.GPMPC(MODEL, 0.01, n_obstacles=0, horizon=3, online=False)
    assert not ctrl.ocp.dynamics_params and ctrl.ocp.n_user == 0
    assert not hasattr(ctrl, "learner")


def test_online_prior_is_the_offline_mean_projected_or_exact():
    """"projected": W_0 phi is the least-squares affine fit of the offline mean at its active
    points; "offline": the OCP's residual at W = 0 is the offline mean itself."""
    proj = G.GPMPC(MODEL, 0.01, gp_model="set-a", n_obstacles=0, horizon=3)
    exact = G.GPMPC(MODEL, 0.01, gp_model="set-a", n_obstacles=0, horizon=3,
                    online_prior="offline")
    rng = np.random.default_rng(4)
    x = np.r_[rng.normal(size=3), 0.3, 0.02, 0.05]
    u = np.array([0.5, 0.3, 0.1])
    z = np.r_[x[3:6], u, np.cos(x[2]), np.sin(x[2])][None]
    nom = np.asarray(proj.ocp.F(x, u, np.zeros(27))).ravel()[3:6]  # W = 0: the nominal step
    mu = exact.learner.prior_mean(z)[0]
    got = np.asarray(proj.ocp.F(x, u, proj.learner.parameters())).ravel()[3:6]
    np.testing.assert_allclose(got - nom, 0.1 * proj.learner.predict(z)[0], atol=1e-12)
    off = np.asarray(exact.ocp.F(x, u, np.zeros(27))).ravel()[3:6]
    np.testing.assert_allclose(off - nom, 0.1 * mu, atol=1e-12)
    # Where the offline mean varies (set-a), the projection is not zero.
    assert np.abs(proj.learner._w0).max() > 0 and np.all(proj.learner._w0[:, 7:] == 0)
    np.testing.assert_allclose(exact.learner.predict(z)[0], mu, atol=1e-14)
    with pytest.raises(ValueError, match=r"GPMPCParams.online_prior must be one of"):
        G.GPMPC(MODEL, 0.01, online_prior="nope")
