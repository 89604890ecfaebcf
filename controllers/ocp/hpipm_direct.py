"""A direct binding to HPIPM's OCP-QP solver, for RTI: the HPIPM inside CasADi's wheel, or
another build of it (:func:`hpipm_library`; acados's, with AVX2/FMA BLASFEO kernels, faster
per QP here: ``python -m benchmarks.tools.get_hpipm``; results/peers/README.md).

CasADi's ``conic("hpipm")`` rebuilds HPIPM's block matrices from the sparse QP and allocates
HPIPM's structures and workspace on every call, and boxes every variable (infinite bounds
replaced by 1e8). For the real-time iteration of :class:`controllers.ocp.RTISolver` on the
lifted :class:`~controllers.ocp.TrackingOCP` this module instead

* allocates HPIPM's dimension, QP, solution, option and workspace structures once (ctypes
  buffers), with fixed ``double**`` / ``int**`` pointer arrays into one flat data buffer;
* writes all stage data per call with ONE CasADi Function (``hpipm_blocks``) straight into
  that buffer, already in HPIPM's layout (column-major dense blocks A_k, B_k, b_k, Q_k, S_k,
  R_k, q_k, r_k, C_k, D_k, bounds), then calls ``d_ocp_qp_set_all``,
  ``d_ocp_qp_ipm_solve`` and ``d_ocp_qp_sol_get_all``;
* boxes only what has finite bounds: the controls [u_k, s_k] (infinite sides masked out with
  HPIPM's constraint masks) and the initial state [x_0, ul_0], fixed by lbx = ubx (as acados
  does) instead of 9 general equality rows; clearance rows lbg <= g <= inf are general
  constraints with their upper side masked.

Stage structure (HPIPM's x_{k+1} = A_k x_k + B_k u_k + b_k): stage k's "states" are
[x_k, ul_k], its "controls" [u_k, s_k]; the gap-closing rows x_{k+1} - F_k(x_k, u_k) = 0 give
A_k = dF/dx, B_k = dF/du, b_k = -gap(w). HPIPM's cost is 1/2 [u; x]' [R S; S' Q] [u; x] +
r'u + q'x: the Gauss-Newton QP's blocks times ``cost_scale`` = 1/2, what CasADi's interface
passes, so that ``qp_tol`` (HPIPM's res_m_max) and mu0 = 100 mean what they mean for
``qp_solver="hpipm"`` and HPIPM takes the same iterations (with the unscaled cost it takes
more); the multipliers are scaled back.

Accuracy: SPEED_ABS stops on complementarity alone, so two formulations of one QP stop at
different points (at qp_tol 1e-4 most visibly in the slack / far-horizon directions). At a
tight qp_tol this binding agrees with CasADi's HPIPM on QPs without active clearances, and
with the QP's optimum (qpOASES) with them (``tests/controllers/test_hpipm_direct.py``);
CasADi's interface, whose 1e8 stand-in boxes on every variable keep its complementarity from
going very low, stops there at its iteration cap short of the optimum (results/peers/
README.md, "What did not work"; with its option ``inf`` = 1e4 it converges).

Multipliers in CasADi's convention (L = f + lam_g' g + lam_x' w: positive when the upper
bound is active): lam_x = lam_ub - lam_lb on the boxes, lam_g = lam_ug - lam_lg on path rows,
lam_g = -pi_k on the gap rows of stage k (0 unless ``dual_eq``), and the initial-state rows
get the stage-0 state box multipliers (their Jacobian is the identity).

Time (``python -m benchmarks.studies.rti_qp_timing`` replays a trial's solve() calls through both,
compiled, alternating; results/peers/README.md): somewhat faster per QP than
``qp_solver="hpipm"`` on the same HPIPM, within noise of it in the closed loop. Most of a
step is HPIPM's own iterations, whose speed is the BLASFEO build's (CasADi's wheel has its
generic C kernels): hence :func:`hpipm_library`, which loads a faster build.
"""

from __future__ import annotations

import ctypes as C
import math
import struct
from pathlib import Path

import casadi as ca
import numpy as np

from .codegen import resolve_compile, write_functions

__all__ = ["HpipmOcpSolver", "hpipm_library", "HPIPM_STATUS"]

#: HPIPM's return flags (``enum hpipm_status``).
HPIPM_STATUS = {0: "success", 1: "max_iter", 2: "min_step", 3: "nan_sol", 4: "incons_eq"}
#: ``enum hpipm_mode``.
_MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
#: Stand-in for an infinite (masked) bound: its value never enters the iteration.
BIG = 1e8

_LIBS: dict = {}
#: The sonames under which CasADi loads its own HPIPM and BLASFEO. Another build must not use
#: them: the dynamic loader hands a library that asks for a soname whatever was loaded
#: under it first, so CasADi's conic("hpipm") would get the other HPIPM (another ABI: a
#: crash), or the other build CasADi's.
CASADI_SONAMES = (b"libhpipm.so", b"libblasfeo.so.0")


def elf_dynamic_names(data: bytes) -> list:
    """(tag, offset in the file, name) of each DT_NEEDED (tag 1) and DT_SONAME (14) entry of
    a 64-bit little-endian ELF shared library's dynamic section."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError("not a 64-bit little-endian ELF library")
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, shoff + i * shentsize)
                for i in range(shnum)]
    out = []
    for sh in sections:
        if sh[1] != 6:  # SHT_DYNAMIC
            continue
        strtab = sections[sh[6]][4]  # sh_link: its string table's file offset
        for off in range(sh[4], sh[4] + sh[5], 16):
            tag, val = struct.unpack_from("<qQ", data, off)
            if tag == 0:
                break
            if tag in (1, 14):
                start = strtab + val
                out.append((tag, start, data[start:data.index(b"\0", start)]))
    return out


def _check_sonames(d: Path) -> None:
    """A build other than CasADi's: its sonames must differ from CasADi's, and its HPIPM must
    link the BLASFEO beside it (ValueError otherwise)."""
    names = {}
    for lib in ("libhpipm.so", "libblasfeo.so"):
        try:
            entries = elf_dynamic_names((d / lib).read_bytes())
        except (OSError, ValueError) as exc:
            raise ValueError(f"hpipm library {str(d)!r}: cannot read {lib} ({exc})") from None
        names[lib] = ({n for t, _, n in entries if t == 14}, {n for t, _, n in entries if t == 1})
    own = names["libhpipm.so"][0] | names["libblasfeo.so"][0]
    clash = sorted(n.decode() for n in own & set(CASADI_SONAMES))
    if clash:
        raise ValueError(f"hpipm library {str(d)!r}: soname {', '.join(clash)} is also CasADi's "
                         f"(the loader would mix the two builds up); fetch it with python -m "
                         f"benchmarks.tools.get_hpipm, which renames them, or rename them with "
                         f"patchelf --set-soname / --replace-needed")
    if not names["libblasfeo.so"][0] <= names["libhpipm.so"][1]:
        raise ValueError(f"hpipm library {str(d)!r}: its libhpipm.so does not link the "
                         f"libblasfeo.so beside it")




def _library_dir(library: str | None) -> Path:
    """The folder of the HPIPM build to load: CasADi's wheel for None."""
    if library is None:
        return Path(ca.__file__).resolve().parent
    d = Path(library).expanduser().resolve()
    if not (d / "libhpipm.so").is_file() or not (d / "libblasfeo.so").is_file():
        raise ValueError(f"hpipm library: a folder holding libhpipm.so and libblasfeo.so; "
                         f"got {library!r}")
    return d


