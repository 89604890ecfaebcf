"""The claims ledger: every quantitative claim of the article against our committed results.

    python -m benchmarks.claims [--root DIR] [--out FILE]

Reads only committed results (nothing is simulated): ``results/table5`` (the realistic
condition, ``sports-boundary-v1``), ``results/table5-article`` (the article's stated setting,
``sports-boundary-article-v1``; "not yet run" with the command that produces it while it is
absent), ``results/table4``, ``results/predefined_time``, ``results/figures``; and writes
``results/claims.md`` with ``results/claims_config.json`` beside it (the command, the code
revision, and the sha256 of every source file read, so a reader sees which results the ledger
was made from).

Each row: the claim and where the article makes it, the article's number, ours in the
realistic condition, ours in the article's condition, a verdict, and the command behind our
numbers. Verdict rules (stated once, :func:`verdict_reduction` and the claims' functions):

* a claimed reduction of X % "holds" when ours is at least X / 2 %, is "weaker" when it is a
  reduction smaller than that, "not reproduced" when it is none;
* a claimed inequality (0 % violations, J_ch below ASMC's, less computation than NMPC, the
  lowest e_RMS) holds or not as measured;
* a Table 4 trend holds when the Spearman rank correlation of the metric with the parameter
  over the tested values has the claimed sign and |rho| >= 0.5, is "no effect" when the metric
  does not change, "not reproduced" otherwise.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from .harness import OneLineParser, collect, finish, write_json

__all__ = ["Row", "Sources", "CLAIMS", "build_rows", "claims_md", "verdict_reduction",
           "spearman", "main"]

MODULE = "benchmarks.claims"
DEFAULT_OUT = "results/claims.md"
NOT_YET = "not yet run"

TABLE5 = "results/table5/table5.csv"
TABLE5_ARTICLE = "results/table5-article/table5.csv"
TABLE4 = "results/table4/table4.csv"
TABLE4_ARTICLE = "results/table4-article/table4.csv"
PREDEFINED = "results/predefined_time/summary.json"
SECTIONS = "results/figures/sections.json"
APF_NUMBERS = "results/figures/apf_numbers.json"
PAPER_TABLE5 = "benchmarks/data/paper_table5.csv"

CMD_T5 = "python -m benchmarks.table5"
CMD_T5_ARTICLE = "python -m benchmarks.table5 --scenario sports-boundary-article-v1"
CMD_T4 = "python -m benchmarks.table4"
CMD_T4_ARTICLE = ("python -m benchmarks.table4 --scenario sports-boundary-article-v1 "
                  "--out results/table4-article")
CMD_PT = "python -m benchmarks.studies.predefined_time"
CMD_FIG = "python -m benchmarks.figures --only fig3,fig4,fig4-unsat --rerun"
CMD_APF = "python -m benchmarks.figures.apf"


@dataclass(frozen=True)
class Row:
    """One claim of the ledger (every field a markdown cell)."""

    claim: str
    where: str
    article: str
    realistic: str
    article_condition: str
    verdict: str
    command: str


class Sources:
    """The committed results under ``root``, read once each; remembers which files were read."""

    def __init__(self, root: Path | str):
        self.root = Path(root)
        self.read: dict[str, str | None] = {}
        self._cache: dict[str, object] = {}

    def _load(self, rel: str, parse: Callable):
        if rel not in self._cache:
            p = self.root / rel
            if p.exists():
                data = p.read_bytes()
                self.read[rel] = hashlib.sha256(data).hexdigest()
                self._cache[rel] = parse(data.decode("utf-8"))
            else:
                self.read[rel] = None
                self._cache[rel] = None
        return self._cache[rel]

    def table(self, rel: str) -> dict[str, dict] | None:
        """A Table 5 CSV: method -> row (numbers as floats), or None when absent."""
        rows = self._load(rel, lambda t: list(csv.DictReader(t.splitlines())))
        if rows is None:
            return None
        return {r["method"]: {k: _float(v) for k, v in r.items() if k != "method"} for r in rows}

    def rows(self, rel: str) -> list[dict] | None:
        """Any CSV as a list of dicts (strings), or None."""
        return self._load(rel, lambda t: list(csv.DictReader(t.splitlines())))

    def json(self, rel: str):
        return self._load(rel, json.loads)


def _float(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:+.1f} %"


def verdict_reduction(claimed: float, ours: float) -> str:
    """Verdict of a claimed relative reduction ``claimed`` (0.516 for 51.6 %) given ours."""
    if not math.isfinite(ours):
        return "n/a"
    if ours >= claimed / 2:
        return "holds"
    return "weaker" if ours > 0 else "not reproduced"


def spearman(x: list[float], y: list[float]) -> float:
    """Spearman's rank correlation (average ranks for ties); NaN when y is constant."""
    from scipy import stats

    if len(set(y)) < 2 or len(set(x)) < 2:
        return math.nan
    return float(stats.spearmanr(x, y).statistic)


