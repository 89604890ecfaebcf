"""Named-parameter model, SymPy/LaTeX export, linearisation and the inspect CLI."""

import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from usvopt import inspect as ins
from usvopt.errordyn import ErrorDynamics
from usvopt.model import VesselModel
from usvopt.params import DAMPING_FIELDS, PARAM_NAMES, SET_A, SET_B, VesselParams

SETS = pytest.mark.parametrize("params", [SET_A, SET_B], ids=["setA", "setB"])


def _states(rng, n=30):
    return rng.uniform([-5, -5, -4, -0.8, -0.5, -0.6], [5, 5, 4, 0.8, 0.5, 0.6], (n, 6))


# ---------------------------------------------------------------------- named parameters
def test_parameter_vector_round_trip_and_names():
    assert len(PARAM_NAMES) == 23 and PARAM_NAMES[:4] == ("m", "Iz", "xg", "X_udot")
    assert VesselParams.from_vector(SET_A.vector()) == SET_A
    p = VesselModel(symbolic="SX").p
    assert [str(p[i]) for i in range(p.numel())] == list(PARAM_NAMES)
    with pytest.raises(ValueError, match="23 entries"):
        VesselParams.from_vector(np.ones(5))
    with pytest.raises(ValueError, match="symbolic"):
        VesselModel(symbolic="DM")


@SETS
@pytest.mark.parametrize("kind", ["SX", "MX"])
def test_named_model_equals_numeric_to_machine_precision(params, kind):
    num = VesselModel(params)
    sym = VesselModel(params, symbolic=kind)
    ed_n, ed_s = ErrorDynamics(num), ErrorDynamics(sym)
    pv = sym.p_values
    rng = np.random.default_rng(3)
    for x in _states(rng):
        tau, delta, vc = rng.uniform(-2, 2, 3), rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.2, 0.2, 2)
        ref = [rng.uniform(-1, 1, 3) for _ in range(3)]
        a = rng.uniform(-1, 1, 3)
        # C, D, M and R are the same operations on the same numbers: bit for bit.
        np.testing.assert_array_equal(np.asarray(num.C(x[3:])), np.asarray(sym.C(x[3:], pv)))
        np.testing.assert_array_equal(np.asarray(num.D(x[3:])), np.asarray(sym.D(x[3:], pv)))
        # M^-1 is LAPACK's in the numeric model, the closed form in the symbolic one: rounding.
        pairs = [
            (num.f(x, tau, delta), sym.f(x, tau, delta, pv)),
            (num.f_current(x, tau, delta, vc), sym.f_current(x, tau, delta, vc, pv)),
            (ed_n.fe(x, *ref), ed_s.fe(x, *ref, pv)),
            (ed_n.Ge(x, *ref), ed_s.Ge(x, *ref, pv)),
            (ed_n.tau_from_accel(x, *ref, a), ed_s.tau_from_accel(x, *ref, pv, a)),
        ]
        for got_n, got_s in pairs:
            gn, gs = np.asarray(got_n), np.asarray(got_s)
            np.testing.assert_allclose(gs, gn, rtol=1e-13, atol=1e-15 * max(1.0, np.abs(gn).max()))
    np.testing.assert_array_equal(np.asarray(sym.M(pv)), num.M_num)
    minv = np.asarray(ca.Function("mi", [sym.p], [sym.Minv_mat])(pv))
    np.testing.assert_allclose(minv, num.Minv_num, rtol=4 * np.finfo(float).eps, atol=0)


def test_named_model_at_other_values_is_that_parameter_set():
    """The numeric sets are values of p: any p gives the model of VesselParams.from_vector(p)."""
    other = SET_B.scaled({k: 1.3 for k in DAMPING_FIELDS}).replace(m=30.0, xg=0.1)
    sym = VesselModel(symbolic="SX")
    num = VesselModel(other)
    rng = np.random.default_rng(5)
    for x in _states(rng, 10):
        tau = rng.uniform(-2, 2, 3)
        np.testing.assert_allclose(np.asarray(sym.f(x, tau, 0, other.vector())),
                                   np.asarray(num.f(x, tau, 0)), rtol=1e-13, atol=1e-15)
    rk_s, rk_n = sym.rk4_step(0.1, 2), num.rk4_step(0.1, 2)
    x = _states(rng, 1)[0]
    np.testing.assert_allclose(np.asarray(rk_s(x, [1, 0, 0.1], 0, 0, other.vector())),
                               np.asarray(rk_n(x, [1, 0, 0.1], 0, 0)), rtol=1e-13, atol=1e-15)


