"""The OCP builder, its solvers and the nmpc / nmpc-rti controllers."""

import re
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from controllers import ocp as O
from controllers.checks import check_controller
from controllers.nmpc import NMPC, NMPCRTI
from usvopt import metrics, scenarios
from usvopt.model import VesselModel
from usvopt.obstacles import StaticObstacle
from usvopt.reference import WavePath
from usvopt.scenarios import ObstacleLayout
from usvopt.simulate import simulate

MODEL = VesselModel()
README = Path(__file__).resolve().parents[2] / "controllers" / "README.md"  # the optimal plug-in


def straight(duration, obstacles=None):
    """Straight line x = 0.3 t, y = 0, calm water, exact plant: the reference answer is known."""
    return scenarios.make(
        "wave-v1", reference=WavePath(speed=0.3, amplitude=0.0), disturbance=None,
        duration=duration, obstacles=obstacles, initial_error={"position": (-0.3, 0.4), "heading": 0.2},
    )


# ---------------------------------------------------------------------------- the OCP itself
def test_ocp_dynamics_is_the_shared_rk4():
    x = np.array([1.0, -2.0, 0.3, 0.2, -0.05, 0.1])
    u = np.array([1.0, -0.5, 0.2])
    exact = O.TrackingOCP(MODEL, horizon=5, step=0.1, n_obstacles=2, abs_smoothing=0.0)
    ref = MODEL.rk4_step(0.1)(x, u, np.zeros(3), np.zeros(2))
    np.testing.assert_allclose(np.asarray(exact.F(x, u)).ravel(), np.asarray(ref).ravel(), atol=1e-14)
    # The default smooths |.| in the damping: the same model to well below sensor noise.
    ocp = O.TrackingOCP(MODEL, horizon=5, step=0.1, n_obstacles=2)
    np.testing.assert_allclose(np.asarray(ocp.F(x, u)).ravel(), np.asarray(ref).ravel(), atol=1e-6)
    assert not np.allclose(np.asarray(ocp.F(x, u)), np.asarray(ref), rtol=0, atol=1e-12)
    # A stage of 3 base steps: one RK4 step over 0.3 s of the shared model.
    long = O.TrackingOCP(MODEL, horizon=5, step=0.1, stage_periods=3, abs_smoothing=0.0)
    ref3 = MODEL.rk4_step(0.3)(x, u, np.zeros(3), np.zeros(2))
    np.testing.assert_allclose(np.asarray(long.F_stage[3](x, u)).ravel(), np.asarray(ref3).ravel(),
                               atol=1e-14)
    np.testing.assert_allclose(long.tk, 0.3 * np.arange(6))


def test_abs_smoothing_makes_the_damping_differentiable():
    # The exact model's d(r_dot)/dr jumps at r = 0 (|r| v cross terms); the smoothed one not.
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    for smooth, jumps in ((0.0, True), (0.01, False)):
        f = MODEL.f_expr(x, u, smooth=smooth)
        J = ca.Function("J", [x, u], [ca.jacobian(f, x)])
        at = lambda r: np.asarray(J([0, 0, 0, 0.3, 0.1, r], [0, 0, 0]))
        assert (np.abs(at(1e-9) - at(-1e-9)).max() > 1e-3) == jumps


def test_residual_hook_adds_h_times_residual_to_velocities():
    h = 0.1
    nominal = O.nominal_dynamics(MODEL, h)
    learned = O.with_residual(MODEL, h, lambda x, u: ca.vertcat(0.5, -0.2, 0.1) + 0 * x[3])
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    f = ca.Function("f", [x, u], [learned(x, u) - nominal(x, u)])
    d = np.asarray(f([0, 0, 0.4, 0.3, 0, 0], [1, 0, 0])).ravel()
    np.testing.assert_allclose(d, [0, 0, 0, 0.05, -0.02, 0.01], atol=1e-15)
    ocp = O.TrackingOCP(MODEL, horizon=3, step=h, dynamics=learned, n_obstacles=0)
    np.testing.assert_allclose(np.asarray(ocp.F([0, 0, 0.4, 0.3, 0, 0], [1, 0, 0])).ravel(),
                               np.asarray(nominal(ca.DM([0, 0, 0.4, 0.3, 0, 0]), ca.DM([1, 0, 0]))).ravel()
                               + [0, 0, 0, 0.05, -0.02, 0.01], atol=1e-14)
    # On longer stages a hook without a stage-length argument is applied once per base step
    # (as a residual learned on 0.1 s transitions must be).
    long = O.TrackingOCP(MODEL, horizon=3, step=h, dynamics=learned, n_obstacles=0,
                         stage_periods=2)
    x0 = ca.DM([0, 0, 0.4, 0.3, 0, 0])
    twice = learned(learned(x0, ca.DM([1, 0, 0])), ca.DM([1, 0, 0]))
    np.testing.assert_allclose(np.asarray(long.F_stage[2](x0, [1, 0, 0])).ravel(),
                               np.asarray(twice).ravel(), atol=1e-14)


