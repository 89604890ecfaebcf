"""Table 4 sensitivity sweeps: spec parsing, ctpd gains, the article's default sweeps on a
stand-in for the nested-parameter ``aptsmc-apf``, resume, bad arguments."""

import csv
import json
from dataclasses import dataclass

import pytest

from benchmarks import table4
from benchmarks.harness import TRIALS_FILE, UsageError
from controllers.ctpd import CTPD

from tests.pngcheck import assert_png

ME = __name__


@dataclass(frozen=True, kw_only=True)
class _Tracker:
    T1: float = 1.0
    T2: float = 1.0
    k2: float = 0.3
    b: float = 0.05


@dataclass(frozen=True, kw_only=True)
class _APF:
    gamma: float = 1.5


class FakeAPTSMCAPF:
    """Stands in for the wrapped ``aptsmc-apf``: parameters ``{"tracker": ..., "apf": ...}``.

    The gains map onto a computed-torque PD, so every Table 4 sweep changes the closed loop.
    """

    def __init__(self, model, dt, tracker=None, apf=None):
        self.tracker = _Tracker(**(tracker or {}))
        self.apf = _APF(**(apf or {}))
        t = self.tracker
        wn = 0.8 / (t.T1 * t.T2) * (1 + t.k2) * (1 + t.b) * (1 + 0.01 * self.apf.gamma)
        self._inner = CTPD(model, dt, omega_n=(wn, wn, 1.2 * wn))
        self.period_steps = self._inner.period_steps

    def get_params(self):
        return {"tracker": dict(vars(self.tracker)), "apf": dict(vars(self.apf))}

    def reset(self, *, seed=None):
        self._inner.reset(seed=seed)

    def step(self, obs):
        return self._inner.step(obs)


def read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_sweep_spec_parsing_and_points():
    s = table4.parse_sweep("wn=omega_n*0.5,1,2")
    assert (s.label, s.path, s.factors, s.values) == ("wn", "omega_n", (0.5, 1.0, 2.0), ())
    s = table4.parse_sweep("T1=tracker.T1:0.8,1.5")
    assert s.values == (0.8, 1.5) and not s.factors
    base = {"tracker": {"T1": 1.0, "b": 0.2}, "omega_n": [0.8, 0.8, 1.0]}
    pts = table4.sweep_points(table4.Sweep("b", "tracker.b", factors=(0.5, 1.0, 2.0)), base)
    assert [p["value"] for p in pts] == [0.1, 0.2, 0.4]
    assert [p["nominal"] for p in pts] == [False, True, False]
    assert pts[0]["params"] == {"tracker": {"T1": 1.0, "b": 0.1}, "omega_n": [0.8, 0.8, 1.0]}
    assert base["tracker"]["b"] == 0.2                       # the base is not mutated
    pts = table4.sweep_points(table4.Sweep("wn", "omega_n", factors=(0.75, 1.0)), base)
    assert pts[0]["value"] == [0.6, 0.6, 0.75]               # elementwise, cleanly rounded
    pts = table4.sweep_points(table4.Sweep("wn", "omega_n", values=(2.0,)), base)
    assert pts[1]["value"] == [2.0, 2.0, 2.0]                # a scalar sets every entry
    assert pts[0]["nominal"] and pts[0]["value"] == [0.8, 0.8, 1.0]   # nominal added, sorted in
    pts = table4.sweep_points(table4.Sweep("psi", "omega_n.2", values=(3.0,)), base)
    assert pts[1]["params"]["omega_n"] == [0.8, 0.8, 3.0]
    with pytest.raises(UsageError, match="no parameter 'tracker.k2'"):
        table4.sweep_points(table4.Sweep("k", "tracker.k2", values=(1,)), base)
    for bad in ("T1", "T1=tracker.T1", "T1=tracker.T1:", "T1=tracker.T1:a,b", "T1=x*[1,2]"):
        with pytest.raises(UsageError):
            table4.parse_sweep(bad)


def test_article_sweeps_match_the_article_ranges():
    paper = table4.paper_table4()
    assert set(paper) == {"T1", "T2", "kappa2", "b", "gamma"}
    spec = {s.label: s for s in table4.TABLE4}
    assert (min(spec["T1"].values), max(spec["T1"].values)) == (0.8, 1.5)
    assert (min(spec["T2"].values), max(spec["T2"].values)) == (0.8, 1.5)
    assert (min(spec["kappa2"].values), max(spec["kappa2"].values)) == (0.2, 0.5)
    assert (min(spec["b"].factors), max(spec["b"].factors)) == (0.5, 2.0)
    assert (min(spec["gamma"].factors), max(spec["gamma"].factors)) == (0.5, 2.0)
    assert [s.path for s in table4.TABLE4] == ["tracker.T1", "tracker.T2", "tracker.k2",
                                                 "tracker.b", "apf.gamma"]


