"""Transitional: the package re-exports the module it was (cut into parts next)."""
from .problem import *  # noqa: F401,F403
from .problem import (  # noqa: F401
    ACTIVE_LAMBDA, FAR_AWAY, NU, NX, OBS_SIZE, QP_SOLVERS, _ReferenceTable,
)
