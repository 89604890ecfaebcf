"""The controller registry: stable names -> ``"module:Class"``, imported lazily.

:func:`resolve` turns a registered name or a user's ``"module:Class"`` into the class,
:func:`make` builds it; ``controllers`` re-exports both. A module of its own so that the
conformance checks and the wrappers use the registry without importing the package that
imports them.
"""

from __future__ import annotations

import importlib
from types import MappingProxyType

__all__ = ["REGISTRY", "make", "resolve", "names"]

#: Stable controller names -> "module:Class".
REGISTRY: MappingProxyType[str, str] = MappingProxyType({
    "ctpd": "controllers.ctpd:CTPD",
    "ctpd-apf": "controllers.apf_wrap:CTPDAPF",
    "nmpc": "controllers.nmpc:NMPC",
    "nmpc-rti": "controllers.nmpc:NMPCRTI",
    "aptsmc": "controllers.aptsmc:APTSMC",
    "asmc": "controllers.asmc:ASMC",
    "nftsmc": "controllers.nftsmc:NFTSMC",
    "fsmc": "controllers.fsmc:FSMC",
    "aptsmc-apf": "controllers.apf_wrap:APTSMCAPF",
    "aptsmc-tuned-apf": "controllers.apf_wrap:APTSMCTunedAPF",
    "asmc-apf": "controllers.apf_wrap:ASMCAPF",
    "nftsmc-apf": "controllers.apf_wrap:NFTSMCAPF",
    "fsmc-apf": "controllers.apf_wrap:FSMCAPF",
    "gpmpc": "controllers.gpmpc:GPMPC",
    "rl": "controllers.rl:RL",
    "rl-apf": "controllers.apf_wrap:RLAPF",
    "aptsmc-apf-side": "controllers.apf_wrap:APTSMCAPFSide",
    "asmc-apf-side": "controllers.apf_wrap:ASMCAPFSide",
    "nftsmc-apf-side": "controllers.apf_wrap:NFTSMCAPFSide",
    "fsmc-apf-side": "controllers.apf_wrap:FSMCAPFSide",
    "rl-apf-side": "controllers.apf_wrap:RLAPFSide",
    "ctpd-cbf": "controllers.cbf_wrap:CTPDCBF",
    "aptsmc-cbf": "controllers.cbf_wrap:APTSMCCBF",
    "aptsmc-tuned-cbf": "controllers.cbf_wrap:APTSMCTunedCBF",
    "asmc-cbf": "controllers.cbf_wrap:ASMCCBF",
    "nftsmc-cbf": "controllers.cbf_wrap:NFTSMCCBF",
    "fsmc-cbf": "controllers.cbf_wrap:FSMCCBF",
    "rl-cbf": "controllers.cbf_wrap:RLCBF",
})



def names() -> list[str]:
    """Registered controller names."""
    return sorted(REGISTRY)


def resolve(name: str) -> type:
    """The class for a registered name or a ``"module:Class"`` path.

    Raises
    ------
    ValueError
        Unknown name (the message lists the registered ones) or unimportable path.
    """
    if not isinstance(name, str):
        raise ValueError(f"controller must be a name or 'module:Class'; got {name!r}")
    path = REGISTRY.get(name)
    if path is None:
        if ":" not in name:
            raise ValueError(
                f"unknown controller {name!r}; registered: {', '.join(names())} "
                "(or give a plug-in as 'module:Class')"
            )
        path = name
    mod_name, _, attr = path.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ValueError(f"cannot import controller module {mod_name!r}: {exc}") from None
    obj = mod
    for part in attr.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            raise ValueError(f"module {mod_name!r} has no attribute {attr!r}")
    if not callable(obj):
        raise ValueError(f"{path!r} is not a class")
    return obj


def make(name: str, model, dt: float, **params):
    """Build a controller: ``resolve(name)(model, dt, **params)``.

    Parameters
    ----------
    name : str
        Registered name or ``"module:Class"``.
    model : usvopt.model.VesselModel
        Nominal model.
    dt : float
        Scenario base period [s].
    **params
        The controller's parameters.
    """
    return resolve(name)(model, dt, **params)