def test_table4_with_ctpd_gains(tmp_path, capsys):
    args = ["--controller", "ctpd", "--sweep", "omega_n=omega_n*0.5,1,2", "--sweep",
            "zeta=zeta:0.7,1.0", "--quick", "--trials", "2", "--jobs", "1", "--out", str(tmp_path)]
    assert table4.main(args) == 0
    # 3 + 2 points, the nominal (omega_n x1 = zeta 1.0) shared: 4 distinct controllers.
    assert "8 trial(s) run, 0 reused" in capsys.readouterr().out
    rows = read(tmp_path / "table4.csv")
    assert [(r["parameter"], r["value"], r["nominal"]) for r in rows] == [
        ("omega_n", "[0.4, 0.4, 0.5]", "0"), ("omega_n", "[0.8, 0.8, 1.0]", "1"),
        ("omega_n", "[1.6, 1.6, 2.0]", "0"), ("zeta", "[0.7, 0.7, 0.7]", "0"),
        ("zeta", "[1.0, 1.0, 1.0]", "1")]
    assert rows[1]["e_rms_mean"] == rows[4]["e_rms_mean"]
    # Faster gains: more chattering (J_ch grows with omega_n for a PD).
    assert float(rows[0]["j_ch"]) < float(rows[1]["j_ch"]) < float(rows[2]["j_ch"])
    for f in ("table4.md", "config.json"):
        assert (tmp_path / f).stat().st_size > 0
    for f in ("table4_omega_n.png", "table4_zeta.png"):
        assert_png(tmp_path / f, (14, 6.5), 110)
    md = (tmp_path / "table4.md").read_text()
    assert "| omega_n | `omega_n` | [0.8, 0.8, 1] |" in md and "(not in the article)" in md
    assert "J_ch +" in md
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["nominal_params"]["omega_n"] == [0.8, 0.8, 1.0]
    assert [p["factor"] for p in cfg["sweeps"][0]["points"]] == [0.5, 1.0, 2.0]
    # Resume, one sweep only: nothing reruns.
    assert table4.main([*args, "--only", "zeta"]) == 0
    assert "0 trial(s) run, 4 reused" in capsys.readouterr().out
    assert len((tmp_path / TRIALS_FILE).read_text().splitlines()) == 8
    assert {r["parameter"] for r in read(tmp_path / "table4.csv")} == {"zeta"}


def test_default_sweeps_on_nested_params(tmp_path):
    """The article's five sweeps resolve on any controller with aptsmc-apf's parameter layout
    (b0 and gamma0 from its get_params(), --params applied) and run through the harness."""
    from usvopt.model import VesselModel

    base = FakeAPTSMCAPF(VesselModel(), 0.01, apf={"gamma": 2.0}, tracker={"T1": 1.1}).get_params()
    pts = {s.label: table4.sweep_points(s, base) for s in table4.TABLE4}
    assert [p["value"] for p in pts["T1"]] == [0.8, 0.9, 1.0, 1.1, 1.2, 1.5]   # nominal added
    assert [p["nominal"] for p in pts["T1"]] == [False, False, False, True, False, False]
    assert [p["value"] for p in pts["T2"]] == [0.8, 0.9, 1.0, 1.2, 1.5]
    assert [p["value"] for p in pts["kappa2"]] == [0.2, 0.25, 0.3, 0.4, 0.5]
    assert [p["value"] for p in pts["b"]] == [0.025, 0.0375, 0.05, 0.075, 0.1]
    assert [p["value"] for p in pts["gamma"]] == [1.0, 1.5, 2.0, 3.0, 4.0]
    assert pts["gamma"][0]["params"] == {"tracker": dict(base["tracker"]), "apf": {"gamma": 1.0}}

    out = tmp_path / "t4"
    params = '{"apf": {"gamma": 2.0}, "tracker": {"T1": 1.1}}'
    assert table4.main(["--controller", f"{ME}:FakeAPTSMCAPF", "--params", params, "--only", "T1,gamma",
                        "--quick", "--trials", "1", "--jobs", "1", "--out", str(out)]) == 0
    rows = read(out / "table4.csv")
    assert [r["parameter"] for r in rows] == ["T1"] * 6 + ["gamma"] * 5
    assert [json.loads(r["value"]) for r in rows if r["parameter"] == "gamma"] == [1.0, 1.5, 2.0, 3.0, 4.0]
    # 11 points, the nominal shared by both sweeps: 10 distinct controllers.
    assert len((out / TRIALS_FILE).read_text().splitlines()) == 10
    md = (out / "table4.md").read_text()
    assert "smaller T1: faster sliding-phase convergence" in md     # the article's observation
    assert "larger gamma: larger d_min" in md
    for lab in ("T1", "gamma"):
        assert (out / f"table4_{lab}.png").exists()


BAD = [
    (["--controller", "nope-apf"], "unknown controller 'nope-apf'"),
    (["--controller", "ctpd"], "no parameter 'tracker.T1'"),
    (["--controller", "ctpd", "--sweep", "x=omega_n"], "--sweep takes LABEL=PATH"),
    (["--controller", "ctpd", "--sweep", "x=nope:1,2"], "no parameter 'nope'"),
    (["--controller", "ctpd", "--params", "{bad", "--sweep", "x=zeta:1"], "--params: invalid JSON"),
    (["--controller", "ctpd", "--sweep", "x=zeta:-1"], "CTPDParams.zeta"),
    (["--controller", "ctpd", "--sweep", "x=zeta:1", "--only", "y"], "--only: no sweep 'y'"),
    (["--controller", "ctpd", "--sweep", "x=zeta:1", "--sweep", "x=omega_n:1"], "given twice"),
    (["--controller", "ctpd", "--sweep", "x=zeta:1", "--scenario", "nope"], "unknown scenario"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[m for _a, m in BAD])
def test_bad_arguments_exit_2_with_one_line(args, message, tmp_path, capsys):
    assert table4.main([*args, "--quick", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()
