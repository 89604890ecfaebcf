"""The rows of Table 5: which registered controllers, in the article's order, under which label,
and with which tuned defaults in each condition.

A benchmark concern, not a controller one: ``controllers`` keeps the registry, this module says
which of its entries make up the table. The controllers' own defaults are the realistic
condition's tuning winners (``controllers/data/<name>.json``); a scenario listed in
:data:`TUNED_CONDITIONS` gives each row its condition's winners instead
(``controllers/data/<condition>/<name>.json``, ``python -m benchmarks.training.tune
--scenario ...``) as explicit parameters, so they are in the run's config.json.
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = ["TABLE5_ROWS", "TUNED_CONDITIONS", "table5_names", "row_label", "tuned_params",
           "tuned_folder"]

#: Table 5 rows in the article's order: registry name -> the article's method name.
#: ``nmpc-rti`` is our extra row beyond the article's table.
TABLE5_ROWS: MappingProxyType[str, str] = MappingProxyType({
    "asmc-apf": "ASMC",
    "nftsmc-apf": "NFTSMC",
    "fsmc-apf": "FSMC",
    "nmpc": "NMPC",
    "gpmpc": "GP-MPC",
    "rl-apf": "RL-based",
    "aptsmc-apf": "APTSMC-APF",
    # All of APTSMC's design parameters tuned, T1, T2 and kappa included (issue 17 item 3).
    "aptsmc-tuned-apf": "APTSMC-APF (tuned)",
    "nmpc-rti": "NMPC-RTI",
    # Beyond the article: the APF rows behind the CBF safety filter (controllers/cbf_wrap.py).
    "asmc-cbf": "ASMC-CBF",
    "nftsmc-cbf": "NFTSMC-CBF",
    "fsmc-cbf": "FSMC-CBF",
    "aptsmc-cbf": "APTSMC-CBF",
    "aptsmc-tuned-cbf": "APTSMC-CBF (tuned)",
    "rl-cbf": "RL-CBF",
    # The article's APF with a passing side per threat (issue 18 item 1,
    # controllers/apf_wrap.py APFSideWrapper); the plain rows above keep the article's layer.
    "asmc-apf-side": "ASMC-side",
    "nftsmc-apf-side": "NFTSMC-side",
    "fsmc-apf-side": "FSMC-side",
    "aptsmc-apf-side": "APTSMC-APF-side",
    "rl-apf-side": "RL-side",
})


def table5_names() -> list[str]:
    """The registered Table 5 controllers, in the article's row order."""
    import controllers

    return [n for n in TABLE5_ROWS if n in controllers.REGISTRY]


def row_label(name: str) -> str:
    """The table label of a controller: its article name for a Table 5 row, else ``name``."""
    return TABLE5_ROWS.get(name, name)


#: Scenario id -> the tuning condition (subfolder of controllers/data) whose tuned defaults its
#: rows get. A scenario not listed runs every controller on its own defaults (the realistic
#: condition's, ``sports-boundary-v1``).
TUNED_CONDITIONS: MappingProxyType[str, str] = MappingProxyType({
    "sports-boundary-article-v1": "article",
})


def tuned_folder(scenario_id: str) -> str:
    """The folder of the tuned defaults the rows get in ``scenario_id`` (for config.json)."""
    tag = TUNED_CONDITIONS.get(scenario_id)
    return f"controllers/data/{tag}" if tag else "controllers/data"


def tuned_params(name: str, scenario_id: str, params: dict | None = None) -> dict:
    """The parameters of controller ``name`` in ``scenario_id``: ``params`` (the user's) over
    the tuned defaults of the scenario's condition (:data:`TUNED_CONDITIONS`).

    A wrapper (a class with ``tracker_name``: the APF layer, the CBF filter) gets them in its
    ``tracker`` dict, recursively, from the file of its ``tuned_name`` if it has one (e.g.
    ``aptsmc-tuned-apf``: ``aptsmc-tuned``) else of its tracker, and its layers' fields from
    its own file if the condition has one (e.g. ``aptsmc-apf-side``: ``{"apf": {...}}``); a
    controller without a tuned file in the condition (the MPC rows, RL) and a scenario without
    a condition get ``params`` unchanged. The user's values win key by key.

    Parameters
    ----------
    name : str
        Registered name or ``"module:Class"``.
    scenario_id : str
        The run's scenario.
    params : dict, optional
        The user's parameters (``--params``).
    """
    params = dict(params or {})
    tag = TUNED_CONDITIONS.get(scenario_id)
    return _with_tuned(name, tag, params) if tag else params


def _with_tuned(name: str, tag: str, given: dict) -> dict:
    from controllers.registry import resolve
    from controllers.smc import load_tuned

    try:
        cls = resolve(name)
    except ValueError:          # the harness reports it, in its own words
        return given
    tracker = getattr(cls, "tracker_name", None)
    if not isinstance(tracker, str):
        return {**load_tuned(name, tag), **given}
    inner = given.get("tracker")
    if inner is not None and not isinstance(inner, dict):   # the wrapper's own error
        return given
    own = getattr(cls, "tuned_name", None)
    inner = ({**load_tuned(own, tag), **(inner or {})} if isinstance(own, str)
             else _with_tuned(tracker, tag, dict(inner or {})))
    out = {**given, "tracker": inner} if inner else dict(given)
    # The wrapper's own entry in the condition: its layers' fields (e.g. {"apf": {...}}), under
    # the user's key by key; a user value that is not a dict is left to the wrapper's error.
    for key, value in load_tuned(name, tag).items():
        user = out.get(key)
        if user is None or isinstance(user, dict):
            out[key] = {**value, **(user or {})}
    return out