# ---------------------------------------------------------------------- the claims
def _both(src: Sources, fn: Callable[[dict], tuple[str, str]]) -> tuple[str, str, str, str]:
    """``fn(table) -> (cell, verdict)`` on Table 5 in both conditions."""
    t5, t5a = src.table(TABLE5), src.table(TABLE5_ARTICLE)
    real, v_real = fn(t5) if t5 else (NOT_YET, "n/a")
    art, v_art = fn(t5a) if t5a else (f"{NOT_YET} (`{CMD_T5_ARTICLE}`)", "")
    return real, v_real, art, v_art


def _verdict(v_real: str, v_art: str) -> str:
    return f"realistic: {v_real}" + (f"; article's condition: {v_art}" if v_art else
                                     "; article's condition: pending")


def claim_erms_reduction(src: Sources) -> Row:
    def fn(t):
        a, b = t.get("APTSMC-APF"), t.get("ASMC")
        if not a or not b:
            return "rows missing", "n/a"
        red = 1 - a["e_rms_mean"] / b["e_rms_mean"]
        return (f"{b['e_rms_mean']:.3f} → {a['e_rms_mean']:.3f} m ({_pct(-red)})",
                verdict_reduction(0.516, red))
    real, vr, art, va = _both(src, fn)
    return Row("APTSMC-APF lowers e_RMS against ASMC in Table 5", "Section 4.2, Table 5",
               "0.318 → 0.154 m (−51.6 %)", real, art, _verdict(vr, va),
               f"`{CMD_T5}`; `{CMD_T5_ARTICLE}`")


def claim_lowest_erms(src: Sources) -> Row:
    def fn(t):
        best = min(t, key=lambda m: t[m]["e_rms_mean"])
        a = t.get("APTSMC-APF")
        if not a:
            return "row missing", "n/a"
        rank = 1 + sorted(t, key=lambda m: t[m]["e_rms_mean"]).index("APTSMC-APF")
        return (f"APTSMC-APF {a['e_rms_mean']:.3f} m, rank {rank} of {len(t)}; lowest: {best} "
                f"{t[best]['e_rms_mean']:.3f} m", "holds" if best == "APTSMC-APF" else "not reproduced")
    real, vr, art, va = _both(src, fn)
    return Row("APTSMC-APF has the lowest e_RMS of the compared methods", "Section 4.2, Table 5",
               "0.154 m, lowest of 7", real, art, _verdict(vr, va), f"`{CMD_T5}`; `{CMD_T5_ARTICLE}`")


def claim_violations(src: Sources) -> Row:
    def fn(t):
        a = t.get("APTSMC-APF")
        if not a:
            return "row missing", "n/a"
        v = a["violation_pct"]
        return f"{v:.0f} % of trials", "holds" if v == 0 else "not reproduced"
    real, vr, art, va = _both(src, fn)
    return Row("APTSMC-APF avoids safety violations in the Monte Carlo trials",
               "Section 4.2, Table 5", "0 % (100 trials)", real, art, _verdict(vr, va),
               f"`{CMD_T5}`; `{CMD_T5_ARTICLE}`")


def claim_jch(src: Sources) -> Row:
    def fn(t):
        a = t.get("APTSMC-APF")
        if not a or "ASMC" not in t:
            return "rows missing", "n/a"
        v = a["j_ch"]
        return f"{v:.2f} (÷ ASMC)", "holds (below ASMC)" if v < 1 else "not reproduced (above ASMC)"
    real, vr, art, va = _both(src, fn)
    return Row("APTSMC-APF chatters less than ASMC (J_ch ÷ ASMC)", "Table 5",
               "0.57", real, art, _verdict(vr, va), f"`{CMD_T5}`; `{CMD_T5_ARTICLE}`")


def claim_compute(src: Sources) -> Row:
    def fn(t):
        a, n = t.get("APTSMC-APF"), t.get("NMPC")
        if not a or not n:
            return "rows missing", "n/a"
        ok = a["compute_ms_mean"] < n["compute_ms_mean"]
        return (f"{a['compute_ms_mean']:.3f} vs {n['compute_ms_mean']:.2f} ms per call "
                "(machine-dependent)", "holds" if ok else "not reproduced")
    real, vr, art, va = _both(src, fn)
    return Row("APTSMC-APF needs less online computation than NMPC", "Section 4.2, Table 5",
               "0.86 vs 8.65 ms", real, art, _verdict(vr, va), f"`{CMD_T5}`; `{CMD_T5_ARTICLE}`")


