"""RTISolver(qp_solver="hpipm-direct"): HPIPM through its C API, against CasADi's interface.

The direct binding boxes only the controls and the initial state and hands HPIPM the QP
itself; CasADi's interface boxes every variable (infinite bounds -> its ``inf``, 1e8). At a
tight tolerance both reach the QP's optimum. With the default inf = 1e8 CasADi's HPIPM does
not get below a complementarity of 1e-10 on QPs with active clearance rows (it stops at the
iteration cap 0.3-0.5 away from the optimum), so the reference runs with inf = 1e4, and the
QPs with active clearances are also checked against an active-set solver (qpOASES).
All uncompiled (the Functions run in CasADi's virtual machine).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from benchmarks.studies.rti_qp_timing import record_solves
from controllers import ocp as O
from controllers.nmpc import NMPCRTI, NMPCRTIParams
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.obstacles import StaticObstacle
from usvopt.reference import WavePath
from usvopt.scenarios import ObstacleLayout
from usvopt.simulate import simulate

MODEL = VesselModel()
TOL = 1e-10  # HPIPM's complementarity tolerance of the comparisons
REF_OPTS = {"inf": 1e4}  # CasADi's interface: see the module docstring


def _pair(ocp):
    ref = O.RTISolver(ocp, qp_solver="hpipm", qp_tol=TOL, qp_max_iter=100, qp_options=REF_OPTS)
    new = O.RTISolver(ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100)
    return ref, new


@pytest.fixture(scope="module")
def boundary():
    """10 s of sports-boundary-v1 (trial 0 of seed 1001) under hpipm-direct."""
    sc = scenarios.make("sports-boundary-v1", duration=10.0)
    ctrl = NMPCRTI(MODEL, sc.dt, qp_solver="hpipm-direct", compile=False)
    res, rec = record_solves(sc, ctrl, trial=sc.draw(1001, 0))
    return ctrl, res, rec


@pytest.fixture(scope="module")
def buoy():
    """A buoy 5 cm off a straight course: clearance rows and slacks active on most steps."""
    sc = scenarios.make(
        "wave-v1", reference=WavePath(speed=0.3, amplitude=0.0), disturbance=None,
        duration=8.0, initial_error={"position": (-0.3, 0.4), "heading": 0.2},
        obstacles=ObstacleLayout(static=(StaticObstacle(position=(1.5, 0.05), radius=0.2),)))
    ctrl = NMPCRTI(MODEL, sc.dt, qp_solver="hpipm-direct", compile=False)
    res, rec = record_solves(sc, ctrl)
    return ctrl, res, rec


def test_closed_loop_runs_without_failed_qps(boundary, buoy):
    for ctrl, res, rec in (boundary, buoy):
        assert ctrl.ocp.lifted and ctrl.solver._direct is not None
        assert res.ok and len(rec) > 50
        assert np.all(res.telemetry["solver_ok"] == 1.0)
        assert np.all(res.telemetry["solver_status"] == 0.0)
    assert np.sum(buoy[1].telemetry["apf_active"]) > 40  # the clearance binds


def test_matches_casadi_hpipm_step(boundary):
    ctrl, _, rec = boundary
    ref, new = _pair(ctrl.ocp)
    obs, init = ctrl.ocp.obs_rows, new._direct._init_rows
    for args in rec[::5]:
        a, b = ref.solve(*args), new.solve(*args)
        assert a.ok and b.ok
        np.testing.assert_allclose(b.w, a.w, atol=2e-5)
        np.testing.assert_allclose(b.lam_g[obs], a.lam_g[obs], atol=1e-6)
        # Initial rows: CasADi's general equality rows, here the stage-0 state box.
        np.testing.assert_allclose(b.lam_g[init], a.lam_g[init], atol=1e-3, rtol=1e-4)
        np.testing.assert_allclose(b.lam_x, a.lam_x, atol=1e-2, rtol=1e-5)
        assert b.cost == pytest.approx(a.cost, rel=1e-12)
        assert new.infeas == pytest.approx(ref.infeas, abs=1e-12)


def test_active_clearances_match_and_reach_the_qp_optimum(buoy):
    ctrl, _, rec = buoy
    ocp = ctrl.ocp
    ref, new = _pair(ocp)
    # x_0 eliminated from HPIPM's QP (its step folded into stage 0): the same QP.
    elim = O.RTISolver(ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100,
                       qp_options={"eliminate_x0": True})
    assert elim._direct.nxh[0] == 0
    init = new._direct._init_rows
    obs = ocp.obs_rows
    lin = ref._lin
    gt = None
    n_active = 0
    for args in rec[2::6]:
        a, b = ref.solve(*args), new.solve(*args)
        assert a.ok and b.ok
        # Clearance multipliers: same sign and value (up to 3000 = l1 x stage length).
        big = np.abs(a.lam_g[obs]) > 1.0
        n_active += int(np.sum(big))
        assert np.all(np.sign(b.lam_g[obs][big]) == np.sign(a.lam_g[obs][big]))
        assert np.all(b.lam_g[obs] <= 1e-6)  # lbg <= g: only the lower side can bind
        np.testing.assert_allclose(b.lam_g[obs], a.lam_g[obs], atol=2.0)
        np.testing.assert_allclose(b.w, a.w, atol=2e-3)
        # The QP's optimum by an active-set method.
        w0, _, _, p, lbw, ubw = args
        H, g, gv, A, _ = lin(w0, p)
        if gt is None:
            gt = ca.conic("gt", "qpoases", {"h": H.sparsity(), "a": A.sparsity()},
                          {"printLevel": "none", "error_on_fail": False})
        sol = gt(h=H, g=g, a=A, lba=ocp.lbg - gv, uba=ocp.ubg - gv, lbx=lbw - w0,
                 ubx=ubw - w0)
        assert gt.stats()["success"]
        dw = np.asarray(sol["x"]).ravel()
        np.testing.assert_allclose(b.w - w0, dw, atol=5e-4)
        np.testing.assert_allclose(b.lam_g[obs], np.asarray(sol["lam_a"]).ravel()[obs],
                                   atol=0.5)
        c = elim.solve(*args)
        assert c.ok
        np.testing.assert_allclose(c.w - w0, dw, atol=5e-3)
        np.testing.assert_allclose(c.lam_g[obs], b.lam_g[obs], atol=2.0)
        np.testing.assert_allclose(c.lam_g[init], b.lam_g[init], atol=5.0, rtol=1e-2)
    assert n_active >= 10


def test_gap_multipliers(boundary):
    # By default HPIPM skips them in SPEED_ABS (zeros, as CasADi's interface returns them);
    # with dual_eq the whole multiplier vector satisfies the QP's stationarity.
    ctrl, _, rec = boundary
    ocp = ctrl.ocp
    ref = O.RTISolver(ocp, qp_solver="hpipm", qp_tol=TOL, qp_max_iter=100, qp_options=REF_OPTS)
    plain = O.RTISolver(ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100)
    dual = O.RTISolver(ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100,
                       qp_options={"dual_eq": True})
    gap = np.concatenate(dual._direct._gap_rows[:ocp.N])
    for args in rec[3::25]:
        a, b, c = ref.solve(*args), plain.solve(*args), dual.solve(*args)
        np.testing.assert_array_equal(b.lam_g[gap], 0.0)
        np.testing.assert_array_equal(a.lam_g[gap], 0.0)
        np.testing.assert_allclose(c.w, b.w, atol=1e-12)
        w0, _, _, p, _, _ = args
        H, g, _, A, _ = (np.asarray(ca.DM(v).full()) for v in ref._lin(w0, p))
        stat = H @ (c.w - w0) + g.ravel() + A.T @ c.lam_g + c.lam_x
        assert np.max(np.abs(stat)) < 1e-4 * max(1.0, np.max(np.abs(c.lam_g)))


def test_iteration_cap_failure_is_reported():
    sc = scenarios.make("sports-boundary-v1", duration=1.0)
    ctrl = NMPCRTI(MODEL, sc.dt, qp_solver="hpipm-direct", qp_max_iter=1, compile=False)
    res = simulate(sc, ctrl, trial=sc.draw(1001, 0))
    assert res.ok  # fallback, never raises
    assert np.any(res.telemetry["solver_status"] == O.STATUS_CODES["qp_fail"])
    assert ctrl.solver._direct.status == 1  # HPIPM: iteration cap


def test_choice_is_validated_and_needs_the_lifted_ocp():
    with pytest.raises(ValueError, match="'hpipm-direct'"):
        NMPCRTI(MODEL, 0.01, qp_solver="hpipm-fast")
    ocp = O.TrackingOCP(MODEL, horizon=5, lift_inputs=False)
    with pytest.raises(ValueError, match="lift_inputs=True"):
        O.RTISolver(ocp, qp_solver="hpipm-direct")
    assert O.MPCParams(solver="rti", qp_solver="hpipm-direct").qp_solver == "hpipm-direct"
    assert O.MPCParams().qp_solver == "hpipm"  # the default is unchanged


# ------------------------------------------------------------------ other HPIPM builds
@pytest.fixture(scope="module")
def haswell():
    """acados's HPIPM with its AVX2/FMA BLASFEO (``python -m benchmarks.tools.get_hpipm``: fetched
    into the cache once, then reused); skipped where it cannot be fetched or run."""
    from benchmarks.tools import get_hpipm

    try:
        return str(get_hpipm.fetch(get_hpipm.default_dest()))
    except get_hpipm.FetchError as exc:
        pytest.skip(str(exc))


def test_haswell_build_solves_the_same_qps(boundary, buoy, haswell):
    from controllers.ocp.hpipm_direct import hpipm_library

    assert hpipm_library(haswell).acados_abi and not hpipm_library(None).acados_abi
    for ctrl, _, rec in (boundary, buoy):
        generic = O.RTISolver(ctrl.ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100)
        fast = O.RTISolver(ctrl.ocp, qp_solver="hpipm-direct", qp_tol=TOL, qp_max_iter=100,
                           qp_options={"library": haswell})
        assert fast._direct.library == haswell
        for args in rec[1::7]:
            a, b = generic.solve(*args), fast.solve(*args)
            assert a.ok and b.ok
            # Another HPIPM release and other floating-point kernels (FMA, blocking): the
            # same QP optimum to 5e-4, the tolerance to which the binding is checked against
            # qpOASES's optimum above (seen: up to 7e-5 here).
            np.testing.assert_allclose(b.w, a.w, atol=5e-4)
            np.testing.assert_allclose(b.lam_g[ctrl.ocp.obs_rows], a.lam_g[ctrl.ocp.obs_rows],
                                       rtol=1e-3, atol=1e-2)  # multipliers up to 3000
            assert fast._direct.status == 0 and generic._direct.status == 0  # converged


def test_haswell_build_in_the_closed_loop(haswell):
    sc = scenarios.make("sports-boundary-v1", duration=10.0)
    runs = [simulate(sc, NMPCRTI(MODEL, sc.dt, qp_solver="hpipm-direct", hpipm_lib=lib,
                                 compile=False),
                     trial=sc.draw(1001, 0)) for lib in (None, haswell)]
    for res in runs:
        assert np.all(res.telemetry["solver_ok"] == 1.0)
    # SPEED_ABS stops on complementarity alone (qp_tol 1e-4), and the two releases take
    # different iterations there: the steps differ by ~1e-3, the 10 s paths by < 1 mm.
    np.testing.assert_allclose(runs[1].x, runs[0].x, atol=3e-3)


def test_hpipm_lib_is_validated(tmp_path):
    with pytest.raises(ValueError, match=r"hpipm_lib applies to qp_solver='hpipm-direct' only"):
        NMPCRTIParams(qp_solver="hpipm", hpipm_lib=str(tmp_path))
    with pytest.raises(ValueError, match=r"hpipm_lib must be a folder holding libhpipm.so and "
                                         r"libblasfeo.so; got '.*nothing-here'"):
        NMPCRTIParams(qp_solver="hpipm-direct", hpipm_lib=str(tmp_path / "nothing-here"))
    from controllers.ocp.hpipm_direct import hpipm_library

    with pytest.raises(ValueError, match="a folder holding libhpipm.so"):
        hpipm_library(str(tmp_path))


def test_get_hpipm_refuses_a_cpu_without_avx2(monkeypatch, tmp_path, capsys):
    from benchmarks.tools import get_hpipm

    monkeypatch.setattr(get_hpipm.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(get_hpipm.Path, "read_text",
                        lambda self, *a, **k: "flags : fpu sse2 avx fma\n")
    assert get_hpipm.main(["--dest", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["get_hpipm: the build needs AVX2 and FMA; this CPU lacks avx2"]
    assert not (tmp_path / "out").exists()


def test_another_build_loaded_first_leaves_casadis_hpipm_alone(haswell):
    # In a fresh process (a mix-up would be a segmentation fault): the fetched build first,
    # then CasADi's conic("hpipm"), then both again.
    import subprocess
    import sys

    code = f"""
