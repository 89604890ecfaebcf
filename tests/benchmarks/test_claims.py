"""The claims ledger: verdict rules, rows from hand-made results, the committed ledger."""

import csv
import json
import math
from pathlib import Path

import pytest

from benchmarks import claims

ROOT = Path(__file__).resolve().parents[2]
T5_COLS = ("method", "e_rms_mean", "violation_pct", "j_ch", "compute_ms_mean")


def _table5(path: Path, rows: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(T5_COLS)
        for m, v in rows.items():
            w.writerow([m, *v])


@pytest.fixture
def root(tmp_path):
    (tmp_path / "results").mkdir()
    _table5(tmp_path / claims.TABLE5, {"ASMC": (0.4, 10, 1.0, 0.05), "NMPC": (0.3, 0, 0.2, 8.0),
                                       "APTSMC-APF": (0.5, 20, 2.0, 0.06)})
    return tmp_path


def test_verdict_reduction_rules():
    assert claims.verdict_reduction(0.516, 0.30) == "holds"
    assert claims.verdict_reduction(0.516, 0.20) == "weaker"
    assert claims.verdict_reduction(0.516, -0.1) == "not reproduced"
    assert claims.verdict_reduction(0.516, math.nan) == "n/a"


def test_spearman():
    assert claims.spearman([1, 2, 3], [3, 2, 1]) == pytest.approx(-1.0)
    assert math.isnan(claims.spearman([1, 2, 3], [5, 5, 5]))


def _by_claim(rows):
    return {r.claim: r for r in rows}


def test_rows_realistic_only(root):
    rows = claims.build_rows(claims.Sources(root))
    r = _by_claim(rows)["APTSMC-APF lowers e_RMS against ASMC in Table 5"]
    assert r.realistic == "0.400 → 0.500 m (+25.0 %)"
    assert r.verdict.startswith("realistic: not reproduced")
    assert r.article_condition.startswith(claims.NOT_YET) and claims.CMD_T5_ARTICLE in r.article_condition
    assert _by_claim(rows)["APTSMC-APF avoids safety violations in the Monte Carlo trials"].realistic == "20 % of trials"
    assert "holds" in _by_claim(rows)["APTSMC-APF needs less online computation than NMPC"].verdict
    # Sources absent are said so, not invented.
    pt = [x for x in rows if x.where.startswith("Section 3.1")][0]
    assert pt.realistic == claims.NOT_YET


def test_rows_with_the_article_condition(root):
    _table5(root / claims.TABLE5_ARTICLE, {"ASMC": (0.4, 0, 1.0, 0.05), "NMPC": (0.3, 0, 0.2, 8.0),
                                           "APTSMC-APF": (0.1, 0, 0.5, 0.06)})
    rows = _by_claim(claims.build_rows(claims.Sources(root)))
    r = rows["APTSMC-APF lowers e_RMS against ASMC in Table 5"]
    assert r.article_condition == "0.400 → 0.100 m (-75.0 %)"
    assert r.verdict == "realistic: not reproduced; article's condition: holds"
    assert rows["APTSMC-APF has the lowest e_RMS of the compared methods"].verdict.endswith("holds")
    assert rows["APTSMC-APF chatters less than ASMC (J_ch ÷ ASMC)"].article_condition == "0.50 (÷ ASMC)"


def test_table4_trends(root):
    p = root / claims.TABLE4
    p.parent.mkdir(parents=True)
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["parameter", "value", "j_ch", "ts_mean", "e_rms_mean", "dmin_mean", "e_max_mean"])
        for v in (0.8, 1.0, 1.5):
            # J_ch falls with T1 (the claim), T_s falls too (against the claim).
            w.writerow(["T1", v, 2 / v, 3 / v, 0.5, 0.6, 1.0])
    rows = claims.claims_table4(claims.Sources(root))
    t1 = [r for r in rows if "T1" in r.claim]
    assert "higher J_ch" in t1[0].claim and t1[0].verdict == "realistic: holds"
    assert t1[1].verdict == "realistic: not reproduced"


def _table4(path: Path, j_ch_of_t1) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["parameter", "value", "j_ch", "ts_mean", "e_rms_mean", "dmin_mean", "e_max_mean"])
        for v in (0.8, 1.0, 1.5):
            w.writerow(["T1", v, j_ch_of_t1(v), 1.0, 0.5, 0.6, 1.0])


def test_table4_trends_in_both_conditions(root):
    """The article's-condition column reads results/table4-article on its own: a trend can
    hold in one condition and not in the other, and a constant metric is 'no effect'."""
    _table4(root / claims.TABLE4, lambda v: 2 / v)             # J_ch falls with T1: holds
    _table4(root / claims.TABLE4_ARTICLE, lambda v: v)         # rises: not reproduced
    t1 = [r for r in claims.claims_table4(claims.Sources(root)) if "T1" in r.claim]
    jch = [r for r in t1 if "J_ch" in r.claim][0]
    assert jch.realistic == "Spearman ρ(T1, j_ch) = -1.00 over 3 values"
    assert jch.article_condition == "Spearman ρ(T1, j_ch) = +1.00 over 3 values"
    assert jch.verdict == "realistic: holds; article's condition: not reproduced"
    assert claims.CMD_T4_ARTICLE in jch.command
    ts = [r for r in t1 if "T_s" in r.claim or "settl" in r.claim.lower()][0]
    assert ts.article_condition == "ts_mean constant over 3 values"
    assert ts.verdict.endswith("article's condition: no effect")


def test_command_writes_ledger_and_config(root, capsys):
    assert claims.main(["--root", str(root)]) == 0
    md = (root / claims.DEFAULT_OUT).read_text()
    assert md.count("\n| ") >= len(claims.build_rows(claims.Sources(root)))
    cfg = json.loads((root / "results" / "claims_config.json").read_text())
    assert cfg["sources"][claims.TABLE5] and cfg["sources"][claims.TABLE5_ARTICLE] is None


def test_command_bad_root(tmp_path, capsys):
    assert claims.main(["--root", str(tmp_path)]) == 2
    assert "no results/" in capsys.readouterr().err


def _table_lines(text):
    return [ln for ln in text.splitlines() if ln.startswith("| ") or ln.startswith("- `")]


def test_committed_ledger_is_up_to_date(tmp_path):
    """results/claims.md is what the command makes from the committed results
    (rerun `python -m benchmarks.claims` after any of its sources changes)."""
    committed = (ROOT / claims.DEFAULT_OUT).read_text()
    src = claims.Sources(ROOT)
    fresh = claims.claims_md(claims.build_rows(src), src, "python -m benchmarks.claims")
    assert _table_lines(fresh) == _table_lines(committed)
