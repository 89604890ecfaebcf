"""Closed-loop linearisation of the registered trackers: poles and force per unit of sensor noise.

    python -m controllers.analysis --controller aptsmc          # one tracker
    python -m controllers.analysis --controller all --markdown  # every tracker, a Markdown table
    python -m usvopt.inspect --controller all --at u=0.3        # the same from the model's CLI

Every tracker is, to first order around a settled motion, a state feedback
``tau = tau0 + K (x_meas - x0)``: K = dtau/dx_meas [(3, 6)] is what this module measures, at
the operating point x0 (default u = 0.3 m/s, v = r = 0, psi = 0) with the vessel exactly on
the reference of that steady motion (:class:`usvopt.inspect.SteadyMotion`, x1 = x2 = 0, so
s = 0 for every sliding surface). Two ways, named per row:

``AD``
    CasADi AD through the controller's own law Function (the sliding-mode family's ``law`` at
    its reset state: K_hat = K_init, FSMC's memory empty, i.e. a settled zero-error history;
    CTPD's law). ``AD (limit)``: where AD meets inf * 0 at the exact point (APTSMC's
    sig^(1+k1)(x1) has an infinite second derivative at 0, multiplied by x2 = 0 in zeta_dot),
    the limit of the AD Jacobian from x0 + eps. ``secant``: where that limit does not exist
    (NFTSMC's sig^(2-g2)(x2) has an infinite slope at x2 = 0, 1 < g2 < 2), the law's secant
    gains over +- one noise std, the gain the noise actually meets. Every CasADi-law row also
    reports the secant force (``noise_secant``): for the laws that are nonlinear within the
    noise (APTSMC's fractional terms) it, not the small-signal K, predicts the measured RMS.
``FD``
    Central finite differences of ``step()`` on constructed observations, for controllers
    whose law is an optimisation or that keep state (NMPC, NMPC-RTI, GP-MPC, RL): for each
    perturbed component the controller is reset and stepped ``warmup`` periods along the
    reference first (the previous command fed back as ``tau_applied``), so the perturbed
    solve starts from the converged warm start; K is then the first control's sensitivity to
    the measured state around a converged solve (the MPC's first-step feedback law; for
    NMPC-RTI that of its one SQP iteration from the converged plan, the RTI tangent
    predictor). Internal states are held (the RL policy's error integral, the MPC's previous
    command): K is the instantaneous feedback.

With K, the error dynamics z = [x1, x2] of the nominal model (usvopt/README.md, error
dynamics: x1_dot = x2, x2_dot = f_e + G_e tau) linearise to
``z_dot = (A_e + B_e K T) z`` (T = dx/dz, :func:`usvopt.inspect.closed_loop_error_jacobian`).
The table gives its eigenvalues (continuous poles, as if tau were updated continuously), the
spectral radius of the sampled loop (zero-order hold over the control period, exact for the
linearisation: < 1 is stable), the position and velocity gains diag(-A_cl) [1/s^2, 1/s] per
channel, and the force noise the law makes from the scene's white sensor noise,
RMS_i = sqrt(sum_j (K_ij std_j)^2) per channel [N, N, N m], split into the pose part
(x, y, psi) and the velocity part (u, v, r), beside the actuator limits. That is the
linearised share of the chattering ``benchmarks.smc_noise`` measures by Monte Carlo
(``results/smc_noise/README.md``); near the surface the sliding-mode laws' nonlinear terms
(F's |x|^(1-k1), xi's sig^(1-k2), the boundary layer) are taken at their slope at 0, so the
RMS here is the small-noise limit, not the measured RMS at 1 cm of noise.

The ``-apf`` rows are not analysed: without obstacles the APF layer passes the reference
through, so their linearisation is the tracker's own.

Why here and not in usvopt: the analysis needs the controllers, and imports flow
usvopt <- controllers <- benchmarks; ``python -m usvopt.inspect --controller`` reaches
:func:`inspect_cli` through its documented hook ``usvopt.inspect.CLOSED_LOOP_HOOK``.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.linalg import expm

from usvopt.inspect import (
    STATE_NAMES, SteadyMotion, closed_loop_error_jacobian, format_eigs, parse_point,
    reference_at, trim_force,
)
from usvopt.interface import Observation
from usvopt.model import VesselModel
from usvopt.obstacles import ObstacleSnapshot
from usvopt.params import SET_A, SET_B

from .registry import REGISTRY, make

__all__ = [
    "TRACKERS", "DEFAULT_POINT", "DEFAULT_SCENARIO", "ClosedLoop", "feedback_gain", "analyse",
    "analyse_all", "format_table", "inspect_cli", "main", "sampled_radius",
]

#: The registered trackers analysed by ``--controller all``, in this order.
TRACKERS = ("ctpd", "asmc", "nftsmc", "fsmc", "aptsmc", "nmpc", "nmpc-rti", "gpmpc", "rl")

#: Default operating point [x, y, psi, u, v, r]: the scenes' cruise speed, straight ahead.
DEFAULT_POINT = (0.0, 0.0, 0.0, 0.3, 0.0, 0.0)

#: The scene whose sensor noise and actuator limits the table uses.
DEFAULT_SCENARIO = "sports-boundary-v1"

#: Finite-difference steps per measured component [m, m, rad, m/s, m/s, rad/s].
FD_STEP = (1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3)

#: Warm-up periods before each perturbed step of an FD row.
FD_WARMUP = 20


@dataclass
class ClosedLoop:
    """One tracker's closed-loop linearisation (see the module docstring).

    Attributes
    ----------
    name : str
    method : {"AD", "FD"}
    period : float
        Control period [s].
    x0 : ndarray (6,)
    tau0 : ndarray (3,)
        The law's force at the operating point [N, N, N m] (the trim for an exact-model law).
    K : ndarray (3, 6)
        dtau / dx_meas [N/m, N/m, N/rad, N s/m, ...].
    A_cl : ndarray (6, 6)
        Closed-loop error-dynamics matrix in z = [x1, x2].
    poles : ndarray (6,)
        Its eigenvalues [1/s].
    radius : float
        Spectral radius of the sampled loop (zero-order hold over ``period``).
    kp, kd : ndarray (3,)
        Position gain diag(-A_cl[x2, x1]) [1/s^2] and velocity gain diag(-A_cl[x2, x2]) [1/s].
    noise_std : ndarray (6,)
        The scene's sensor-noise std [m, m, rad, m/s, m/s, rad/s].
    noise_pose, noise_vel, noise_force : ndarray (3,)
        Force RMS from the pose noise, the velocity noise, both [N, N, N m].
    tau_max : ndarray (3,)
        The scene's actuator limits [N, N, N m].
    note : str
    noise_secant : ndarray (3,) or None
        Force RMS with the law's secant gains over +- one noise std (CasADi-law rows).
    """

    name: str
    method: str
    period: float
    x0: np.ndarray
    tau0: np.ndarray
    K: np.ndarray
    A_cl: np.ndarray
    poles: np.ndarray
    radius: float
    kp: np.ndarray
    kd: np.ndarray
    noise_std: np.ndarray
    noise_pose: np.ndarray
    noise_vel: np.ndarray
    noise_force: np.ndarray
    tau_max: np.ndarray
    note: str = ""
    noise_secant: np.ndarray | None = None
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-able summary."""
        out = {}
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                v = ([[c.real, c.imag] for c in v] if np.iscomplexobj(v) else v.tolist())
            out[k] = v
        return out


