"""Tuning per condition (issue 17 item 3): ``benchmarks.training.tune --scenario``, the
``aptsmc-tuned`` entry and ``aptsmc-tuned-apf``, and the rows' tuned defaults per condition
(``benchmarks.harness.rows.tuned_params``)."""

import json
from pathlib import Path
from types import SimpleNamespace

import pytest

import controllers
from benchmarks import table5
from benchmarks.harness import rows
from benchmarks.harness.runner import prepare
from benchmarks.training import tune
from controllers import apf_wrap, smc
from controllers.aptsmc import APTSMCParams
from usvopt.model import VesselModel

ROOT = Path(__file__).resolve().parents[2]
ARTICLE = "sports-boundary-article-v1"


# ---------------------------------------------------------------------- the tuning entries
def test_aptsmc_tuned_searches_every_design_parameter_and_aptsmc_keeps_the_articles():
    box = tune.SPACES["aptsmc-tuned"]
    assert {"T1", "T2", "k1", "k2", "a1", "a2"} <= set(box)
    assert set(tune.SPACES["aptsmc"]) < set(box)
    assert box["T1"][:2] == (0.8, 100.0) and box["T1"][2] == "log" and box["T2"] == box["T1"]
    assert all(0.0 < box[k][0] < box[k][1] < 1.0 for k in ("k1", "k2"))
    # the article's entry keeps T1 = T2 = 1, kappa = 0.3 fixed
    assert all(k not in tune.SPACES["aptsmc"] for k in ("T1", "T2", "k1", "k2"))
    assert tune.BASE["aptsmc"]["T1"] == tune.BASE["aptsmc"]["T2"] == 1.0
    # every APTSMC parameter is either searched or fixed, never left to a data file's default
    fields = set(APTSMCParams.__dataclass_fields__)
    given = set(box) | set(tune.BASE["aptsmc-tuned"])
    assert {"T1", "T2", "k1", "k2", "a1", "a2", "b1", "b2", "b", "sigma", "K0", "phi", "delta",
            "adapt_deadzone"} <= given <= fields
    # candidate 0 is the article's design with the realistic aptsmc winner
    hand = tune.candidates("aptsmc-tuned", 4, 1001)[0]
    assert (hand["T1"], hand["T2"], hand["k1"], hand["k2"]) == (1.0, 1.0, 0.3, 0.3)
    for c in tune.candidates("aptsmc-tuned", 16, 1001)[1:]:
        for k, (lo, hi, _) in box.items():
            assert lo * (1 - 1e-3) <= c[k] <= hi * (1 + 1e-3)


def test_conditions_and_their_data_folders():
    assert set(tune.CONDITIONS) == {"sports-boundary-v1", ARTICLE}
    assert tune.data_dir("sports-boundary-v1") == ROOT / "controllers" / "data"
    assert tune.data_dir(ARTICLE) == ROOT / "controllers" / "data" / "article"
    real, art = tune.scenario(None), tune.scenario(None, ARTICLE)
    assert real.obstacles is None and art.obstacles is None
    assert real.noise is not None and art.noise is None
    assert real.saturation and not art.saturation
    assert tune._key("asmc", {}, 0, None) != tune._key("asmc", {}, 0, None, ARTICLE)


def test_unknown_scenario_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        tune.main(["--scenario", "wave-v1", "--quick"])
    assert exc.value.code == 2 and "--scenario" in capsys.readouterr().err