def test_layout_and_shift_maps():
    N, K = 4, 2
    ocp = O.TrackingOCP(MODEL, horizon=N, step=0.1, n_obstacles=K)
    assert ocp.n_w == (N + 1) * 6 + N * (3 + K)
    # Stage-ordered: x_k, u_k, s_k, x_{k+1}, ...; no slacks at the terminal node.
    assert ocp.idx_x[1, 0] == 6 + 3 + K and ocp.idx_s.shape == (N, K)
    w = np.arange(ocp.n_w, dtype=float)
    ws = ocp.shift(w)
    np.testing.assert_array_equal(ws, w[ocp.shift_w])
    np.testing.assert_array_equal(ws[ocp.idx_x[:-1]], w[ocp.idx_x[1:]])
    np.testing.assert_array_equal(ws[ocp.idx_u[:-1]], w[ocp.idx_u[1:]])
    np.testing.assert_array_equal(ws[ocp.idx_x[-1]], w[ocp.idx_x[-1]])  # last stage repeated
    np.testing.assert_array_equal(ws[ocp.idx_s[:-1]], w[ocp.idx_s[1:]])
    assert ocp.n_g == 6 + N * 6 + N * K
    # fatrop's order: stage 0's gap-closing rows first, x_1 - F(x_0, u_0) (coefficient +1).
    J = ca.Function("J", [ocp.w, ocp.P], [ca.jacobian(ocp.g, ocp.w)])(np.zeros(ocp.n_w), np.zeros(ocp.n_p))
    np.testing.assert_array_equal(np.asarray(J[0:6, ocp.idx_x[1]]), np.eye(6))
    assert ocp.structure() == {"N": N, "nx": [6] * 5, "nu": [3 + K] * N + [0],
                               "ng": [6 + K, K, K, K, 0]}
    lbw, ubw = ocp.bounds()
    np.testing.assert_array_equal(ubw[ocp.idx_u[0]], MODEL.tau_max)
    assert np.all(lbw[ocp.idx_s] == 0.0) and np.all(np.isinf(lbw[ocp.idx_x]))


def test_shift_on_long_stages_interpolates_in_time():
    # Stages of 3 base steps, shifted by one base step: node values are interpolated linearly
    # in time, inputs are those in force then (held), the lifted u_{k-1} likewise.
    N = 4
    ocp = O.TrackingOCP(MODEL, horizon=N, step=0.1, stage_periods=3, n_obstacles=1,
                        lift_inputs=True)
    w = np.zeros(ocp.n_w)
    w[ocp.idx_x] = 2.0 * ocp.tk[:, None] + 1.0  # linear in time
    w[ocp.idx_u] = np.arange(N)[:, None]
    w[ocp.idx_l[1:]] = np.arange(N)[:, None]
    ws = ocp.shift(w)
    np.testing.assert_allclose(ws[ocp.idx_x[:-1]],
                               np.broadcast_to(2.0 * (ocp.tk[:-1, None] + 0.1) + 1.0, (N, 6)))
    # Three base steps at once: exactly one stage later.
    np.testing.assert_allclose(ocp.shift(w, n=3)[ocp.idx_u[:-1]], w[ocp.idx_u[1:]])
    np.testing.assert_allclose(ws[ocp.idx_x[-1]], w[ocp.idx_x[-1]])  # held past the end
    np.testing.assert_array_equal(ws[ocp.idx_u], w[ocp.idx_u])  # 0.1 s in, same stage
    np.testing.assert_array_equal(ws[ocp.idx_l[1:]], w[ocp.idx_l[1:]])
    # Lifted: u_{k-1} are states, the Hessian is block diagonal by stage.
    st = ocp.structure()
    assert st["nx"] == [9] * (N + 1) and st["nu"] == [4] * N + [0]
    lam = ca.SX.sym("lam", ocp.n_g)
    Hs = ca.hessian(ocp.f + ca.dot(lam, ocp.g), ocp.w)[0].sparsity()
    blocks = np.cumsum([0] + [a + b for a, b in zip(st["nx"], st["nu"])])
    stage = np.searchsorted(blocks, np.arange(ocp.n_w), side="right") - 1
    rows, cols = Hs.get_triplet()
    assert np.all(stage[rows] == stage[cols])