from controllers.ocp.hpipm_direct import hpipm_library
hpipm_library({haswell!r})
from usvopt import scenarios
from usvopt.model import VesselModel
from usvopt.simulate import simulate
from controllers.nmpc import NMPCRTI
sc = scenarios.make("sports-boundary-v1", duration=1.0)
for kw in ({{}}, {{"qp_solver": "hpipm-direct", "hpipm_lib": {haswell!r}}}):
    res = simulate(sc, NMPCRTI(VesselModel(), sc.dt, compile=False, **kw), trial=sc.draw(1001, 0))
    assert (res.telemetry["solver_ok"] == 1.0).all()
print("ok")
"""
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.stdout.strip() == "ok"


def test_a_build_under_casadis_sonames_is_refused(tmp_path):
    import shutil
    from pathlib import Path

    from controllers.ocp.hpipm_direct import hpipm_library

    src = Path(ca.__file__).resolve().parent
    for lib in ("libhpipm.so", "libblasfeo.so"):
        shutil.copy(src / lib, tmp_path / lib)
    with pytest.raises(ValueError, match=r"soname libblasfeo.so.0, libhpipm.so is also "
                                         r"CasADi's .* python -m benchmarks\.(tools\.)?get_hpipm"):
        hpipm_library(str(tmp_path))