def claim_emax_wave(src: Sources) -> Row:
    d = src.json(SECTIONS)
    cmd = f"`{CMD_FIG}`"
    if not d or "fig4" not in d:
        return Row("e_max reduced about 62 % against ASMC on the wave path", "Section 4.2, Fig. 4",
                   "≈ −62 %", NOT_YET, NOT_YET, "n/a", cmd)
    num = d["fig4"]["numbers"]
    cells, verdicts = [], []
    for key in ("saturated", "unsaturated"):
        w = num[key]["whole_run"]
        red = w["reduction"]
        cells.append(f"{w['asmc']:.3f} → {w['aptsmc']:.3f} m ({_pct(-red)}, whole run)")
        verdicts.append(verdict_reduction(0.62, red))
    return Row("e_max reduced about 62 % against ASMC on the wave path (representative case)",
               "Section 4.2, Fig. 4; Section 5", "≈ −62 %",
               cells[0] + " (wave-v1, 2 N limits)", cells[1] + " (no actuator limits, fig4-unsat)",
               f"with limits: {verdicts[0]}; without: {verdicts[1]} (the article states no "
               "window; results/figures/README.md lists later windows)", cmd)


def claim_predefined(src: Sources) -> Row:
    d = src.json(PREDEFINED)
    cmd = f"`{CMD_PT}`"
    if not d:
        return Row("Tracking errors converge within T1 + 2 T2 regardless of initial conditions",
                   "Section 3.1, Theorem; Section 5", "T_s ≤ T1 + 2 T2", NOT_YET, NOT_YET, "n/a", cmd)

    def within(rows, key="worst"):
        n_ok = sum(1 for r in rows if r["settled"] == 1.0 and r[key] <= r["bound"])
        return n_ok, len(rows)

    nb, tb = within(d["B_vessel_nominal"])
    sat = [r for r in d["D_vessel_saturated"] if r.get("options") == "default"]
    ns, ts = within(sat)
    settled = ", ".join(f"{100 * r['settled']:.0f} %" for r in sat)
    return Row("Tracking errors converge within T1 + 2 T2 regardless of initial conditions",
               "Section 3.1, Theorem; Section 5", "T_s ≤ T1 + 2 T2",
               f"with 2 N limits: bound met at {ns}/{ts} (T1, T2) points; settled within 60 s: "
               f"{settled} of the runs",
               f"unsaturated CyberShip II: bound met at {nb}/{tb} (T1, T2) points, with forces "
               "far beyond the actuators' (results/predefined_time/README.md)",
               f"with limits: {'holds' if ns == ts else 'not reproduced'}; without: "
               f"{'holds' if nb == tb else 'not reproduced'}", cmd)


#: Table 4 trends: (parameter, metric, claimed sign of the correlation, the article's words).
TABLE4_TRENDS = (
    ("T1", "j_ch", -1, "smaller T1: higher J_ch"),
    ("T1", "ts_mean", +1, "smaller T1: faster convergence (smaller T_s)"),
    ("T2", "ts_mean", +1, "smaller T2: smaller T_s"),
    ("T2", "j_ch", -1, "smaller T2: more chattering"),
    ("kappa2", "ts_mean", -1, "larger kappa2: stronger convergence (smaller T_s)"),
    ("kappa2", "j_ch", +1, "smaller kappa2: smoother (lower J_ch)"),
    ("b", "e_rms_mean", -1, "larger b: smaller errors"),
    ("gamma", "dmin_mean", +1, "larger gamma: larger d_min"),
    ("gamma", "e_max_mean", +1, "larger gamma: larger path deviation (e_max)"),
)


def _trend(rows, par: str, metric: str, sign: int) -> tuple[str, str]:
    """(measured cell, verdict) of one Table 4 trend on one table's rows (None: not run)."""
    if rows is None:
        return NOT_YET, "n/a"
    sel = [r for r in rows if r["parameter"] == par]
    x = [float(r["value"]) for r in sel]
    y = [float(r[metric]) for r in sel]
    rho = spearman(x, y)
    if not math.isfinite(rho):
        return f"{metric} constant over {len(x)} values", "no effect"
    return (f"Spearman ρ({par}, {metric}) = {rho:+.2f} over {len(x)} values",
            "holds" if rho * sign >= 0.5 else "not reproduced")


def claims_table4(src: Sources) -> list[Row]:
    rows, rows_art = src.rows(TABLE4), src.rows(TABLE4_ARTICLE)
    out = []
    for par, metric, sign, words in TABLE4_TRENDS:
        real, verdict = _trend(rows, par, metric, sign)
        art, verdict_art = _trend(rows_art, par, metric, sign)
        if rows_art is None:
            art, verdict_txt, cmd = f"{NOT_YET} (`{CMD_T4_ARTICLE}`)", f"realistic: {verdict}", f"`{CMD_T4}`"
        else:
            verdict_txt = f"realistic: {verdict}; article's condition: {verdict_art}"
            cmd = f"`{CMD_T4}`; `{CMD_T4_ARTICLE}`"
        out.append(Row(f"Table 4 trend: {words}", "Section 4.1, Table 4", "trend, no numbers",
                       real, art, verdict_txt, cmd))
    return out


