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
                   compile=False)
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
    ctrl = G.GPMPC(MODEL, 0.01, gp_model="set-a", n_obstacles=0, horizon=3, compile=False)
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
                   residual_hold=hold, compile=False)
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
