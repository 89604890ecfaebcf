"""Several USVs in one scene, each a moving obstacle for the others (article Figs. 10-11).

``simulate_fleet(scenario, [ctrl_1, ctrl_2], seed, index)`` runs the vessels of a
:class:`~usvopt.scenarios.FleetScenario` in lockstep with the single-vessel machinery of
:mod:`usvopt.simulate` (one ``_Loop`` per vessel: same observation, zero-order hold, plant,
saturation, noise, timing and failure handling). At each base step where a vessel's controller
is due, its observation holds the scene's obstacles followed by every other vessel, as that
vessel measures itself (position and NED velocity from its noisy state: the vessels share
their navigation data). Each returned :class:`~usvopt.simulate.SimResult` lists the other
vessels' true tracks as extra moving obstacles (kind = the vessel's name), so
``metrics.evaluate(result, scenario.vessel(j))`` gives the clearance to them unchanged.

If one vessel fails, the whole run stops there; the others are marked
``"failed: stopped with <name>: ..."`` and keep what was simulated.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .obstacles import ObstacleSnapshot, ObstacleTrajectories
from .scenarios import FleetScenario, Trial
from .simulate import SimResult, _Loop, check_built_for

__all__ = ["simulate_fleet"]


def _ned_velocity(x: np.ndarray) -> np.ndarray:
    c, s = np.cos(x[2]), np.sin(x[2])
    return np.array([c * x[3] - s * x[4], s * x[3] + c * x[4]])


def simulate_fleet(scenario: FleetScenario, controllers: Sequence, seed: int = 0, *,
                   index: int = 0, trials: Sequence[Trial] | None = None) -> list[SimResult]:
    """Run trial ``index`` of a fleet scenario with one controller per vessel.

    Parameters
    ----------
    scenario : FleetScenario
    controllers : sequence of Controller
        One per vessel (``scenario.n_vessels``), each built for ``scenario.dt``; their
        periods may differ (the vessels are advanced to the next controller call of any).
    seed, index : int
        Trial identity (ignored if ``trials`` is given).
    trials : sequence of Trial, optional
        Pre-drawn ``scenario.draw_fleet(seed, index)``.

    Returns
    -------
    list of SimResult
        One per vessel, in order; result j's ``scenario_id`` is ``scenario.vessel(j).id``.
    """
    if not isinstance(scenario, FleetScenario):
        raise ValueError(f"simulate_fleet: scenario must be a FleetScenario; got {type(scenario).__name__}")
    nv = scenario.n_vessels
    controllers = list(controllers)
    if len(controllers) != nv:
        raise ValueError(f"simulate_fleet: {scenario.id} has {nv} vessels; got {len(controllers)} controllers")
    if len(set(map(id, controllers))) != nv:
        raise ValueError("simulate_fleet: each vessel needs its own controller instance")
    if trials is None:
        trials = scenario.draw_fleet(seed, index)
    trials = list(trials)
    if len(trials) != nv:
        raise ValueError(f"simulate_fleet: need {nv} trials; got {len(trials)}")
    views = [scenario.vessel(j) for j in range(nv)]
    for view, ctrl in zip(views, controllers):
        check_built_for(view, ctrl)
    names = scenario.vessel_names
    radii = np.array([v.usv_radius for v in views])
    loops = [_Loop(views[j], controllers[j], trials[j]) for j in range(nv)]
    frozen = [t.obstacles.frozen() for t in trials]  # cheap read-only snapshots
    n = scenario.n_steps
    next_call = [0] * nv
    failed: int | None = None
    i = 0
    while i < n:
        meas = [lp.measured() for lp in loops]
        p_all = np.array([m[:2] for m in meas])
        v_all = np.array([_ned_velocity(m) for m in meas])
        for j, lp in enumerate(loops):
            if next_call[j] != i:
                continue
            others = [o for o in range(nv) if o != j]
            snap = frozen[j].snapshot(i)
            snap = ObstacleSnapshot(np.vstack([snap.p, p_all[others]]),
                                    np.vstack([snap.v, v_all[others]]),
                                    np.concatenate([snap.radius, radii[others]]))
            if not lp.control(snap):
                failed = j
                break
            next_call[j] = i + lp.k
        if failed is not None:
            break
        hold = min(min(next_call), n) - i
        ok = [lp.advance(hold) for lp in loops]
        i += hold
        if not all(ok):
            failed = ok.index(False)
            break
    if failed is not None:
        why = loops[failed].status
        for j, lp in enumerate(loops):
            if lp.status == "ok":
                lp.status = f"failed: stopped with {names[failed]}: {why.removeprefix('failed: ')}"
    results = []
    for j, lp in enumerate(loops):
        results.append(lp.result(_with_others(trials[j].obstacles, loops, j, names, radii)))
    return results


def _with_others(obstacles: ObstacleTrajectories, loops, j: int, names, radii) -> ObstacleTrajectories:
    """The scene's obstacles plus the other vessels' true tracks on the same grid."""
    others = [o for o in range(len(loops)) if o != j]
    n_t = obstacles.p.shape[1]
    P = np.zeros((len(others), n_t, 2))
    V = np.zeros((len(others), n_t, 2))
    for row, o in enumerate(others):
        x = loops[o].x
        done = loops[o].i + 1
        P[row, :done] = x[:done, :2]
        c, s = np.cos(x[:done, 2]), np.sin(x[:done, 2])
        V[row, :done, 0] = c * x[:done, 3] - s * x[:done, 4]
        V[row, :done, 1] = s * x[:done, 3] + c * x[:done, 4]
    return ObstacleTrajectories(
        np.concatenate([obstacles.p, P]), np.concatenate([obstacles.v, V]),
        np.concatenate([obstacles.radius, radii[others]]),
        tuple(obstacles.kind) + tuple(names[o] for o in others),
        np.concatenate([obstacles.moving, np.ones(len(others), dtype=bool)]),
    )
