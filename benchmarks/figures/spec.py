"""What a figure module declares: the runs a figure needs and what drawing it returns.

Each module listed in :data:`benchmarks.figures.FIGURE_MODULES` defines ``FIGURES``, a tuple of
:class:`FigureSpec`; ``python -m benchmarks.figures`` collects them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

from benchmarks.harness import seeds

__all__ = ["RunSpec", "FigureSpec", "Drawn"]


@dataclass(frozen=True)
class RunSpec:
    """One closed-loop run a figure needs.

    Attributes
    ----------
    name : str
        File stem in ``runs/`` (unique across figures; figures may share runs by name).
    scenario : str
        Registered scenario id.
    overrides : dict
        ``scenarios.make`` overrides (JSON-able, e.g. ``{"obstacles": None}``).
    controller : str
        Registered name or ``"module:Class"``.
    params : dict
        Controller parameters (defaults when empty).
    seed, index : int
        Trial identity (``EVAL_SEED`` trial 0 by default).
    """

    name: str
    scenario: str
    controller: str
    overrides: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)
    seed: int = seeds.EVAL_SEED
    index: int = 0

    def build(self):
        """(scenario, controller) for this run."""
        import controllers
        from usvopt import scenarios
        from usvopt.model import VesselModel

        sc = scenarios.make(self.scenario, **self.overrides)
        return sc, controllers.make(self.controller, VesselModel(), sc.dt, **self.params)

    def key(self) -> dict:
        """Everything that determines the run (its cache key)."""
        sc, ctrl = self.build()
        get = getattr(ctrl, "get_params", None)
        return {"scenario": self.scenario, "overrides": self.overrides,
                "fingerprint": sc.fingerprint(), "controller": self.controller,
                "params": get() if callable(get) else self.params, "seed": self.seed,
                "index": self.index}


@dataclass(frozen=True)
class Drawn:
    """What a figure's ``draw`` returns: the matplotlib Figure, its caption, its numbers."""

    figure: Any
    caption: str
    numbers: dict = field(default_factory=dict)


@dataclass(frozen=True)
class FigureSpec:
    """A figure: id (file stem), title, the runs it needs, and ``draw(runs) -> Drawn``."""

    id: str
    title: str
    runs: tuple[RunSpec, ...]
    draw: Callable[[dict], Drawn]