def test_select_obstacles_nearest_k_and_padding():
    from usvopt.obstacles import ObstacleSnapshot

    tk = 0.1 * np.arange(21)
    path = np.column_stack([0.3 * tk, np.zeros_like(tk)])
    snap = ObstacleSnapshot(p=np.array([[10.0, 0.0], [0.5, 1.0], [3.0, 0.0]]),
                            v=np.array([[0.0, 0.0], [0.0, -0.5], [0.0, 0.0]]),
                            radius=np.array([0.2, 0.3, 0.2]))
    out = O.select_obstacles(snap, path, tk, 2, 0.85)
    # The crossing one (closest approach ~0) first, then the static one at 3 m; 10 m dropped.
    np.testing.assert_allclose(out[:, 0], [0.5, 1.0, 0.0, -0.5, 1.15])
    np.testing.assert_allclose(out[:, 1], [3.0, 0.0, 0.0, 0.0, 1.05])
    pad = O.select_obstacles(snap, path, tk, 5, 0.85)
    np.testing.assert_allclose(pad[:, 3:], np.array([[O.FAR_AWAY, O.FAR_AWAY, 0, 0, 0]] * 2).T)
    empty = ObstacleSnapshot(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    assert O.select_obstacles(empty, path, tk, 3, 0.85)[0, 0] == O.FAR_AWAY


def test_obstacle_slots_are_sticky():
    from usvopt.obstacles import ObstacleSnapshot

    tk = 0.3 * np.arange(21)
    path = np.zeros((21, 2))
    snap = ObstacleSnapshot(p=np.array([[3.0, 0], [1.0, 0], [2.0, 0], [9.0, 0]]),
                            v=np.zeros((4, 2)), radius=np.full(4, 0.2))
    np.testing.assert_array_equal(O.select_obstacle_slots(snap, path, tk, 3), [1, 2, 0])
    # Still the three nearest: each keeps its slot whatever the new order.
    np.testing.assert_array_equal(O.select_obstacle_slots(snap, path, tk, 3, np.array([0, 1, 2])),
                                  [0, 1, 2])
    # Obstacle 3 left the set: its slot goes to the newcomer; an empty slot is filled too.
    np.testing.assert_array_equal(O.select_obstacle_slots(snap, path, tk, 3, np.array([3, 2, -1])),
                                  [1, 2, 0])
    pad = O.select_obstacle_slots(snap, path, tk, 5, np.array([2, -1, 3, -1, 1]))
    np.testing.assert_array_equal(pad, [2, 0, 3, -1, 1])
    par = O.obstacle_parameters(snap, pad, 0.85)
    np.testing.assert_allclose(par[:, 0], [2.0, 0, 0, 0, 1.05])
    np.testing.assert_allclose(par[:, 3], [O.FAR_AWAY, O.FAR_AWAY, 0, 0, 0])


def test_controller_keeps_an_obstacle_in_its_slot():
    # Buoys beside the path change their nearness order as the vessel passes; with K = 2 the
    # set changes too. An obstacle that stays selected from one step to the next keeps its
    # slot, so the warm start's slacks and multipliers stay with it.
    buoys = tuple(StaticObstacle(position=(x, y), radius=0.2)
                  for x, y in ((0.6, 1.4), (1.2, -1.5), (1.8, 1.6), (2.4, -1.4)))
    sc = straight(8.0, ObstacleLayout(static=buoys))
    ctrl = NMPCRTI(MODEL, sc.dt, n_obstacles=2)
    seen = []
    solve = ctrl.solver.solve

    def spy(w0, lam_g0, lam_x0, p, lbw, ubw):
        obs = p[ctrl.ocp.p_slices["obs"]].reshape(O.OBS_SIZE, 2, order="F")
        seen.append([tuple(np.round(obs[0:2, j], 6)) for j in range(2)])
        return solve(w0, lam_g0, lam_x0, p, lbw, ubw)

    ctrl.solver.solve = spy
    assert simulate(sc, ctrl).ok
    moved = changed = 0
    for a, b in zip(seen, seen[1:]):
        changed += a != b
        moved += sum(1 for j, o in enumerate(a) if o in b and b.index(o) != j)
    assert changed >= 2 and moved == 0


def test_params_validated_and_clearance_from_scenario():
    sc = scenarios.make("sports-boundary-v1")
    p = NMPC(MODEL, 0.01).params
    assert (p.d_safe, p.usv_radius) == (sc.d_safe, sc.usv_radius)
    with pytest.raises(ValueError, match=r"NMPCParams.horizon must be an integer in \[2, 500\]; got 1"):
        NMPC(MODEL, 0.01, horizon=1)
    with pytest.raises(ValueError, match=r"NMPCParams.solver must be one of 'ipopt', 'fatrop', 'rti'; got 'x'"):
        NMPC(MODEL, 0.01, solver="x")
    with pytest.raises(ValueError, match=r"NMPCParams.stage_periods must have shape \(20,\)"):
        NMPC(MODEL, 0.01, stage_periods=(1, 2))
    with pytest.raises(ValueError, match=r"NMPCParams.qp_tol must be in \(0, 1\]; got 0.0"):
        NMPC(MODEL, 0.01, qp_tol=0.0)
    with pytest.raises(ValueError, match=r"NMPC: unknown parameter 'Q'"):
        NMPC(MODEL, 0.01, Q=1.0)
    with pytest.raises(ValueError, match="lift_inputs=True"):
        O.FatropSolver(O.TrackingOCP(MODEL, horizon=3, step=0.1))


@pytest.mark.parametrize("solver, qp_solver, lifted", [
    ("ipopt", "hpipm", False), ("fatrop", "hpipm", True), ("rti", "hpipm", True),
    ("rti", "hpipm-direct", True), ("rti", "osqp", False), ("rti", "qrqp", False)])
def test_each_solver_declares_whether_it_needs_the_lifted_ocp(solver, qp_solver, lifted):
    cls = O.SOLVERS[solver]
    assert cls.needs_lifted_inputs(qp_solver=qp_solver) is lifted
    ctrl = NMPC(MODEL, 0.01, horizon=3, solver=solver, qp_solver=qp_solver)
    # The controller's OCP is built as its solver class asks, and the solver is that class.
    assert ctrl.ocp.lifted is lifted and type(ctrl.solver) is cls
    if lifted:
        with pytest.raises(ValueError, match="needs a TrackingOCP built with lift_inputs=True"):
            cls(O.TrackingOCP(MODEL, horizon=3, step=0.1), qp_solver=qp_solver) if solver == "rti" \
                else cls(O.TrackingOCP(MODEL, horizon=3, step=0.1))


def test_default_clearance_is_the_table5_scenarios():
    sc = scenarios.make("sports-boundary-v1")
    assert O.default_clearance() == (sc.d_safe, sc.usv_radius)
    pr = O.MPCParams()
    assert (pr.d_safe, pr.usv_radius) == (sc.d_safe, sc.usv_radius)


# ---------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("cls", [NMPC, NMPCRTI])
def test_straight_line_converges(cls):
    sc = straight(14.0)
    res = simulate(sc, cls(MODEL, sc.dt))
    assert res.ok
    e = res.position_error
    assert e[0] > 0.45
    assert e[res.t >= 11.0].max() < 0.01
    assert e[-1] < 0.005
    assert np.all(res.telemetry["solver_ok"] == 1.0)
    # The plant saturates tau; the controller never asks for more than the limits.
    assert np.all(np.abs(res.tau_cmd) <= MODEL.tau_max + 1e-9)


def test_static_obstacle_on_path_keeps_clearance():
    buoy = StaticObstacle(position=(3.0, 0.1), radius=0.2)
    sc = straight(22.0, ObstacleLayout(static=(buoy,)))
    ref_clear = np.hypot(sc.ref.eta[:, 0] - 3.0, sc.ref.eta[:, 1] - 0.1) - 0.2 - sc.usv_radius
    assert ref_clear.min() < 0.0  # the reference runs through the buoy
    # This scenario's clearance (the defaults are sports-boundary-v1's, USV radius 0.65 m).
    ctrl = NMPC(MODEL, sc.dt, d_safe=sc.d_safe, usv_radius=sc.usv_radius)
    res = simulate(sc, ctrl)
    assert res.ok
    m = metrics.evaluate(res, sc)
    tel = res.telemetry
    assert m["dmin"] >= sc.d_safe - 0.02  # closed loop: the clearance holds (soft, sampled)
    assert np.nanmin(tel["clearance_pred"]) >= -1e-3  # and in every prediction
    assert np.nanmax(tel["slack_max"]) < 1e-3
    assert res.position_error[-1] < 0.1  # and it returns to the path


def test_warm_start_reduces_iterations():
    sc = straight(5.0)
    warm = simulate(sc, NMPC(MODEL, sc.dt)).telemetry["iterations"]
    cold = simulate(sc, NMPC(MODEL, sc.dt, warm_start=False)).telemetry["iterations"]
    assert warm[0] == cold[0]  # the first solve is cold for both
    assert np.mean(warm[1:]) < 0.5 * np.mean(cold[1:])


def test_forced_failure_falls_back_to_shifted_plan():
    sc = straight(3.0)
    ctrl = NMPC(MODEL, sc.dt)
    calls = {"n": 0}
    solve = ctrl.solver.solve
    plans = []

    def flaky(*args):
        calls["n"] += 1
        if calls["n"] in (6, 7, 8):
            raise RuntimeError("solver crashed")
        if calls["n"] == 10:
            r = solve(*args)
            r.w[:] = np.nan
            return r
        return solve(*args)

    ctrl.solver.solve = flaky
    orig_step = ctrl.step

    def step(obs):
        plans.append(None if ctrl.plan is None else ctrl.plan["u"].copy())
        return orig_step(obs)

    ctrl.step = step
    res = simulate(sc, ctrl)
    assert res.ok
    tel = res.telemetry
    np.testing.assert_array_equal(tel["fallback"][4:10], [0, 1, 1, 1, 0, 1])
    assert tel["solver_status"][5] == O.STATUS_CODES["error"]
    assert tel["solver_status"][9] == O.STATUS_CODES["nan"]
    assert tel["fallbacks"][-1] == 4
    # The plan of step 4 (stages of 0.3 s) goes on: steps 5 and 6 (0.1 and 0.2 s later) apply
    # its first stage's force, step 7 (0.3 s later) its second's.
    np.testing.assert_allclose(res.tau_cmd[5 * 10], plans[5][0])
    np.testing.assert_allclose(res.tau_cmd[6 * 10], plans[5][0])
    np.testing.assert_allclose(res.tau_cmd[7 * 10], plans[5][1])


def test_iteration_cap_failure_is_reported_not_raised():
    sc = straight(2.0)
    res = simulate(sc, NMPC(MODEL, sc.dt, max_iter=1))
    assert res.ok
    assert np.all(res.telemetry["solver_status"] == O.STATUS_CODES["max_iter"])
    assert np.all(np.isfinite(res.tau_cmd))


class _ConvergedRTI:
    """An RTI solver iterated to convergence on each OCP: Gauss-Newton SQP steps from the same
    guess, damped by half (full steps cycle between the force bounds here), until a step moves
    no variable by more than 1e-8; its fixed point is a KKT point of the NLP."""

    def __init__(self, inner, max_iter=400):
        self.inner, self.max_iter, self.iterations = inner, max_iter, []

    def reset(self):
        self.inner.reset()

    def solve(self, w0, lam_g0, lam_x0, p, lbw, ubw):
        for k in range(self.max_iter):
            res = self.inner.solve(w0, lam_g0, lam_x0, p, lbw, ubw)
            assert res.ok, f"RTI iteration {k} failed (status {res.status})"
            step = float(np.abs(res.w - w0).max())
            if step < 1e-8:
                self.iterations.append(k + 1)
                return res
            w0 = w0 + 0.5 * (res.w - w0)
            lam_g0 = lam_g0 + 0.5 * (res.lam_g - lam_g0)
            lam_x0 = lam_x0 + 0.5 * (res.lam_x - lam_x0)
        raise AssertionError(f"RTI did not converge in {self.max_iter} iterations (last step {step:g})")


def test_solvers_agree_on_one_ocp():
    # IPOPT, fatrop (lifted OCP, the same problem) and converged RTI (Gauss-Newton SQP to its
    # fixed point, HPIPM at a tight tolerance) reach the same optimum of the same OCP.
    layout = ObstacleLayout(static=(StaticObstacle(position=(2.0, 0.3), radius=0.2),))
    sc = straight(1.0, layout)
    first = {}
    for solver in ("ipopt", "fatrop"):
        ctrl = NMPC(MODEL, sc.dt, solver=solver, nlp_tol=1e-6)
        res = simulate(sc, ctrl)
        assert res.ok and np.all(res.telemetry["solver_ok"] == 1.0)
        first[solver] = res.tau_cmd[::10]
    np.testing.assert_allclose(first["fatrop"], first["ipopt"], atol=1e-4)
    # Converged RTI costs many damped QPs per OCP: its first 3 OCPs (0.3 s of the same run).
    short = straight(0.3, layout)
    rti = NMPCRTI(MODEL, sc.dt, qp_tol=1e-10, qp_max_iter=200)
    rti.solver = conv = _ConvergedRTI(rti.solver)
    res = simulate(short, rti)
    assert res.ok and np.all(res.telemetry["solver_ok"] == 1.0)
    assert len(conv.iterations) == 3 and min(conv.iterations) > 1     # it did iterate
    np.testing.assert_allclose(res.tau_cmd[::10], first["ipopt"][:3], atol=1e-4)


def _encounter(kind: str, t0: float, duration: float):
    """A few seconds of sports-boundary-v1 around one encounter, the reference started at t0."""
    import dataclasses

    base = scenarios.make("sports-boundary-v1")
    course = dataclasses.replace(base.reference, time_offset=t0)
    static = tuple(o for o in base.obstacles.static if o.kind == kind)
    return base.replace(duration=duration, reference=course,
                        obstacles=ObstacleLayout(static=static))


def test_sports_boundary_marker_encounter_keeps_clearance_and_course():
    # The temporary marker sits 0.45 m inside the south side (a collision course): the USV must
    # pass 0.8 m outside the line and come back. With the 2 s horizon of the first round
    # (stage_periods=1) the same run ends 0.5 m behind, e_max 1.17 m.
    sc = _encounter("marker", 76.0, 15.0)
    res = simulate(sc, NMPC(MODEL, sc.dt), seed=1001)
    assert res.ok
    m = metrics.evaluate(res, sc)
    assert m["dmin"] >= sc.d_safe
    assert m["e_max"] < 1.05
    assert res.position_error[-1] < 0.2
    assert np.all(res.telemetry["solver_ok"] == 1.0)


# ---------------------------------------------------------------------------- README plug-in
def _readme_example() -> str:
    text = README.read_text()
    m = re.search(r"<!-- plug-in-optimal-example -->\s*```python\n(.*?)```", text, re.S)
    assert m, "controllers/README.md lost its plug-in optimal-controller example"
    return m.group(1)


def test_readme_plugin_example_conforms_and_runs(tmp_path, monkeypatch):
    code = _readme_example()
    assert len(code.strip().splitlines()) < 40
    (tmp_path / "my_mpc.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    sys.modules.pop("my_mpc", None)
    summary = check_controller("my_mpc:CrossTrackMPC")
    assert summary["period_steps"] == 10
    import controllers

    sc = straight(8.0)
    res = simulate(sc, controllers.make("my_mpc:CrossTrackMPC", MODEL, sc.dt))
    assert res.ok and res.position_error[-1] < 0.02


# ---------------------------------------------------------------------------- compiled (slow)
@pytest.mark.slow
@pytest.mark.parametrize("cls,kw,lib", [
    (NMPCRTI, {}, "usvopt_rti_lin"),                        # HPIPM: linearisation compiled
    (NMPCRTI, {"qp_solver": "qrqp"}, "usvopt_rti"),         # qrqp: the whole step in C
    (NMPCRTI, {"qp_solver": "hpipm-direct"}, "usvopt_hpipm_direct"),  # blocks + post in C
    (NMPC, {}, "usvopt_ipopt"),
    (NMPC, {"solver": "fatrop"}, "usvopt_fatrop"),
])
def test_compiled_solvers_match_and_are_cached(tmp_path, monkeypatch, cls, kw, lib):
    monkeypatch.setenv("USVOPT_CACHE", str(tmp_path))
    sc = straight(3.0)
    plain = simulate(sc, cls(MODEL, sc.dt, **kw))
    comp = cls(MODEL, sc.dt, compile=True, **kw)
    assert comp.solver.compiled
    libs = sorted(tmp_path.glob(f"{lib}_*.so"))
    assert len(libs) == 1
    res = simulate(sc, comp)
    np.testing.assert_allclose(res.tau_cmd, plain.tau_cmd, atol=1e-6)
    mtime = libs[0].stat().st_mtime
    cls(MODEL, sc.dt, compile=True, **kw)  # reuses the cached library
    assert libs[0].stat().st_mtime == mtime and len(list(tmp_path.glob("*.so"))) == 1