def hpipm_library(library: str | None = None) -> C.CDLL:
    """An HPIPM build, loaded once per folder.

    Parameters
    ----------
    library : str, optional
        Folder of an HPIPM build (``libhpipm.so`` and the ``libblasfeo.so`` it links), such
        as the one built for x86-64 with AVX2/FMA kernels that ``python -m
        benchmarks.tools.get_hpipm`` extracts from acados's binaries. None: the HPIPM inside
        CasADi's wheel (BLASFEO with its generic C kernels).

    The two ABIs in use are told apart by their symbols: acados's HPIPM sets soft-constraint
    dimensions per kind (``d_ocp_qp_dim_set_all(nx, nu, nbx, nbu, ng, nsbx, nsbu, nsg)``, no
    ``idxs_rev`` in ``d_ocp_qp_set_all``); CasADi 3.8's takes one ``ns`` and ``idxs_rev``.
    Each build is loaded with its own symbol scope, so both can be used in one process.
    """
    d = _library_dir(library)
    lib = _LIBS.get(d)
    if lib is None:
        if library is None:
            lib = C.CDLL(str(d / "libhpipm.so"))
        else:
            _check_sonames(d)
            # libhpipm.so names its BLASFEO by soname only (no rpath): loading this one by
            # path first makes the loader use it (its soname differs from CasADi's, checked
            # by _library_dir).
            C.CDLL(str(d / "libblasfeo.so"))
            lib = C.CDLL(str(d / "libhpipm.so"))
        lib.acados_abi = hasattr(lib, "d_ocp_qp_dim_set_nsg")
        vp, ip, dp = C.c_void_p, C.POINTER(C.c_int), C.POINTER(C.c_double)
        pp = C.c_void_p  # double** / int** passed as raw addresses of pointer arrays
        # Sizes come back as int (older HPIPM) or size_t (newer): the low 32 bits suffice.
        for name in ("d_ocp_qp_dim_strsize", "d_ocp_qp_strsize", "d_ocp_qp_sol_strsize",
                     "d_ocp_qp_ipm_arg_strsize", "d_ocp_qp_ipm_ws_strsize"):
            getattr(lib, name).restype = C.c_int
            getattr(lib, name).argtypes = []
        lib.d_ocp_qp_dim_memsize.restype = C.c_int
        lib.d_ocp_qp_dim_memsize.argtypes = [C.c_int]
        lib.d_ocp_qp_dim_create.argtypes = [C.c_int, vp, vp]
        # The HPIPM built into CasADi 3.8 (checked against its own calls in
        # libcasadi_conic_hpipm): dim_set_all(nx, nu, nbx, nbu, ng, ns, dim), and set_all
        # takes one more pointer array after idxs (CasADi passes NULL there; ns = 0 here).
        # acados's: dim_set_all(nx, nu, nbx, nbu, ng, nsbx, nsbu, nsg, dim), no idxs_rev.
        lib.d_ocp_qp_dim_set_all.argtypes = [ip] * (8 if lib.acados_abi else 6) + [vp]
        for name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
            getattr(lib, name).restype = C.c_int
            getattr(lib, name).argtypes = [vp]
        lib.d_ocp_qp_create.argtypes = [vp, vp, vp]
        lib.d_ocp_qp_sol_create.argtypes = [vp, vp, vp]
        lib.d_ocp_qp_ipm_arg_create.argtypes = [vp, vp, vp]
        lib.d_ocp_qp_ipm_arg_set_default.argtypes = [C.c_int, vp]
        for name in ("mu0", "tol_comp", "tol_stat", "tol_eq", "tol_ineq", "reg_prim"):
            getattr(lib, f"d_ocp_qp_ipm_arg_set_{name}").argtypes = [dp, vp]
        for name in ("iter_max", "warm_start", "comp_dual_sol_eq", "comp_res_exit",
                     "pred_corr", "cond_pred_corr", "ric_alg", "split_step", "t_lam_min",
                     "update_fact_exit"):
            if not hasattr(lib, f"d_ocp_qp_ipm_arg_set_{name}"):
                continue
            getattr(lib, f"d_ocp_qp_ipm_arg_set_{name}").argtypes = [ip, vp]
        lib.d_ocp_qp_ipm_ws_memsize.restype = C.c_int
        lib.d_ocp_qp_ipm_ws_memsize.argtypes = [vp, vp]
        lib.d_ocp_qp_ipm_ws_create.argtypes = [vp, vp, vp, vp]
        lib.d_ocp_qp_set_all.argtypes = [pp] * (25 if lib.acados_abi else 26) + [vp]
        for name in ("lbu", "ubu", "lbx", "ubx", "lg", "ug", "lls", "lus"):
            getattr(lib, f"d_ocp_qp_set_{name}_mask").argtypes = [C.c_int, dp, vp]
        lib.d_ocp_qp_ipm_solve.argtypes = [vp, vp, vp, vp]
        lib.d_ocp_qp_ipm_get_status.argtypes = [vp, ip]
        lib.d_ocp_qp_ipm_get_iter.argtypes = [vp, ip]
        lib.d_ocp_qp_sol_get_all.argtypes = [vp] + [pp] * 11
        _LIBS[d] = lib
    return lib


def _bound(b: np.ndarray, gk, big: float):
    """b - g(w) element by element, +-big where b is infinite (a masked side)."""
    return ca.vertcat(*[b[i] - gk[i] if np.isfinite(b[i]) else ca.SX(big)
                        for i in range(len(b))])