def test_quick_run_per_condition_keeps_earlier_entries(tmp_path):
    out = tmp_path / "art"
    argv = ["--quick", "--scenario", ARTICLE, "--workers", "1", "--out", str(out)]
    assert tune.main([*argv, "--controllers", "aptsmc-tuned"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["scenario"]["id"] == ARTICLE and cfg["scenario"]["noise"] is False
    assert set(cfg["results"]["aptsmc-tuned"]["params"]) == set(tune.SPACES["aptsmc-tuned"])
    first = cfg["results"]["aptsmc-tuned"]
    # a second run of another entry keeps the first (same code: no re-evaluation)
    n_evals = len((out / "evals.jsonl").read_text().splitlines())
    assert tune.main([*argv, "--controllers", "fsmc"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert list(cfg["results"]) == ["aptsmc-tuned", "fsmc"]
    assert cfg["results"]["aptsmc-tuned"] == first
    assert len((out / "evals.jsonl").read_text().splitlines()) == n_evals + 4   # 3 candidates x 1 trial, 1 refined x 1
    summary = (out / "summary.md").read_text()
    assert "| aptsmc-tuned |" in summary and "| fsmc |" in summary
    # another scenario length: nothing is kept
    assert tune.main([*argv, "--controllers", "fsmc", "--duration", "5"]) == 0
    assert list(json.loads((out / "config.json").read_text())["results"]) == ["fsmc"]


def test_earlier_entry_of_other_code_is_kept_only_if_it_reproduces(tmp_path, capsys):
    out = tmp_path / "real"
    argv = ["--quick", "--workers", "1", "--out", str(out)]
    assert tune.main([*argv, "--controllers", "asmc"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    # pretend asmc ran with other code: its records must be re-evaluated and match
    cfg["results"]["asmc"]["run"]["code_hash"] = "other"
    log = [json.loads(x) for x in (out / "evals.jsonl").read_text().splitlines()]
    for r in log:
        r["key"] = "old-" + r["key"]
    (out / "config.json").write_text(json.dumps(cfg))
    (out / "evals.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    assert tune.main([*argv, "--controllers", "fsmc"]) == 0
    kept = json.loads((out / "config.json").read_text())["results"]["asmc"]
    assert kept["verified"] == {"trials": [0], "code_hash": tune._CODE, "max_rel_score_diff": 0.0,
                                "rtol": 1e-9}
    # a record that does not reproduce is dropped, with a message
    cfg = json.loads((out / "config.json").read_text())
    cfg["results"]["asmc"].pop("verified")
    (out / "config.json").write_text(json.dumps(cfg))
    log = [json.loads(x) for x in (out / "evals.jsonl").read_text().splitlines()]
    log = [r for r in log if r["key"].startswith("old-") or r["controller"] != "asmc"]
    for r in log:
        if r["controller"] == "asmc":
            r["score"] *= 1 + 1e-6
    (out / "evals.jsonl").write_text("".join(json.dumps(r) + "\n" for r in log))
    capsys.readouterr()
    assert tune.main([*argv, "--controllers", "fsmc"]) == 0
    assert "asmc's earlier result does not reproduce" in capsys.readouterr().err
    assert "asmc" not in json.loads((out / "config.json").read_text())["results"]


# ---------------------------------------------------------------------- the tuned row
def test_aptsmc_tuned_apf_loads_the_tuned_entry_and_the_user_overrides():
    assert rows.TABLE5_ROWS["aptsmc-tuned-apf"] == "APTSMC-APF (tuned)"
    names = list(rows.TABLE5_ROWS)
    assert names.index("aptsmc-tuned-apf") == names.index("aptsmc-apf") + 1
    tuned = smc.load_tuned("aptsmc-tuned")
    ctrl = controllers.make("aptsmc-tuned-apf", VesselModel(), 0.01)
    assert ctrl.name == "aptsmc-tuned-apf"
    inner = ctrl.get_params()["tracker"]
    for k, v in tuned.items():
        assert inner[k] == v
    inner = controllers.make("aptsmc-tuned-apf", VesselModel(), 0.01,
                             tracker={"T1": 7.0}).get_params()["tracker"]
    assert inner["T1"] == 7.0 and inner["T2"] == tuned.get("T2", 1.0)
    with pytest.raises(ValueError, match="APTSMCTunedAPF.tracker must be a dict"):
        controllers.make("aptsmc-tuned-apf", VesselModel(), 0.01, tracker=3)


def test_committed_defaults_per_condition_cover_each_box():
    for cond in tune.CONDITIONS:
        tag = tune.CONDITIONS[cond]
        for n in tune.SPACES:
            f = tune.data_dir(cond) / f"{n}.json"
            doc = json.loads(f.read_text())
            assert doc.get("condition", cond) == cond, f
            assert set(doc["params"]) == set(tune.SPACES[n]), f
            assert smc.load_tuned(n, tag) == doc["params"]
            res = json.loads((ROOT / "results" / "tuning" / cond / "config.json").read_text()
                             )["results"][n]
            if res["params"] != doc["params"]:
                # Only where the landscape is flat (the realistic aptsmc, whose candidates all
                # saturate; results/tuning/README.md): the committed default is then one of
                # the refined candidates, within 0.1 % of the winner's score.
                i = next(int(k) for k in res["refined"]
                         if tune.candidates(n, len(res["stage1_scores"]) - 1, 1001)[int(k)]
                         == doc["params"])
                assert res["refined"][str(i)] <= res["score"] * 1.001, f


def test_bound_note():
    spec = SimpleNamespace(used={"tracker": {"T1": 2.0, "T2": 5.0}, "apf": {}})
    assert table5.bound_note(spec) == " (T1 + 2 T2 = 12 s)"
    cbf = SimpleNamespace(used={"tracker": {"tracker": {"T1": 1.0, "T2": 1.0}, "apf": {}}})
    assert table5.bound_note(cbf) == " (T1 + 2 T2 = 3 s)"
    assert table5.bound_note(SimpleNamespace(used={"tracker": {"lam": 1.0}})) == ""
    assert table5.bound_note(SimpleNamespace(used={"q_pose": [1, 1, 1]})) == ""


# ---------------------------------------------------------------------- rows per condition
def test_tuned_params_per_condition(monkeypatch):
    files = {("asmc", "article"): {"lam": 2.0, "k": 3.0},
             ("aptsmc-tuned", "article"): {"T1": 9.0},
             ("aptsmc", "article"): {"b": 0.5},
             ("aptsmc-apf-side", "article"): {"apf": {"side_lag": 0.5, "inflation": 0.55}}}
    monkeypatch.setattr(smc, "load_tuned", lambda n, c="": dict(files.get((n, c), {})))
    # the realistic condition: the controllers' own defaults, nothing added
    assert rows.tuned_params("asmc-apf", "sports-boundary-v1", {"apf": {"gamma": 2.0}}) == {
        "apf": {"gamma": 2.0}}
    assert rows.tuned_params("asmc-apf", ARTICLE) == {"tracker": {"lam": 2.0, "k": 3.0}}
    # the user's values win key by key, other layers pass through
    assert rows.tuned_params("asmc-apf", ARTICLE, {"tracker": {"k": 1.0}, "apf": {"gamma": 2.0}}) == {
        "tracker": {"lam": 2.0, "k": 1.0}, "apf": {"gamma": 2.0}}
    assert rows.tuned_params("asmc", ARTICLE, {"lam": 0.3}) == {"lam": 0.3, "k": 3.0}
    # the tuned row reads its own entry, not aptsmc's
    assert rows.tuned_params("aptsmc-tuned-apf", ARTICLE) == {"tracker": {"T1": 9.0}}
    assert rows.tuned_params("aptsmc-apf", ARTICLE) == {"tracker": {"b": 0.5}}
    # the CBF rows wrap an APF row: nested
    assert rows.tuned_params("aptsmc-cbf", ARTICLE) == {"tracker": {"tracker": {"b": 0.5}}}
    # a wrapper's own entry sets its layer's fields, under the user's key by key; a bad
    # value is left to the wrapper's own error
    assert rows.tuned_params("aptsmc-apf-side", ARTICLE) == {
        "tracker": {"b": 0.5}, "apf": {"side_lag": 0.5, "inflation": 0.55}}
    assert rows.tuned_params("aptsmc-apf-side", ARTICLE, {"apf": {"inflation": 0.6}}) == {
        "tracker": {"b": 0.5}, "apf": {"side_lag": 0.5, "inflation": 0.6}}
    assert rows.tuned_params("aptsmc-apf-side", ARTICLE, {"apf": 3}) == {
        "tracker": {"b": 0.5}, "apf": 3}
    assert rows.tuned_params("aptsmc-apf-side", "sports-boundary-v1") == {}
    # no tuned file (MPC, RL), a bad tracker value or an unknown name: unchanged
    assert rows.tuned_params("nmpc", ARTICLE, {"N": 5}) == {"N": 5}
    assert rows.tuned_params("rl-apf", ARTICLE) == {}
    assert rows.tuned_params("asmc-apf", ARTICLE, {"tracker": 3}) == {"tracker": 3}
    assert rows.tuned_params("no-such-row", ARTICLE, {"a": 1}) == {"a": 1}
    assert rows.tuned_folder(ARTICLE) == "controllers/data/article"
    assert rows.tuned_folder("sports-boundary-v1") == "controllers/data"


def test_rows_in_the_article_condition_run_on_its_tuned_defaults():
    """What table5 --scenario sports-boundary-article-v1 builds: the article's winners, as
    explicit parameters (config.json's params_given), the realistic ones otherwise."""
    art = smc.load_tuned("asmc", "article")
    assert art and art != smc.load_tuned("asmc")
    spec = prepare("asmc-apf", rows.tuned_params("asmc-apf", ARTICLE), dt=0.01)
    assert spec.params == {"tracker": art}
    assert all(spec.used["tracker"][k] == v for k, v in art.items())
    real = prepare("asmc-apf", rows.tuned_params("asmc-apf", "sports-boundary-v1"), dt=0.01)
    assert real.params == {}
    assert all(real.used["tracker"][k] == v for k, v in smc.load_tuned("asmc").items())
    assert real.hash != spec.hash
    tuned = prepare("aptsmc-tuned-apf", rows.tuned_params("aptsmc-tuned-apf", ARTICLE), dt=0.01)
    t = smc.load_tuned("aptsmc-tuned", "article")
    assert all(tuned.used["tracker"][k] == v for k, v in t.items())
    assert table5.bound_note(tuned) == f" (T1 + 2 T2 = {t['T1'] + 2 * t['T2']:.3g} s)"
    # APTSMC-side: the side rows' safety defaults in the article's condition only
    # (controllers/data/article/aptsmc-apf-side.json), passing = "colreg" and the activation
    # along the path otherwise
    side = {k: v for k, v in apf_wrap.APFSideWrapper.apf_defaults.items()
            if k not in ("passing", "side_path_active")}
    art_side = prepare("aptsmc-apf-side", rows.tuned_params("aptsmc-apf-side", ARTICLE), dt=0.01)
    assert art_side.params["apf"] == {**side, "side_path_active": 0.0}
    assert all(art_side.used["apf"][k] == v for k, v in side.items())
    assert art_side.used["apf"]["passing"] == "colreg"
    assert "side_path_active" not in art_side.used["apf"]      # off: left out of the hash
    real_side = prepare("aptsmc-apf-side", rows.tuned_params("aptsmc-apf-side",
                                                             "sports-boundary-v1"), dt=0.01)
    assert real_side.params == {} and real_side.used["apf"]["passing"] == "colreg"
    assert real_side.used["apf"].get("side_lag", 0.0) == 0.0   # the off options are left out
    assert real_side.used["apf"]["side_path_active"] == 1.0
    # ASMC-, NFTSMC- and FSMC-side: the activation along the path in the realistic condition
    # only (their entries controllers/data/article/<row>.json turn it off); RL-side never
    for row, want in (("asmc-apf-side", 1.0), ("nftsmc-apf-side", 1.0), ("fsmc-apf-side", 1.0),
                      ("rl-apf-side", None)):
        for sc in (ARTICLE, "sports-boundary-v1"):
            used = prepare(row, rows.tuned_params(row, sc), dt=0.01).used["apf"]
            assert used.get("side_path_active") == (want if sc != ARTICLE else None), (row, sc)
            assert used["brake_gain"] == (0.0 if row in ("fsmc-apf-side", "rl-apf-side") else 0.5)


# ---------------------------------------------------------------------- determinism
@pytest.mark.slow
@pytest.mark.parametrize("condition", list(tune.CONDITIONS))
def test_committed_winners_reproduce(condition):
    """Each committed winner's stage-1 trial 0, rerun by today's code, reproduces its latest
    record in results/tuning/<condition>/evals.jsonl (to 1e-9 of the score: the realistic
    baselines' records were made on another host, whose NumPy trigonometry differs in the last
    bits, usvopt/scenarios.py)."""
    folder = ROOT / "results" / "tuning" / condition
    cfg = json.loads((folder / "config.json").read_text())
    log = [json.loads(x) for x in (folder / "evals.jsonl").read_text().splitlines()]
    for n, res in cfg["results"].items():
        p = res["full_params"]
        old = [r for r in log if r["controller"] == n and r["params"] == p and r["index"] == 0][-1]
        new = tune._evaluate((n, 0, p, 0, None, condition))
        assert new["score"] == pytest.approx(old["score"], rel=1e-9, abs=0.0), n