def test_parameter_jacobian_is_available():
    """An estimator can differentiate with respect to the coefficients: df/dX_u is nu_dot's u/m11."""
    sym = VesselModel(symbolic="SX")
    x, tau = ca.SX.sym("x", 6), ca.SX.sym("tau", 3)
    J = ca.Function("J", [x, tau, sym.p], [ca.jacobian(sym.f_expr(x, tau), sym.p)])
    xv = np.array([0, 0, 0, 0.4, 0.1, 0.05])
    got = np.asarray(J(xv, [0, 0, 0], sym.p_values))
    m11 = SET_B.m - SET_B.X_udot
    assert got[3, PARAM_NAMES.index("X_u")] == pytest.approx(0.4 / m11, rel=1e-12)
    assert got[3, PARAM_NAMES.index("X_uuu")] == pytest.approx(0.4**3 / m11, rel=1e-12)


# ---------------------------------------------------------------------- SymPy and LaTeX
# SymPy is the optional extra ``inspect``: only these tests need it.
@pytest.fixture
def sympy():
    return pytest.importorskip("sympy")


def test_to_sympy_evaluates_like_casadi(sympy):
    exprs, symbols = ins.named_expressions(SET_A)
    flat = [s[i] for s in symbols for i in range(s.numel())]
    names = [str(s) for s in flat]
    rng = np.random.default_rng(7)
    for key, e in exprs.items():
        mat = ins.to_sympy(e, symbols)
        fun = ca.Function("f", [ca.vertcat(*flat)], [e])
        lam = sympy.lambdify([sympy.Symbol(n) for n in names], mat, "numpy")
        for _ in range(5):
            vals = rng.uniform(-1, 1, len(flat))
            vals[: len(PARAM_NAMES)] = SET_A.vector() * rng.uniform(0.9, 1.1, len(PARAM_NAMES))
            np.testing.assert_allclose(np.asarray(lam(*vals), dtype=float), np.asarray(fun(vals)),
                                       rtol=1e-11, atol=1e-12, err_msg=key)


def test_to_sympy_rejects_unknown_operations(sympy):
    x = ca.SX.sym("x")
    with pytest.raises(ValueError, match="no SymPy counterpart"):
        ins.to_sympy(ca.erf(x), [x])


def test_latex_document_round_trips(sympy):
    """No TeX engine and no antlr4 (sympy.parsing.latex) here: the check is that each printed
    expression is SymPy's LaTeX of an expression that survives the srepr round trip unchanged
    and that the document is well formed."""
    exprs, symbols = ins.named_expressions()
    doc = ins.latex_document()
    assert doc.startswith(r"\documentclass") and doc.rstrip().endswith(r"\end{document}")
    assert doc.count("{") == doc.count("}") and doc.count(r"\[") == doc.count(r"\]") == len(exprs)
    for name in ("X_{\\dot{u}}", "Y_{|v|v}", "N_{|r|r}", "I_{z}", r"\psi"):
        assert name in doc
    names = {sympy.Symbol(str(s[i])): ins._latex_name(str(s[i]))
             for s in symbols for i in range(s.numel())}
    for e in exprs.values():
        mat = ins.to_sympy(e, symbols)
        back = sympy.sympify(sympy.srepr(mat))
        assert back == mat
        assert sympy.latex(back, symbol_names=names, mat_delim="(") in doc


def test_named_expressions_show_the_physics(sympy):
    exprs, symbols = ins.named_expressions()
    m = ins.to_sympy(exprs["M"], symbols)
    S = sympy.Symbol
    assert sympy.simplify(m[0, 0] - (S("m") - S("X_udot"))) == 0
    d = ins.to_sympy(exprs["D(nu)"], symbols)
    assert sympy.simplify(d[1, 1] + S("Y_v") + S("Y_vv") * sympy.Abs(S("v")) + S("Y_rv") * sympy.Abs(S("r"))) == 0


# ---------------------------------------------------------------------- linearisation
def _fd(fun, x0, h=1e-6):
    cols = []
    for j in range(len(x0)):
        e = np.zeros(len(x0))
        e[j] = h
        cols.append((fun(x0 + e) - fun(x0 - e)) / (2 * h))
    return np.column_stack(cols)