def claim_gamma_avoidance(src: Sources) -> Row:
    d = src.json(APF_NUMBERS)
    cmd = f"`{CMD_APF}`"
    words = "Velocity modulation gives earlier and smoother avoidance than a conventional APF"
    if not d or "apf_gamma" not in d:
        return Row(words, "Section 4.3, Fig. 11", "qualitative", NOT_YET, NOT_YET, "n/a", cmd)
    num = d["apf_gamma"]["numbers"]
    cells, earlier, smoother = [], [], []
    for case in ("crossing", "head-on"):
        m, c = num[case]["modulated"], num[case]["classical"]
        cells.append(f"{case}: onset {m['onset_s']:.1f} vs {c['onset_s']:.1f} s, peak correction "
                     f"acceleration {m['corr_accel_max']:.3f} vs {c['corr_accel_max']:.3f} m/s²")
        earlier.append(m["onset_s"] < c["onset_s"])
        smoother.append(m["corr_accel_max"] < c["corr_accel_max"])
    v = ("earlier: " + ("yes" if all(earlier) else "no") + "; smoother: "
         + ("yes" if all(smoother) else "no") + " (margins small, see results/figures/README_apf.md)")
    return Row(words, "Section 4.3, Fig. 11", "qualitative",
               "; ".join(cells) + " (modulated vs classical, ctpd-apf)",
               "not run in the article's condition", v, cmd)


#: The ledger, in the order of the article's text.
CLAIMS: tuple[Callable[[Sources], Row | list[Row]], ...] = (
    claim_predefined, claim_emax_wave, claim_erms_reduction, claim_lowest_erms, claim_violations,
    claim_jch, claim_compute, claims_table4, claim_gamma_avoidance,
)


def build_rows(src: Sources) -> list[Row]:
    """Every claim's row (:data:`CLAIMS`)."""
    out: list[Row] = []
    for fn in CLAIMS:
        r = fn(src)
        out += r if isinstance(r, list) else [r]
    return out


def _cell(s: str) -> str:
    return s.replace("|", "/").replace("\n", " ")


def claims_md(rows: list[Row], src: Sources, command: str) -> str:
    """The ledger's markdown."""
    L = ["# Claims ledger: the article's quantitative claims against our results", "",
         "Xie, Liu & Li (Drones 2026, 10(6):441). Regenerated from the committed results by "
         f"`{command}` (nothing is simulated); the sources and their sha256 are in "
         "`claims_config.json`. Realistic condition: `sports-boundary-v1` (sensor noise, 2 N "
         "actuator limits, perturbed plant; results/table5). Article's condition: "
         "`sports-boundary-article-v1` (full-state feedback, no actuator limits, the article's "
         "Section 4.1; results/table5-article). Verdict rules: benchmarks/claims.py.", "",
         "| # | Claim | Where | Article | Ours, realistic | Ours, article's condition | Verdict "
         "| Command |", "|---" * 8 + "|"]
    for i, r in enumerate(rows, 1):
        L.append(f"| {i} | " + " | ".join(_cell(c) for c in (
            r.claim, r.where, r.article, r.realistic, r.article_condition, r.verdict, r.command))
            + " |")
    L += ["", "Sources read:", ""]
    for rel, sha in sorted(src.read.items()):
        L.append(f"- `{rel}`: " + (f"sha256 `{sha[:12]}`" if sha else "absent"))
    return "\n".join(L) + "\n"


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="python -m benchmarks.claims",
                      description="Regenerate results/claims.md from the committed results.")
    p.add_argument("--root", default=".", help="the project root holding results/ (default .)")
    p.add_argument("--out", default=None,
                   help=f"the ledger (default ROOT/{DEFAULT_OUT}; its config beside it)")
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    root = Path(args.root)
    if not (root / "results").is_dir():
        print(f"{parser.prog}: error: no results/ folder under --root {str(root)!r}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else root / DEFAULT_OUT
    if not out.parent.is_dir():
        print(f"{parser.prog}: error: the folder of --out {str(out)!r} does not exist", file=sys.stderr)
        return 2
    prov = collect(MODULE, argv)
    src = Sources(root)
    rows = build_rows(src)
    out.write_text(claims_md(rows, src, prov["command"]), encoding="utf-8")
    finish(prov)
    write_json(out.with_name(out.stem + "_config.json"),
               {"benchmark": MODULE, "sources": src.read, "rows": len(rows), "provenance": prov})
    print(f"claims: {len(rows)} claims; wrote {out} and {out.stem}_config.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
