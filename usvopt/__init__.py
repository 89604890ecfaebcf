"""usvopt: CasADi toolkit for USV trajectory tracking and collision avoidance.

Submodules (import what you need; importing the package does nothing else):
``params``, ``model``, ``errordyn``, ``reference``, ``disturbance``, ``obstacles``,
``scenarios``, ``interface``, ``simulate``, ``metrics``, ``plotting``, ``inspect``.
"""

__version__ = "0.1.0"

__all__ = [
    "params", "model", "errordyn", "reference", "disturbance", "obstacles", "scenarios",
    "interface", "simulate", "metrics", "plotting",
]