# At v = r = 0, |v| v and |r| v have a kink in their second derivative, so the central
# differences' error there is O(h), not O(h^2): a looser tolerance at that point.
@pytest.mark.parametrize("point, atol", [("u=0.3", 1e-5), ("u=0.4,v=0.05,r=0.1,psi=0.7", 1e-8)])
def test_jacobians_match_finite_differences(point, atol):
    model = VesselModel()
    x0 = ins.parse_point(point)
    ol = ins.linearise_open_loop(model, x0)
    tau0 = ol["tau0"]
    f = lambda x: np.asarray(model.f(x, tau0, 0)).ravel()  # noqa: E731
    np.testing.assert_allclose(ol["A"], _fd(f, x0), rtol=1e-6, atol=atol)
    g = lambda t: np.asarray(model.f(x0, t, 0)).ravel()  # noqa: E731
    np.testing.assert_allclose(ol["B"], _fd(g, tau0), rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(ol["x_dot"][3:], 0, atol=1e-14)  # the trim holds nu

    er = ins.linearise_error_dynamics(model, x0)
    ed = ErrorDynamics(model)
    eta_d, eta_d_dot, eta_d_ddot = ins.reference_at(model, x0)

    def err_rhs(z):
        x = np.asarray(ins.state_of_error(model, ca.DM(z), ca.DM(eta_d), ca.DM(eta_d_dot))).ravel()
        fe = np.asarray(ed.fe(x, eta_d, eta_d_dot, eta_d_ddot)).ravel()
        Ge = np.asarray(ed.Ge(x, eta_d, eta_d_dot, eta_d_ddot))
        return np.concatenate([z[3:], fe + Ge @ tau0])

    np.testing.assert_allclose(er["A_e"], _fd(err_rhs, np.zeros(6)), rtol=1e-6, atol=atol)
    np.testing.assert_allclose(er["z_dot"], 0, atol=1e-14)  # the steady motion is on its reference


def test_steady_motion_reference_is_followed_under_the_trim():
    model = VesselModel()
    x0 = ins.parse_point("x=1,y=-2,psi=0.5,u=0.3,v=0.04,r=0.08")
    ref = ins.SteadyMotion(x0=tuple(x0))
    tau0 = ins.trim_force(model, x0)
    step = model.rk4_step(0.01, 1)
    x = x0.copy()
    for _ in range(1000):
        x = np.asarray(step(x, tau0, 0, 0)).ravel()
    s = ref.sample(10.0)
    np.testing.assert_allclose(x[:2], s.eta[0, :2], atol=1e-8)
    assert ins.wrap(x[2] - s.eta[0, 2]) == pytest.approx(0, abs=1e-8)
    R = np.asarray(model.R(x[2]))
    np.testing.assert_allclose(R @ x[3:], s.eta_dot[0], atol=1e-8)


def test_open_loop_eigenvalues_of_a_decoupled_surge():
    """At rest the surge mode is -d11(0)/m11 = X_u / (m - X_udot)."""
    ol = ins.linearise_open_loop(VesselModel(), np.zeros(6))
    assert np.min(np.abs(ol["eig_nu"] - SET_B.X_u / (SET_B.m - SET_B.X_udot))) < 1e-12


# ---------------------------------------------------------------------- CLI
def test_cli_symbols_and_at(capsys):
    assert ins.main(["--symbols"]) == 0
    out = capsys.readouterr().out
    for needle in ("X_udot", "Y_vv", "(m-Y_vdot)", "f_e =", "tau(a) ="):
        assert needle in out
    assert ins.main(["--at", "u=0.3,v=0,r=0"]) == 0
    out = capsys.readouterr().out
    assert "Trim force" in out and "eigenvalues of A_e" in out and "-0.1203" in out


@pytest.mark.parametrize("argv, needle", [
    (["--bogus"], "unrecognized arguments"),
    (["--params", "C"], "invalid choice"),
    (["--at", "w=1"], "name in x, y, psi, u, v, r"),
    (["--at", "u=fast"], "u must be a number"),
    (["--at", "u=1,u=2"], "u given twice"),
    (["--at", "u=nan"], "u must be finite"),
])
def test_cli_bad_flags_exit_2_with_one_line(argv, needle, capsys):
    with pytest.raises(SystemExit) as exc:
        rc = ins.main(argv)
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_cli_latex(tmp_path, capsys, sympy):
    target = tmp_path / "m.tex"
    assert ins.main(["--latex", str(target)]) == 0
    assert target.read_text().startswith(r"\documentclass")
    assert "wrote" in capsys.readouterr().out


def test_cli_unwritable_latex_exits_2(tmp_path, capsys, sympy):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert ins.main(["--latex", str(blocker / "sub" / "m.tex")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: cannot write") and err.count("\n") == 1


def test_cli_latex_without_sympy_exits_2(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(ins, "_sympy", lambda: None)
    assert ins.main(["--latex", str(tmp_path / "m.tex")]) == 2
    err = capsys.readouterr().err
    assert "needs sympy" in err and "usvopt[inspect]" in err and err.count("\n") == 1


def test_usvopt_never_imports_controllers():
    code = ("import sys, usvopt.inspect, usvopt.model, usvopt.errordyn; "
            "assert not any(m == 'controllers' or m.startswith('controllers.') for m in sys.modules)")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=str(__import__("pathlib").Path(__file__).parents[2]))
