"""Controllers for usvopt and their registry.

``controllers.make(name, model, dt, **params)`` builds a registered controller by its stable
name, or a user's plug-in given as ``"module:Class"``. The registry maps names to
``"module:Class"`` strings and imports lazily, so a sliding-mode run never imports the NLP
stack. ``controllers.check_controller`` runs the conformance checks of :mod:`controllers.checks`.
"""

from __future__ import annotations

from .registry import REGISTRY, make, names, resolve

__all__ = ["REGISTRY", "make", "resolve", "names", "check_controller"]


def check_controller(controller, **kwargs):
    """Conformance check; see :func:`controllers.checks.check_controller`."""
    from .checks import check_controller as _check

    return _check(controller, **kwargs)
