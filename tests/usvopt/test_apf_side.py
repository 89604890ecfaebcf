"""The APF layer's passing-side option (``passing = "colreg"``): its decisions in plain floats,
and the behaviour of its safety terms."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from usvopt.apf import APFLayer, APFParams
from usvopt.obstacles import ObstacleSnapshot

#: A gate of two markers across the line, a boat crossing from port on a collision course
#: (stand on), a head-on boat and a boat crossing from starboard (pass astern).
_P0 = np.array([[5.0, 0.9], [5.0, -0.9], [14.0, -14.0], [40.0, 0.2], [24.0, 16.0]])
_V = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.3], [-0.25, 0.0], [0.02, -0.2]])
_R = np.array([0.1, 0.1, 0.6, 0.5, 0.4])


def _busy_run(path: bool = False, steps: int = 12000, **kw):
    """The layer along a slightly wavy 0.3 m/s run through the scene above: the sha256 of
    every output, the number of braking steps and the encounter names seen."""
    layer = APFLayer(APFParams(max_obstacles=6, passing="colreg", **kw), 0.01)
    look = np.linspace(0.0, 30.0, 61)
    h = hashlib.sha256()
    brakes, codes = 0, set()
    for k in range(steps):
        t = k * 0.01
        x = np.array([0.3 * t + 0.05 * np.sin(t), 0.1 * np.sin(0.3 * t), 0.02, 0.3, 0.01, 0.0])
        if path:
            layer.side_path = lambda t=t: (look, np.stack([0.3 * (t + look), 0.0 * look], 1))
        out = layer.step(x, np.array([0.3 * t, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]), np.zeros(3),
                         ObstacleSnapshot(_P0 + _V * t, _V, _R))
        for a in (out.eta_d, out.eta_d_dot, out.eta_d_ddot):
            h.update(np.ascontiguousarray(a, dtype=float).tobytes())
        h.update(np.array([out.info[k] for k in sorted(out.info)]).tobytes())
        brakes += out.info["apf_brake"] > 0
        codes |= {v[3] for v in layer.sides().values()}
    return h.hexdigest()[:16], brakes, codes


@pytest.mark.parametrize("path, digest", [(False, "85e5a5b2193951c4"), (True, "938eea95cf5ce7ff")])
def test_float_side_decisions_are_bit_identical_to_the_numpy_ones(path, digest):
    """The digests were recorded with the NumPy implementation of the side decisions (commit
    128d3ba); the run visits every branch: braking in the gate and before the stand-on boat,
    and the four kinds of side."""
    got, brakes, codes = _busy_run(path)
    assert got == digest
    assert brakes > 0
    assert codes == {"keep-side", "stand-on", "head-on", "pass-astern"}