def _sub(M, r, c):
    """The block M[r, c] (index arrays)."""
    return M[np.asarray(r).tolist(), np.asarray(c).tolist()]


def _ptr(a: np.ndarray) -> int:
    return a.ctypes.data


class _Layout:
    """Offsets of named blocks in one flat float64 buffer."""

    def __init__(self):
        self.n = 0
        self.blocks: dict = {}

    def add(self, key, size: int) -> int:
        off = self.n
        self.blocks[key] = (off, int(size))
        self.n += int(size)
        return off


class _BlockWriter:
    """Collects SX blocks into one data vector, recording each block's place in a layout."""

    def __init__(self):
        self.layout = _Layout()
        self.parts: list = []

    def put(self, key, expr) -> None:
        expr = ca.densify(ca.SX(expr))
        self.layout.add(key, expr.numel())
        self.parts.append(ca.vec(expr))


class HpipmOcpSolver:
    """One Gauss-Newton QP of the lifted tracking OCP per call, solved by HPIPM directly.

    Parameters
    ----------
    ocp : TrackingOCP
        Built with ``lift_inputs=True``.
    H, grad, A : casadi.SX
        Gauss-Newton Hessian (with its regularisation), cost gradient and constraint
        Jacobian at the symbolic point ``ocp.w`` (as :class:`RTISolver` builds them).
    qp_max_iter, qp_tol, mu0, mode : HPIPM's iteration cap, complementarity tolerance
        (``tol_comp`` = ``res_m_max``), initial barrier and mode.
    compile : bool or "auto"
        Generate C for the block Function and compile it once into the cache (True, False or
        "auto", :func:`~controllers.ocp.codegen.resolve_compile`; ``compile_mode`` says
        which ran).
    cost_scale : float
        HPIPM sees the cost times this (the multipliers come back divided by it). 0.5 is what
        CasADi's interface passes (H/2, g/2), so that ``qp_tol`` and ``mu0`` mean the same
        as with ``qp_solver="hpipm"``.
    dual_eq : bool
        Have HPIPM compute the dynamics multipliers pi (``comp_dual_sol_eq``; forced on by
        ``eliminate_x0``). Off by default: SPEED_ABS skips them, lam_g of the gap rows is
        then returned as 0, as CasADi's interface returns it in that mode (RTI uses no gap
        multipliers: HPIPM starts cold), and a step takes less time.
    update_fact_exit : bool
        HPIPM's refactorisation of the final iterate (SPEED_ABS default on; unused here).
    ipm : dict, optional
        Further HPIPM options by setter name (``{"pred_corr": 0, "alpha_min": 1e-10}``:
        ints and floats as ``d_ocp_qp_ipm_arg_set_<name>`` takes them).
    ric_alg : int, optional
        HPIPM's Riccati recursion: 0 classical, 1 square root (the mode's default, 1 for
        SPEED_ABS).
    eliminate_x0 : bool
        Give HPIPM no stage-0 states: [x_0, ul_0] are fixed by the measurement, so their step
        is known (dx_0 = -g_init) and folded into b_0, r_0 and lg_0/ug_0; the initial rows'
        multipliers come from the stationarity of x_0. False (default): a box lbx = ubx on
        them, as acados does. About the same iteration counts here and no measurable time
        saved, but at a tight qp_tol its results were further from the QP optimum (qpOASES)
        than the box variant's.
    library : str, optional
        Folder of the HPIPM build to use (:func:`hpipm_library`); None: CasADi's.
    soft_slacks : bool
        Hand the clearance slacks s_k to HPIPM as its own soft-constraint slacks (the row
        C x + D u + s >= lg with s >= lbw_s, cost 1/2 Zl s^2 + zl s) instead of as controls:
        3 controls per stage instead of 6, a cheaper Riccati recursion, the same QP (the
        upper slacks of the masked upper sides are masked too). Experimental, off by
        default: on this OCP HPIPM then needs more iterations, a step takes longer, and at a
        tight qp_tol some QPs with active clearances stall at the iteration cap away from the
        optimum.
    """

    def __init__(self, ocp, H, grad, A, *, qp_max_iter: int = 50, qp_tol: float = 1e-4,
                 mu0: float = 100.0, mode: str = "speed_abs", compile: bool | str = False,
                 dual_eq: bool = False, cost_scale: float = 0.5, soft_slacks: bool = False,
                 eliminate_x0: bool = False, update_fact_exit: bool = False,
                 ric_alg: int | None = None, ipm: dict | None = None,
                 library: str | None = None):
        if not ocp.lifted:
            raise ValueError("HpipmOcpSolver needs a TrackingOCP built with lift_inputs=True")
        self.ocp = ocp
        self.N = ocp.N
        self._partition_variables(soft_slacks)
        self._partition_rows()
        # HPIPM's states per stage (none at stage 0 when x_0 is eliminated).
        e0 = self.e0 = bool(eliminate_x0)
        none = np.zeros(0, dtype=int)
        self._HX = [none if (k == 0 and e0) else self._X[k] for k in range(self.N + 1)]
        self.nxh = [len(v) for v in self._HX]
        self._check_structure(H, A)
        # Boxes: every control (infinite sides masked), the stage-0 states (lbx = ubx).
        self.nbu = list(self.nu)
        self.nbx = [0 if e0 else self.nx[0]] + [0] * self.N
        blocks_fn = self._block_function(H, grad, A, float(cost_scale))
        self._create_hpipm(library, mode=mode, mu0=mu0, qp_max_iter=qp_max_iter,
                           qp_tol=qp_tol, dual_eq=dual_eq, update_fact_exit=update_fact_exit,
                           ric_alg=ric_alg, ipm=ipm)
        self._set_all_args = self._data_pointers()
        S = self._solution_layout()
        post_fn = self._post_function(S)
        blocks_fn, post_fn, self.compile_mode = self._compiled(blocks_fn, post_fn, compile)
        self.compiled = self.compile_mode.compiled
        self._bind_buffers(blocks_fn, post_fn)
        self._mask_key = None
        self.status = -1
        self.iterations = 0
        self.qp_viol = np.nan
        self._status_c, self._iter_c = C.c_int(0), C.c_int(0)
        self._status_ref, self._iter_ref = C.byref(self._status_c), C.byref(self._iter_c)
        self._x_state = np.concatenate(self._X)

    # ------------------------------------------------------------------ construction steps
    def _partition_variables(self, soft_slacks: bool) -> None:
        """Stage partition of w: HPIPM's states [x_k, ul_k] (``_X``), controls [u_k, s_k] or
        [u_k] with the slacks as HPIPM's soft-constraint slacks (``_U``, ``_Sl``), and their
        sizes ``nx``, ``nu``, ``ns``."""
        ocp, N = self.ocp, self.N
        X = [np.concatenate([ocp.idx_x[k], ocp.idx_l[k]]).astype(int) for k in range(N + 1)]
        none = np.zeros(0, dtype=int)
        soft = bool(soft_slacks) and ocp.K > 0
        self.soft = soft
        if soft:
            U = [np.asarray(ocp.idx_u[k], int) for k in range(N)] + [none]
            Sl = [np.asarray(ocp.idx_s[k], int).ravel() for k in range(N)] + [none]
        else:
            U = [np.concatenate([ocp.idx_u[k], ocp.idx_s[k].ravel()]).astype(int)
                 for k in range(N)] + [none]
            Sl = [none] * (N + 1)
        self.nx = [len(x) for x in X]
        self.nu = [len(u) for u in U]
        self.ns = [len(v) for v in Sl]
        self._X, self._U, self._Sl = X, U, Sl
        if sorted(np.concatenate(X + U + Sl).tolist()) != list(range(ocp.n_w)):
            raise ValueError("HpipmOcpSolver: stage partition does not cover w")

    def _partition_rows(self) -> None:
        """Stage partition of g: the gap-closing rows of each stage, the initial-value rows
        and the path rows (``_gap_rows``, ``_init_rows``, ``_path_rows``; sizes ``ng``)."""
        ocp, N, nx = self.ocp, self.N, self.nx
        stage_g = ocp.stage_g
        tags_g = ocp._tags["g"][1]
        gap_rows, init_rows, path_rows = [], None, []
        for k in range(N + 1):
            rows = np.flatnonzero(stage_g == k)
            ng_gap = nx[k + 1] if k < N else 0
            gap_rows.append(rows[:ng_gap])
            rest = rows[ng_gap:]
            if k == 0:
                is_init = np.array([tags_g[i].startswith("init") for i in rest], dtype=bool)
                init_rows = rest[is_init]
                rest = rest[~is_init]
            path_rows.append(rest)
        if len(init_rows) != nx[0]:
            raise ValueError("HpipmOcpSolver: expected one initial-value row per stage-0 state")
        self.ng = [len(r) for r in path_rows]
        self._gap_rows, self._init_rows, self._path_rows = gap_rows, init_rows, path_rows

    def _check_structure(self, H, A) -> None:
        """The QP must be what HPIPM's OCP form can hold (ValueError otherwise): H block
        diagonal by stage, each row coupling its stage (gap rows: and the next), the gap and
        initial rows x_{k+1} - F_k and x_0 - x_meas; with soft slacks, each slack alone on
        H's diagonal and in one path row of its stage with coefficient 1 (``_soft_pos``: its
        position among the stage's path rows)."""
        ocp, N = self.ocp, self.N
        w, n_w, n_g = ocp.w, ocp.n_w, ocp.n_g
        X, U, Sl, nx = self._X, self._U, self._Sl, self.nx
        gap_rows, init_rows, path_rows = self._gap_rows, self._init_rows, self._path_rows
        Hs, As = H.sparsity(), A.sparsity()
        st_w = np.empty(n_w, dtype=int)
        for k in range(N + 1):
            st_w[X[k]] = k
            st_w[U[k]] = k
            st_w[Sl[k]] = k
        hr, hc = Hs.get_triplet()
        if np.any(st_w[np.asarray(hr, int)] != st_w[np.asarray(hc, int)]):
            raise ValueError("HpipmOcpSolver: the Hessian is not block diagonal by stage")
        ar, ac = (np.asarray(v, int) for v in As.get_triplet())
        row_st = np.asarray(ocp.stage_g, int)
        col_st = st_w[ac]
        is_gap = np.zeros(n_g, dtype=bool)
        is_gap[np.concatenate(gap_rows)] = True
        ok = np.where(is_gap[ar], (col_st == row_st[ar]) | (col_st == row_st[ar] + 1),
                      col_st == row_st[ar])
        if not np.all(ok):
            raise ValueError("HpipmOcpSolver: a constraint couples variables of other stages")
        # Gap rows: d gap_k / d state_{k+1} = I; initial rows: d g / d state_0 = I.
        probe = ca.Function("probe", [w], [ca.vertcat(*[
            ca.vec(A[gap_rows[k].tolist(), X[k + 1].tolist()]) for k in range(N)] + [
            ca.vec(A[init_rows.tolist(), X[0].tolist()])])])
        vals = np.asarray(probe(np.random.default_rng(0).normal(size=n_w))).ravel()
        eye = np.concatenate([np.eye(nx[k + 1]).ravel(order="F") for k in range(N)]
                             + [np.eye(nx[0]).ravel(order="F")])
        if not np.allclose(vals, eye):
            raise ValueError("HpipmOcpSolver: gap / initial rows are not x_{k+1} - F_k and "
                             "x_0 - x_meas")
        # Soft slacks: each slack sits on the diagonal of H only, and in exactly one path
        # row of its stage, with coefficient 1 (the row g + s >= lbg).
        none = np.zeros(0, dtype=int)
        soft_pos = [none] * (N + 1)
        if self.soft:
            hr, hc = (np.asarray(v, int) for v in (hr, hc))
            coef = []
            for k in range(N):
                pos = []
                for c in Sl[k]:
                    if set(hr[hc == c].tolist()) - {c}:
                        raise ValueError("HpipmOcpSolver: a slack couples in the Hessian")
                    rows = ar[ac == c]
                    if len(rows) != 1 or rows[0] not in set(path_rows[k].tolist()):
                        raise ValueError("HpipmOcpSolver: a slack is not in one path row")
                    pos.append(int(np.flatnonzero(path_rows[k] == rows[0])[0]))
                    coef.append(A[int(rows[0]), int(c)])
                soft_pos[k] = np.asarray(pos, dtype=int)
            cf = ca.Function("coef", [w], [ca.vertcat(*coef)])
            if not np.allclose(np.asarray(cf(np.ones(n_w))).ravel(), 1.0):
                raise ValueError("HpipmOcpSolver: slacks enter their rows with coefficient != 1")
        self._soft_pos = soft_pos

    def _block_function(self, H, grad, A, cs: float) -> ca.Function:
        """The block Function ``hpipm_blocks(w, p, lbw, ubw) -> data``: all stage data in
        HPIPM's layout in one vector (``layout``), then the cost at w and the infeasibility
        of the linearisation point; ``cs`` is ``cost_scale``. The blocks are written in a
        fixed order (the layout's): the stage-0 blocks of an eliminated x_0, the dynamics of
        each stage, each stage's cost and constraints, the checks."""
        ocp = self.ocp
        w, n_w = ocp.w, ocp.n_w
        lbw_s, ubw_s = ca.SX.sym("lbw", n_w), ca.SX.sym("ubw", n_w)
        out = _BlockWriter()
        self._lam_scale = 1.0 / cs
        # The step of [x_0, ul_0] (initial rows: Jacobian I).
        dx0 = -ocp.g[self._init_rows.tolist()]
        x0f = self._put_eliminated_x0(out, H, grad, A, cs, dx0) if self.e0 else None
        self._put_dynamics(out, A, dx0, x0f)
        for k in range(self.N + 1):
            self._put_stage(out, k, H, grad, A, cs, dx0, x0f, lbw_s, ubw_s)
        self._put_checks(out)
        blocks_fn = ca.Function("hpipm_blocks", [w, ocp.P, lbw_s, ubw_s],
                                [ca.vertcat(*out.parts)], ["w", "p", "lbw", "ubw"], ["data"])
        L = self.layout = out.layout
        self.data = np.zeros(L.n)
        self._i_f = L.blocks["f"][0]
        self._i_infeas = L.blocks["infeas"][0]
        return blocks_fn

    def _put_eliminated_x0(self, out: "_BlockWriter", H, grad, A, cs: float, dx0) -> tuple:
        """Stage-0 blocks on x_0 (``eliminate_x0``), kept for the post-processing only;
        returns (A0f, S0f, C0f), which fold dx0 into b_0, r_0 and the stage-0 rows."""
        X, U = self._X, self._U
        A0f = -_sub(A, self._gap_rows[0], X[0])
        S0f = cs * _sub(H, U[0], X[0])
        C0f = _sub(A, self._path_rows[0], X[0])
        out.put(("dx0", 0), dx0)
        out.put(("A0f", 0), A0f)
        out.put(("Q0f", 0), cs * _sub(H, X[0], X[0]))
        out.put(("S0f", 0), S0f)
        out.put(("q0f", 0), cs * grad[X[0].tolist()])
        out.put(("C0f", 0), C0f)
        return A0f, S0f, C0f

    def _put_dynamics(self, out: "_BlockWriter", A, dx0, x0f) -> None:
        """A_k = dF/dx, B_k = dF/du, b_k = -gap(w) of each stage (b_0 + A0 dx0 with x_0
        eliminated)."""
        g, HX, U, gap_rows = self.ocp.g, self._HX, self._U, self._gap_rows
        for k in range(self.N):
            out.put(("A", k), -_sub(A, gap_rows[k], HX[k]))
            out.put(("B", k), -_sub(A, gap_rows[k], U[k]))
            bk = -g[gap_rows[k].tolist()]
            out.put(("b", k), bk + ca.mtimes(x0f[0], dx0) if (k == 0 and self.e0) else bk)

    def _put_stage(self, out: "_BlockWriter", k: int, H, grad, A, cs: float, dx0, x0f,
                   lbw_s, ubw_s) -> None:
        """Stage k's cost blocks (Q, S, R, q, r), its boxes, its general rows (C, D, lg, ug)
        and its soft-constraint data."""
        ocp, e0 = self.ocp, self.e0
        w, g, lbg, ubg = ocp.w, ocp.g, ocp.lbg, ocp.ubg
        HX, U, Sl = self._HX, self._U, self._Sl
        out.put(("Q", k), cs * _sub(H, HX[k], HX[k]))
        out.put(("S", k), cs * _sub(H, U[k], HX[k]))
        out.put(("R", k), cs * _sub(H, U[k], U[k]))
        out.put(("q", k), cs * grad[HX[k].tolist()])
        rk = cs * grad[U[k].tolist()]
        out.put(("r", k), rk + ca.mtimes(x0f[1], dx0) if (k == 0 and e0) else rk)
        if self.nbx[k]:
            out.put(("lbx", k), -g[self._init_rows.tolist()])
            out.put(("ubx", k), -g[self._init_rows.tolist()])
        if self.nbu[k]:
            iu = U[k].tolist()
            out.put(("lbu", k), ca.fmax(lbw_s[iu] - w[iu], -BIG))
            out.put(("ubu", k), ca.fmin(ubw_s[iu] - w[iu], BIG))
        if self.ng[k]:
            rows = self._path_rows[k]
            out.put(("C", k), _sub(A, rows, HX[k]))
            out.put(("D", k), _sub(A, rows, U[k]))
            gk = g[rows.tolist()]
            if k == 0 and e0:
                gk = gk + ca.mtimes(x0f[2], dx0)  # lg - g - C0 dx0 <= D du <= ug - g - ...
            lo = _bound(lbg[rows], gk, -BIG)
            # A soft row in the new slack value s = w_s + ds: C dx + D du + s >= lg + w_s.
            for pos, c in zip(self._soft_pos[k], Sl[k]):
                lo[int(pos)] = lo[int(pos)] + w[int(c)]
            out.put(("lg", k), lo)
            out.put(("ug", k), _bound(ubg[rows], gk, BIG))
        if self.ns[k]:
            cl = Sl[k].tolist()
            hss = ca.vertcat(*[H[c, c] for c in cl])
            # 1/2 h (s - w_s)^2 + g_s (s - w_s) = 1/2 h s^2 + (g_s - h w_s) s + const.
            out.put(("Zl", k), cs * hss)
            out.put(("Zu", k), cs * hss)
            out.put(("zl", k), cs * (grad[cl] - hss * w[cl]))
            out.put(("zu", k), ca.SX.zeros(self.ns[k]))
            out.put(("lls", k), ca.fmax(lbw_s[cl], -BIG))
            out.put(("lus", k), ca.SX.zeros(self.ns[k]))

    def _put_checks(self, out: "_BlockWriter") -> None:
        """The cost at w and the infeasibility of the linearisation point."""
        ocp = self.ocp
        g, lbg, ubg = ocp.g, ocp.lbg, ocp.ubg
        fin_lo, fin_hi = np.isfinite(lbg), np.isfinite(ubg)
        viol = []
        if np.any(fin_lo):
            viol.append(ca.fmax(ca.DM(lbg[fin_lo]) - g[np.flatnonzero(fin_lo).tolist()], 0))
        if np.any(fin_hi):
            viol.append(ca.fmax(g[np.flatnonzero(fin_hi).tolist()] - ca.DM(ubg[fin_hi]), 0))
        out.put("f", ocp.f)
        out.put("infeas", ca.mmax(ca.vertcat(*viol)) if viol else ca.SX(0))

    def _raw(self, n) -> int:
        """Address of a new zeroed buffer of n bytes (kept alive by this solver)."""
        b = C.create_string_buffer(max(int(n), 1) + 64)
        self._keep.append(b)
        return C.addressof(b)

    def _create_hpipm(self, library, *, mode, mu0, qp_max_iter, qp_tol, dual_eq,
                      update_fact_exit, ric_alg, ipm) -> None:
        """HPIPM's dimension, QP, solution, option and workspace structures, allocated once,
        and the options set."""
        N, e0 = self.N, self.e0
        lib = self._lib = hpipm_library(library)
        self.library = library
        self._keep = []
        I = lambda v: (C.c_int * len(v))(*[int(x) for x in v])  # noqa: E731
        self._nx_c, self._nu_c = I(self.nxh), I(self.nu)
        self._nbx_c, self._nbu_c, self._ng_c = I(self.nbx), I(self.nbu), I(self.ng)
        zeros = I([0] * (N + 1))
        self._zeros_c = zeros
        raw = self._raw
        self._dim = raw(lib.d_ocp_qp_dim_strsize())
        lib.d_ocp_qp_dim_create(N, self._dim, raw(lib.d_ocp_qp_dim_memsize(N)))
        self._ns_c = I(self.ns)
        if lib.acados_abi:
            lib.d_ocp_qp_dim_set_all(self._nx_c, self._nu_c, self._nbx_c, self._nbu_c, self._ng_c,
                                     self._zeros_c, self._zeros_c, self._ns_c, self._dim)
        else:
            lib.d_ocp_qp_dim_set_all(self._nx_c, self._nu_c, self._nbx_c, self._nbu_c, self._ng_c,
                                     self._ns_c, self._dim)
        self._qp = raw(lib.d_ocp_qp_strsize())
        lib.d_ocp_qp_create(self._dim, self._qp, raw(lib.d_ocp_qp_memsize(self._dim)))
        self._sol = raw(lib.d_ocp_qp_sol_strsize())
        lib.d_ocp_qp_sol_create(self._dim, self._sol, raw(lib.d_ocp_qp_sol_memsize(self._dim)))
        self._arg = raw(lib.d_ocp_qp_ipm_arg_strsize())
        lib.d_ocp_qp_ipm_arg_create(self._dim, self._arg,
                                    raw(lib.d_ocp_qp_ipm_arg_memsize(self._dim)))
        lib.d_ocp_qp_ipm_arg_set_default(_MODES[mode], self._arg)
        dref = lambda v: C.byref(C.c_double(float(v)))  # noqa: E731
        iref = lambda v: C.byref(C.c_int(int(v)))  # noqa: E731
        lib.d_ocp_qp_ipm_arg_set_mu0(dref(mu0), self._arg)
        lib.d_ocp_qp_ipm_arg_set_iter_max(iref(qp_max_iter), self._arg)
        lib.d_ocp_qp_ipm_arg_set_tol_comp(dref(qp_tol), self._arg)
        lib.d_ocp_qp_ipm_arg_set_warm_start(iref(0), self._arg)
        if dual_eq or e0:
            lib.d_ocp_qp_ipm_arg_set_comp_dual_sol_eq(iref(1), self._arg)
        self.dual_eq = bool(dual_eq or e0)
        # No Riccati factorisation of the final iterate (SPEED_ABS makes one for sensitivities
        # by default): nothing here uses it.
        if hasattr(lib, "d_ocp_qp_ipm_arg_set_update_fact_exit"):
            lib.d_ocp_qp_ipm_arg_set_update_fact_exit(iref(int(update_fact_exit)), self._arg)
        elif update_fact_exit:
            raise ValueError("HpipmOcpSolver: update_fact_exit=True needs an HPIPM with that "
                             "option; this build has none")
        if ric_alg is not None:  # before the workspace is created: it caches the choice
            lib.d_ocp_qp_ipm_arg_set_ric_alg(iref(int(ric_alg)), self._arg)
        for key, val in (ipm or {}).items():  # any other d_ocp_qp_ipm_arg_set_<key>
            fn = getattr(lib, f"d_ocp_qp_ipm_arg_set_{key}")
            fn(iref(val) if isinstance(val, (bool, int)) else dref(val), self._arg)
        self._ws = raw(lib.d_ocp_qp_ipm_ws_strsize())
        lib.d_ocp_qp_ipm_ws_create(self._dim, self._arg, self._ws,
                                   raw(lib.d_ocp_qp_ipm_ws_memsize(self._dim, self._arg)))

    def _data_pointers(self) -> tuple:
        """The arguments of ``d_ocp_qp_set_all``: fixed pointer arrays into the data buffer
        (and the box / soft-constraint index arrays)."""
        N, L, lib = self.N, self.layout, self._lib
        nbx, nbu, soft_pos = self.nbx, self.nbu, self._soft_pos
        base = _ptr(self.data)

        def parr(field, n_stages):
            arr = (C.c_void_p * n_stages)()
            for k in range(n_stages):
                blk = L.blocks.get((field, k))
                arr[k] = base + 8 * blk[0] if blk else None
            self._keep.append(arr)
            return C.addressof(arr)

        idxbx = [np.arange(nbx[k], dtype=np.int32) for k in range(N + 1)]
        idxbu = [np.arange(nbu[k], dtype=np.int32) for k in range(N + 1)]
        # Soft constraints are numbered over [boxes, general rows] of their stage.
        idxs = [(nbu[k] + nbx[k] + soft_pos[k]).astype(np.int32) for k in range(N + 1)]
        self._keep += idxbx + idxbu + idxs

        def iarr(lst):
            arr = (C.c_void_p * len(lst))(*[_ptr(a) if len(a) else None for a in lst])
            self._keep.append(arr)
            return C.addressof(arr)

        null = (C.c_void_p * (N + 1))()
        self._keep.append(null)
        return (
            parr("A", N), parr("B", N), parr("b", N), parr("Q", N + 1), parr("S", N + 1),
            parr("R", N + 1), parr("q", N + 1), parr("r", N + 1),
            iarr(idxbx), parr("lbx", N + 1), parr("ubx", N + 1),
            iarr(idxbu), parr("lbu", N + 1), parr("ubu", N + 1),
            parr("C", N + 1), parr("D", N + 1), parr("lg", N + 1), parr("ug", N + 1),
            parr("Zl", N + 1), parr("Zu", N + 1), parr("zl", N + 1), parr("zu", N + 1),
            iarr(idxs), *(() if lib.acados_abi else (None,)), parr("lls", N + 1), parr("lus", N + 1), self._qp)

    def _solution_layout(self) -> _Layout:
        """The solution buffer ``sol`` ([u_0, x_0, u_1, x_1, ..., x_N], pi, lam_lb, lam_ub,
        lam_lg, lam_ug stage by stage, then the soft slacks and their multipliers) and the
        arguments of ``d_ocp_qp_sol_get_all`` pointing into it; returns its layout."""
        N, nx, nu, nxh, ng, ns = self.N, self.nx, self.nu, self.nxh, self.ng, self.ns
        nbu, nbx = self.nbu, self.nbx
        S = _Layout()
        for k in range(N + 1):
            S.add(("u", k), nu[k])
            S.add(("x", k), nxh[k])
        for k in range(N):
            S.add(("pi", k), nx[k + 1])
        for k in range(N + 1):
            S.add(("lam_lb", k), nbu[k] + nbx[k])
        for k in range(N + 1):
            S.add(("lam_ub", k), nbu[k] + nbx[k])
        for k in range(N + 1):
            S.add(("lam_lg", k), ng[k])
        for k in range(N + 1):
            S.add(("lam_ug", k), ng[k])
        for field in ("ls", "us", "lam_ls", "lam_us"):
            for k in range(N + 1):
                S.add((field, k), ns[k])
        self.sol = np.zeros(S.n)
        sbase = _ptr(self.sol)

        def sarr(field, n_stages):
            arr = (C.c_void_p * n_stages)()
            for k in range(n_stages):
                off, size = S.blocks[(field, k)]
                arr[k] = sbase + 8 * off if size else None
            self._keep.append(arr)
            return C.addressof(arr)

        self._get_all_args = (
            self._sol, sarr("u", N + 1), sarr("x", N + 1), sarr("ls", N + 1), sarr("us", N + 1),
            sarr("pi", N), sarr("lam_lb", N + 1), sarr("lam_ub", N + 1), sarr("lam_lg", N + 1),
            sarr("lam_ug", N + 1), sarr("lam_ls", N + 1), sarr("lam_us", N + 1))
        return S

    @staticmethod
    def _compiled(blocks_fn: ca.Function, post_fn: ca.Function, compile: bool | str) -> tuple:
        """Both Functions generated as one C file, compiled once into the cache and loaded
        (or kept in the VM, per ``compile``), and the :class:`CompileMode`."""
        so, mode = resolve_compile(compile, lambda path: write_functions(path, blocks_fn, post_fn),
                                   "usvopt_hpipm_direct",
                                   owner="HpipmOcpSolver")
        if so is None:
            return blocks_fn, post_fn, mode
        return ca.external("hpipm_blocks", str(so)), ca.external("hpipm_post", str(so)), mode

    def _bind_buffers(self, blocks_fn: ca.Function, post_fn: ca.Function) -> None:
        """Bind both Functions to fixed numpy buffers: inputs w, p, lbw, ubw; the blocks write
        into ``data``, the post step reads w, data and sol and writes w_next, lam_x, lam_g,
        [viol, probe]."""
        ocp = self.ocp
        n_w, n_g = ocp.n_w, ocp.n_g
        self.blocks_fn, self.post_fn = blocks_fn, post_fn
        self._in = [np.zeros(n_w), np.zeros(ocp.n_p), np.zeros(n_w), np.zeros(n_w)]
        self._buf, self._eval = blocks_fn.buffer()
        for i, a in enumerate(self._in):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self.data))
        self.w_next, self.lam_x, self.lam_g = np.zeros(n_w), np.zeros(n_w), np.zeros(n_g)
        self._checks = np.zeros(2)
        self._pbuf, self._peval = post_fn.buffer()
        for i, a in enumerate((self._in[0], self.data, self.sol)):
            self._pbuf.set_arg(i, memoryview(a))
        for i, a in enumerate((self.w_next, self.lam_x, self.lam_g, self._checks)):
            self._pbuf.set_res(i, memoryview(a))

    # ------------------------------------------------------------------ helpers
    def _post_function(self, S: _Layout) -> ca.Function:
        """(w, data, sol) -> (w + dw, lam_x, lam_g, [viol, probe]) in CasADi's conventions.

        viol is the largest violation of the QP's own constraints by its result (dynamics,
        boxes, general rows; masked sides hold +-BIG and never count), probe the sum of the
        solution (not finite if any entry is not)."""
        N, nx, nu, ng, nbu, nbx = self.N, self.nxh, self.nu, self.ng, self.nbu, self.nbx
        L, X, U = self.layout, self._X, self._U
        ocp = self.ocp
        wv = ca.SX.sym("w", ocp.n_w)
        dv = ca.SX.sym("data", L.n)
        sv = ca.SX.sym("sol", S.n)

        def blk(field, k, shape=None):
            off, n = L.blocks[(field, k)]
            v = dv[off:off + n]
            return ca.reshape(v, *shape) if shape else v

        def sblk(field, k):
            off, n = S.blocks[(field, k)]
            return sv[off:off + n]

        dw = ca.SX.zeros(ocp.n_w)
        for k in range(N + 1):
            if nu[k]:
                dw[U[k].tolist()] = sblk("u", k)
            if nx[k]:
                dw[X[k].tolist()] = sblk("x", k)
            else:
                dw[X[k].tolist()] = blk("dx0", 0)
            if self.ns[k]:
                dw[self._Sl[k].tolist()] = sblk("ls", k) - wv[self._Sl[k].tolist()]
        c = self._lam_scale
        lam_x = ca.SX.zeros(ocp.n_w)
        lam_g = ca.SX.zeros(ocp.n_g)
        viol = []
        for k in range(N + 1):
            uk, xk = sblk("u", k), sblk("x", k)
            lam_lb, lam_ub = sblk("lam_lb", k), sblk("lam_ub", k)
            if nbu[k]:
                lam_x[U[k].tolist()] = c * (lam_ub[:nbu[k]] - lam_lb[:nbu[k]])
                viol += [blk("lbu", k) - uk, uk - blk("ubu", k)]
            if nbx[k]:
                lam_g[self._init_rows.tolist()] = c * (lam_ub[nbu[k]:] - lam_lb[nbu[k]:])
                viol += [ca.fabs(xk - blk("lbx", k))]
            if k < N and self.dual_eq:
                lam_g[self._gap_rows[k].tolist()] = -c * sblk("pi", k)
            if k < N:
                pred = ca.mtimes(blk("B", k, (nx[k + 1], nu[k])), uk) + blk("b", k)
                if nx[k]:
                    pred += ca.mtimes(blk("A", k, (nx[k + 1], nx[k])), xk)
                viol.append(ca.fabs(sblk("x", k + 1) - pred))
            if self.ns[k]:
                sl = sblk("ls", k)
                lam_x[self._Sl[k].tolist()] = -c * sblk("lam_ls", k)
                viol.append(blk("lls", k) - sl)
            if ng[k]:
                lam_g[self._path_rows[k].tolist()] = c * (sblk("lam_ug", k) - sblk("lam_lg", k))
                gx = ca.SX.zeros(ng[k])
                if nx[k]:
                    gx += ca.mtimes(blk("C", k, (ng[k], nx[k])), xk)
                if nu[k]:
                    gx += ca.mtimes(blk("D", k, (ng[k], nu[k])), uk)
                for j, pos in enumerate(self._soft_pos[k]):
                    gx[int(pos)] = gx[int(pos)] + sl[j]
                viol += [blk("lg", k) - gx, gx - blk("ug", k)]
        if self.e0:
            # Stationarity of x_0: H dw + grad + A' lam_g = 0 on its rows, the initial rows'
            # Jacobian being I; the step of x_0 is dx0, its Hessian row is stage 0's.
            nx0 = self.nx[0]
            Q0, S0 = blk("Q0f", 0, (nx0, nx0)), blk("S0f", 0, (nu[0], nx0))
            A0f = blk("A0f", 0, (self.nx[1], nx0))
            C0f = blk("C0f", 0, (ng[0], nx0))
            hx = c * (ca.mtimes(Q0, blk("dx0", 0)) + ca.mtimes(S0.T, sblk("u", 0))
                      + blk("q0f", 0))
            lam_gap0 = lam_g[self._gap_rows[0].tolist()]
            lam_path0 = lam_g[self._path_rows[0].tolist()]
            lam_g[self._init_rows.tolist()] = -(hx - ca.mtimes(A0f.T, lam_gap0)
                                                + ca.mtimes(C0f.T, lam_path0))
        checks = ca.vertcat(ca.mmax(ca.vertcat(*viol)), ca.sum1(sv))
        return ca.Function("hpipm_post", [wv, dv, sv], [wv + dw, lam_x, lam_g, checks],
                           ["w", "data", "sol"], ["w_next", "lam_x", "lam_g", "checks"])

    def _set_masks(self, lbw, ubw):
        """Mask the infinite sides of the control boxes (and check the states are free)."""
        fl, fu = np.isfinite(lbw), np.isfinite(ubw)
        if np.any(fl[self._x_state]) or np.any(fu[self._x_state]):
            raise ValueError("hpipm-direct: bounds on states are not supported")
        if self.soft and np.any(fu[np.concatenate(self._Sl)]):
            raise ValueError("hpipm-direct: upper bounds on the clearance slacks are not "
                             "supported (soft_slacks=True)")
        lib = self._lib
        dp = C.POINTER(C.c_double)
        for k in range(self.N + 1):
            if self.nbu[k]:
                ml = np.ascontiguousarray(fl[self._U[k]], dtype=float)
                mu = np.ascontiguousarray(fu[self._U[k]], dtype=float)
                lib.d_ocp_qp_set_lbu_mask(k, ml.ctypes.data_as(dp), self._qp)
                lib.d_ocp_qp_set_ubu_mask(k, mu.ctypes.data_as(dp), self._qp)
        ocp = self.ocp
        for k in range(self.N + 1):
            if self.ng[k]:
                rows = self._path_rows[k]
                ml = np.ascontiguousarray(np.isfinite(ocp.lbg[rows]), dtype=float)
                mu = np.ascontiguousarray(np.isfinite(ocp.ubg[rows]), dtype=float)
                lib.d_ocp_qp_set_lg_mask(k, ml.ctypes.data_as(dp), self._qp)
                lib.d_ocp_qp_set_ug_mask(k, mu.ctypes.data_as(dp), self._qp)
            if self.ns[k]:
                ml = np.ascontiguousarray(fl[self._Sl[k]], dtype=float)
                lib.d_ocp_qp_set_lls_mask(k, ml.ctypes.data_as(dp), self._qp)
                # The upper slacks belong to the masked upper sides: free them too (a bound
                # su >= 0 with zero cost would be degenerate and stall the iteration).
                mz = np.zeros(self.ns[k])
                lib.d_ocp_qp_set_lus_mask(k, mz.ctypes.data_as(dp), self._qp)

    # ------------------------------------------------------------------ the call
    def solve(self, w, p, lbw, ubw):
        """The RTI step at w: returns (w_next, lam_x, lam_g, f, qp_viol, infeas). The arrays
        are this solver's buffers (copy to keep); qp_viol is inf unless the whole result is
        finite. Also sets ``status`` (HPIPM's flag) and ``iterations``."""
        key = np.isfinite(lbw).tobytes() + np.isfinite(ubw).tobytes()
        if key != self._mask_key:
            self._set_masks(lbw, ubw)
            self._mask_key = key
        a = self._in
        a[0][:] = w
        a[1][:] = p
        a[2][:] = lbw
        a[3][:] = ubw
        self._eval()
        lib = self._lib
        lib.d_ocp_qp_set_all(*self._set_all_args)
        lib.d_ocp_qp_ipm_solve(self._qp, self._sol, self._arg, self._ws)
        lib.d_ocp_qp_ipm_get_status(self._ws, self._status_ref)
        lib.d_ocp_qp_ipm_get_iter(self._ws, self._iter_ref)
        lib.d_ocp_qp_sol_get_all(*self._get_all_args)
        self.status, self.iterations = self._status_c.value, self._iter_c.value
        self._peval()
        viol, probe = self._checks.tolist()
        viol = viol if math.isfinite(probe) and math.isfinite(viol) else math.inf
        self.qp_viol = viol
        d = self.data
        return self.w_next, self.lam_x, self.lam_g, d[self._i_f], viol, d[self._i_infeas]
