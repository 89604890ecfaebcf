"""The rows of Table 5: which registered controllers, in the article's order, under which label.

A benchmark concern, not a controller one: ``controllers`` keeps the registry, this module says
which of its entries make up the table.
"""

from __future__ import annotations

from types import MappingProxyType

__all__ = ["TABLE5_ROWS", "table5_names", "row_label"]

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
    "nmpc-rti": "NMPC-RTI",
})


def table5_names() -> list[str]:
    """The registered Table 5 controllers, in the article's row order."""
    import controllers

    return [n for n in TABLE5_ROWS if n in controllers.REGISTRY]


def row_label(name: str) -> str:
    """The table label of a controller: its article name for a Table 5 row, else ``name``."""
    return TABLE5_ROWS.get(name, name)