# ---------------------------------------------------------------------- the gain K
def _casadi_law(ctrl, tau_max: np.ndarray):
    """``x -> tau`` as a CasADi callable on SX, if the controller's law is a CasADi Function."""
    law = getattr(ctrl, "law", None)
    if isinstance(law, ca.Function) and hasattr(ctrl, "K_hat"):
        # The sliding-mode family (controllers.smc.SMCController): tau is the first output.
        ctrl.reset()
        state = (ca.DM(tau_max), ca.DM(ctrl.K_hat), *[ca.DM(a) for a in ctrl._extra_args()])
        return lambda x, ed, edd, eddd: law(x, ed, edd, eddd, *state)[0]
    fast = getattr(ctrl, "_law", None)
    fun = getattr(fast, "fun", None)
    if isinstance(fun, ca.Function) and fun.n_in() == 4 and fun.n_out() == 1:
        # A stateless law (x, eta_d, eta_d_dot, eta_d_ddot) -> tau (CTPD).
        return lambda x, ed, edd, eddd: fun(x, ed, edd, eddd)
    return None


def _observation(t, x, ref, sample, tau_applied, tau_max) -> Observation:
    empty = ObstacleSnapshot(p=np.zeros((0, 2)), v=np.zeros((0, 2)), radius=np.zeros(0))
    return Observation(t=float(t), x=np.asarray(x, float), eta_d=sample[0], eta_d_dot=sample[1],
                       eta_d_ddot=sample[2], reference=ref, obstacles=empty,
                       tau_applied=np.asarray(tau_applied, float), tau_max=np.asarray(tau_max, float))


def _fd_gain(ctrl, x0, tau_max, *, warmup: int, steps) -> tuple[np.ndarray, np.ndarray]:
    period = ctrl.period_steps * getattr(ctrl, "dt", 0.01)
    n = warmup + 1
    # The steady motion reaches x0 at the last (perturbed) step: the warm-up runs before it.
    ref = SteadyMotion(x0=tuple(x0), time_offset=-(n - 1) * period)
    smp = ref.sample(np.arange(n) * period)
    nu0 = np.asarray(x0, float)[3:6]

    def run(dx):
        ctrl.reset(seed=0)
        tau_prev = np.zeros(3)
        for k in range(n):
            x = np.concatenate([smp.eta[k], nu0])
            if k == n - 1:
                x = x + dx
            cmd = ctrl.step(_observation(smp.t[k], x, ref, (smp.eta[k], smp.eta_dot[k], smp.eta_ddot[k]),
                                         tau_prev, tau_max))
            tau_prev = np.clip(np.asarray(cmd.tau, float), -tau_max, tau_max)
        return np.asarray(cmd.tau, float).copy()

    tau0 = run(np.zeros(6))
    K = np.zeros((3, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = steps[j]
        K[:, j] = (run(e) - run(-e)) / (2.0 * steps[j])
    return tau0, K


def _law_at(law, model: VesselModel, x0):
    """Function x -> (tau, dtau/dx) of the law on the steady-motion reference through x0."""
    x = ca.SX.sym("x", 6)
    tau = law(x, *(ca.DM(v) for v in reference_at(model, x0)))
    return ca.Function("gain", [x], [tau, ca.jacobian(tau, x)])


def _secant(F, x0, steps) -> np.ndarray:
    cols = []
    for j, h in enumerate(steps):
        h = float(h) if h > 0 else 1e-3
        e = np.zeros(6)
        e[j] = h
        cols.append((np.asarray(F(x0 + e)[0]) - np.asarray(F(x0 - e)[0])).ravel() / (2.0 * h))
    return np.column_stack(cols)


def feedback_gain(ctrl, x0, tau_max, *, warmup: int = FD_WARMUP, fd: bool = False,
                  steps=FD_STEP, secant_steps=None) -> tuple[np.ndarray, np.ndarray, str, np.ndarray | None]:
    """(tau0, K = dtau/dx_meas, method, K_secant) of a controller at the steady motion through x0.

    Method ``"AD"``: CasADi AD through the controller's law at the exact operating point.
    Where AD meets inf * 0 there (a term such as sig^(1+k)(x1), whose second derivative is
    infinite at 0, times x2 = 0), K is the limit of the AD Jacobian at x0 + eps (eps = 1e-12
    in every component, accepted when it agrees with eps = 1e-10 to 1e-2: such terms converge
    as eps^k, slowly): ``"AD (limit)"``.
    Where it does not converge the law has no derivative at s = 0 (NFTSMC's sig^(2-g2)(x2) has
    an infinite slope at x2 = 0) and K is the secant gain: ``"secant"``. K_secant is the secant
    gain of the law over +- ``secant_steps`` per component (the noise std: the gain the noise
    meets), for every CasADi law (None for FD rows). ``"FD"``: central differences of
    ``step()`` (steps ``steps``) for laws that are not a CasADi Function (``fd=True`` forces
    it; the tests cross-check).
    """
    x0 = np.asarray(x0, float)
    tau_max = np.asarray(tau_max, float)
    law = None if fd else _casadi_law(ctrl, tau_max)
    if law is None:
        tau0, K = _fd_gain(ctrl, x0, tau_max, warmup=warmup, steps=steps)
        return tau0, K, "FD", None
    F = _law_at(law, ctrl.model, x0)
    t0, K = (np.asarray(v) for v in F(x0))
    K_sec = _secant(F, x0, secant_steps if secant_steps is not None else steps)
    method = "AD"
    if not np.all(np.isfinite(K)):
        K1, K2 = (np.asarray(F(x0 + eps)[1]) for eps in (1e-12, 1e-10))
        if np.all(np.isfinite(K1)) and np.allclose(K1, K2, rtol=1e-2, atol=1e-9 * np.max(np.abs(K1))):
            K = np.where(np.isfinite(K), K, K1)
            method = "AD (limit)"
        else:
            K = K_sec
            method = "secant"
    return t0.ravel(), K, method, K_sec


def sampled_radius(A_e, B_e, KT, h: float) -> float:
    """Spectral radius of z_{k+1} = (Phi + Gamma K T) z_k, Phi = e^{A_e h}, Gamma = int e^{A_e s} ds B_e."""
    n, m = B_e.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A_e * h
    aug[:n, n:] = B_e * h
    E = expm(aug)
    Phi, Gam = E[:n, :n], E[:n, n:]
    return float(np.max(np.abs(np.linalg.eigvals(Phi + Gam @ KT))))


# ---------------------------------------------------------------------- analysis
def _scene(scenario_id: str):
    from usvopt import scenarios

    sc = scenarios.make(scenario_id)
    std = np.asarray(sc.noise.std, float) if sc.noise is not None else np.zeros(6)
    return sc, std


def analyse(name: str, model: VesselModel | None = None, x0=DEFAULT_POINT, *,
            scenario: str = DEFAULT_SCENARIO, params: dict | None = None, fd: bool = False,
            warmup: int = FD_WARMUP, _scene_cache=None) -> ClosedLoop:
    """The closed-loop linearisation of one controller (registered name or ``module:Class``).

    Parameters
    ----------
    name : str
    model : VesselModel, optional
        Nominal model (Set B when None); the controller and the error dynamics use it.
    x0 : array (6,)
        Operating point [m, m, rad, m/s, m/s, rad/s].
    scenario : str
        Scene whose dt, sensor noise and actuator limits are used.
    params : dict, optional
        The controller's parameters (its defaults when None).
    fd : bool
        Finite differences even where AD is available.
    warmup : int
        Warm-up periods of the FD rows.
    """
    model = model or VesselModel()
    x0 = np.asarray(x0, float)
    sc, std = _scene_cache or _scene(scenario)
    tau_max = np.asarray(sc.tau_max, float)
    ctrl = make(name, model, sc.dt, **(params or {}))
    tau0, K, method, K_sec = feedback_gain(ctrl, x0, tau_max, fd=fd, warmup=warmup,
                                           secant_steps=std)
    lin = closed_loop_error_jacobian(model, x0, K, tau0)
    KT = K @ lin["Tz"]
    period = ctrl.period_steps * sc.dt
    A = lin["A_cl"]
    noise_pose = np.sqrt((K[:, :3] ** 2) @ (std[:3] ** 2))
    noise_vel = np.sqrt((K[:, 3:] ** 2) @ (std[3:] ** 2))
    notes = {
        "fsmc": "memory held at its settled (zero) history",
        "rl": "error integral held",
        "nmpc": "first-step sensitivity of the converged NLP",
        "nmpc-rti": "one SQP iteration from the converged plan",
        "gpmpc": "first-step sensitivity; GP residual at the operating point",
    }
    trim_gap = float(np.max(np.abs(tau0 - trim_force(model, x0))))
    sec = None if K_sec is None else np.sqrt((K_sec**2) @ (std**2))
    return ClosedLoop(
        name=name, method=method, period=period, x0=x0, tau0=tau0, K=K, A_cl=A,
        poles=lin["eig_cl"], radius=sampled_radius(lin["A_e"], lin["B_e"], KT, period),
        kp=-np.diag(A[3:6, 0:3]).copy(), kd=-np.diag(A[3:6, 3:6]).copy(), noise_std=std,
        noise_pose=noise_pose, noise_vel=noise_vel, noise_force=np.sqrt(noise_pose**2 + noise_vel**2),
        tau_max=tau_max, note=notes.get(name, ""), noise_secant=sec,
        extra={"tau0_minus_trim": trim_gap},
    )


def analyse_all(names=TRACKERS, model: VesselModel | None = None, x0=DEFAULT_POINT, *,
                scenario: str = DEFAULT_SCENARIO, warmup: int = FD_WARMUP) -> list[ClosedLoop]:
    """:func:`analyse` for each name (the scene built once)."""
    cache = _scene(scenario)
    return [analyse(n, model, x0, scenario=scenario, warmup=warmup, _scene_cache=cache)
            for n in names]


def _v(a, fmt="{:.3g}") -> str:
    return " / ".join(fmt.format(float(q) + 0.0) for q in a)


def format_table(rows: list[ClosedLoop], markdown: bool = False) -> str:
    """The pole table: one row per controller."""
    head = ["controller", "method", "period [s]", "continuous poles [1/s]", "sampled radius",
            "position gain kp x/y/psi [1/s^2]", "velocity gain kd [1/s]",
            "noise force RMS, pose part [N, N, N m]", "velocity part", "total",
            "total / tau_max", "total, secant over +-1 std"]
    body = []
    for r in rows:
        body.append([r.name, r.method, f"{r.period:g}", format_eigs(r.poles), f"{r.radius:.3g}",
                     _v(r.kp), _v(r.kd), _v(r.noise_pose), _v(r.noise_vel), _v(r.noise_force),
                     _v(r.noise_force / r.tau_max),
                     "-" if r.noise_secant is None else _v(r.noise_secant)])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(b) + " |" for b in body]
        return "\n".join(lines)
    out = []
    for b in body:
        out.append("\n".join(f"  {h:<40} {v}" for h, v in zip(head, b)))
    return "\n\n".join(out)


def describe(rows: list[ClosedLoop], markdown: bool = False) -> str:
    """Header (operating point, scene) and the table."""
    r0 = rows[0]
    lines = [
        f"Closed-loop linearisation at x0 = [{', '.join(f'{v:g}' for v in r0.x0)}] "
        f"({', '.join(STATE_NAMES)}), vessel on the steady-motion reference (x1 = x2 = 0, s = 0).",
        f"Scene {DEFAULT_SCENARIO}: sensor-noise std [{', '.join(f'{v:g}' for v in r0.noise_std)}] "
        f"[m, m, rad, m/s, m/s, rad/s], limits [{', '.join(f'{v:g}' for v in r0.tau_max)}] [N, N, N m].",
        "AD: CasADi AD through the controller's law; FD: central differences of step() "
        "(controllers/analysis.py). Measured chattering: results/smc_noise/README.md.",
        "",
        format_table(rows, markdown),
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------- command line
def _names(arg: str) -> list[str]:
    if arg == "all":
        return list(TRACKERS)
    names = [n.strip() for n in arg.split(",") if n.strip()]
    for n in names:
        if n not in REGISTRY and ":" not in n:
            raise ValueError(
                f"--controller: unknown controller {n!r}; trackers: {', '.join(TRACKERS)} or 'all'"
            )
        if n.endswith("-apf"):
            raise ValueError(f"--controller: {n!r} is an APF wrapper; analyse {n[:-4]!r} "
                             "(without obstacles the layer passes the reference through)")
    return names


def inspect_cli(args, model: VesselModel, x0) -> int:
    """The hook of ``python -m usvopt.inspect --controller NAME`` (``usvopt.inspect.CLOSED_LOOP_HOOK``)."""
    try:
        names = _names(args.controller)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    x0 = np.asarray(DEFAULT_POINT if x0 is None else x0, float)
    try:
        rows = analyse_all(names, model, x0)
    except ValueError as exc:  # a plug-in that cannot be imported or built with its defaults
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(describe(rows, markdown=getattr(args, "markdown", False)) + "\n")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: list[str] | None = None) -> int:
    """``python -m controllers.analysis``."""
    p = _Parser(prog="python -m controllers.analysis", description=__doc__.splitlines()[0])
    p.add_argument("--controller", default="all", help="registered tracker(s), comma-separated, or 'all'")
    p.add_argument("--at", metavar="POINT", default="u=0.3",
                   help="operating point, e.g. u=0.3,v=0,r=0 (default u=0.3)")
    p.add_argument("--params", choices=["A", "B"], default="B", help="nominal parameter set")
    p.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = p.parse_args(argv)
    try:
        x0 = parse_point(args.at)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return inspect_cli(args, VesselModel(SET_A if args.params == "A" else SET_B), x0)


if __name__ == "__main__":
    raise SystemExit(main())
