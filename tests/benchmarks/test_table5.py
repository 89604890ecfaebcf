"""Table 5 harness: determinism, resume, plug-ins, bad arguments, failures, Dask.

Every run uses the --quick scenario (30 s) and 2-4 trials. Plug-in controllers are defined
here and given to the harness as ``tests.benchmarks.test_table5:Class``; worker processes
import them by that path, as they would a user's module.
"""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import controllers
from benchmarks import table5
from benchmarks.harness import TABLE5_ROWS, TRIALS_FILE, params_hash, provenance, runner
from controllers.base import BaseController
from usvopt.errordyn import ErrorDynamics
from usvopt.fastcall import FastFunction
from usvopt.interface import Command

from tests.pngcheck import assert_png

ROOT = Path(__file__).resolve().parents[2]
ME = __name__


class PlainPD:
    """A plug-in that inherits nothing (structural protocol), has no get_params, runs at 20 Hz."""

    period_steps = 5

    def __init__(self, model, dt, kp=0.64, kd=1.6):
        ed = ErrorDynamics(model)
        self.kp, self.kd = float(kp), float(kd)
        self._errors = FastFunction(ed.errors)
        self._tau = FastFunction(ed.tau_from_accel)

    def reset(self, *, seed=None):
        pass

    def step(self, obs):
        args = (obs.x, obs.eta_d, obs.eta_d_dot, obs.eta_d_ddot)
        e, e_dot = self._errors(*args)
        return Command(self._tau(*args, -self.kp * e - self.kd * e_dot).copy(), {"iters": 3.0})


class Exploding(BaseController):
    """Raises in step() after 1 s."""

    def step(self, obs):
        if obs.t > 1.0:
            raise RuntimeError("solver exploded")
        return Command(np.zeros(3))


class Unbuildable:
    """Raises in its constructor (a RuntimeError: a failed controller, not a bad argument)."""

    period_steps = 1

    def __init__(self, model, dt):
        raise RuntimeError("licence server unreachable")


PD = f"{ME}:PlainPD"
# The companion runs are covered by tests/benchmarks/test_conditions.py; these tests count
# the trials with obstacles.
QUICK = ["--quick", "--trials", "2", "--no-companion"]


def run5(out, *args, jobs=1):
    return table5.main(["--out", str(out), "--jobs", str(jobs), *QUICK, *args])


def read_csv(path, drop_timing=True):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if drop_timing:
        for r in rows:
            for c in table5.TIMING_COLUMNS:
                r.pop(c)
    return rows


def lines(path):
    return Path(path).read_text().splitlines()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """One uninterrupted serial run of ctpd and the plug-in: the table the others must equal."""
    out = tmp_path_factory.mktemp("ref")
    assert run5(out, "--controllers", f"ctpd,{PD}") == 0
    return out


def test_outputs_and_columns(reference):
    for f in ("trials.jsonl", "table5.csv", "table5.md", "config.json"):
        assert (reference / f).stat().st_size > 0, f
    assert_png(reference / "table5.png", (20, 7.5), 120)   # 2 x 5 panels
    header = lines(reference / "table5.csv")[0].split(",")
    assert header == list(table5.CSV_COLUMNS)
    rows = read_csv(reference / "table5.csv")
    assert [r["method"] for r in rows] == ["ctpd", PD]   # the plug-in is a row, by its path
    assert all(r["n_trials"] == "2" and r["n_failed"] == "0" for r in rows)
    recs = [json.loads(x) for x in lines(reference / TRIALS_FILE)]
    assert len(recs) == 4
    assert {r["index"] for r in recs} == {0, 1}
    pd_rec = next(r for r in recs if r["controller"] == PD)
    assert pd_rec["control_period"] == pytest.approx(0.05)
    assert pd_rec["telemetry"]["iters"] == {"mean": 3.0, "max": 3.0}
    cfg = json.loads((reference / "config.json").read_text())
    assert cfg["scenario"]["overrides"] == {"duration": 30.0}
    assert cfg["trials"] == 2 and cfg["seed"] == 0
    assert [c["name"] for c in cfg["controllers"]] == ["ctpd", PD]
    assert cfg["controllers"][0]["params"]["omega_n"] == [0.8, 0.8, 1.0]
    assert cfg["provenance"]["command"].startswith("python -m benchmarks.table5 --out")
    md = (reference / "table5.md").read_text()
    # One table row per method, carrying the CSV's values (e_RMS mean +- std, 3 decimals).
    for r in read_csv(reference / "table5.csv"):
        row = [x for x in md.splitlines() if x.startswith(f"| {r['method']} | ")]
        assert len(row) >= 1, r["method"]
        assert f"{float(r['e_rms_mean']):.3f} ± {float(r['e_rms_std']):.3f}" in row[0]
        assert f"| {r['n_failed']}/{r['n_trials']} |" in row[0]
    assert "| 50 |" in md                          # the plug-in's control period [ms]
    assert "J_ch [N/s]" in md and "ASMC is not in this run" in md
    assert "the reference is the first row, ctpd" in md
    assert cfg["scenario"]["fingerprint"] in md


def test_table_matches_records(reference):
    """The CSV statistics are the documented aggregates of trials.jsonl."""
    recs = [json.loads(x) for x in lines(reference / TRIALS_FILE)]
    ctpd = sorted((r for r in recs if r["controller"] == "ctpd"), key=lambda r: r["index"])
    row = read_csv(reference / "table5.csv")[0]
    e = np.array([r["metrics"]["e_rms"] for r in ctpd])
    assert float(row["e_rms_mean"]) == pytest.approx(e.mean(), rel=1e-5)
    assert float(row["e_rms_std"]) == pytest.approx(e.std(ddof=1), rel=1e-5)
    v = np.array([r["metrics"]["violation"] for r in ctpd])
    assert float(row["violation_pct"]) == pytest.approx(100 * v.mean())


def test_determinism_across_jobs(reference, tmp_path):
    assert run5(tmp_path, "--controllers", f"ctpd,{PD}", jobs=2) == 0
    assert read_csv(tmp_path / "table5.csv") == read_csv(reference / "table5.csv")
    # Byte-identical once the wall-clock columns are removed.
    def strip(p):
        idx = [i for i, c in enumerate(table5.CSV_COLUMNS) if c not in table5.TIMING_COLUMNS]
        return [",".join(np.array(x.split(","))[idx]) for x in lines(p)]
    assert strip(tmp_path / "table5.csv") == strip(reference / "table5.csv")


def test_resume_after_truncation(reference, tmp_path):
    assert run5(tmp_path, "--controllers", f"ctpd,{PD}") == 0
    full = lines(tmp_path / TRIALS_FILE)
    # An interruption: one trial kept, the second cut mid-line, the rest never written.
    (tmp_path / TRIALS_FILE).write_text(full[0] + "\n" + full[1][:40])
    assert run5(tmp_path, "--controllers", f"ctpd,{PD}") == 0
    after = lines(tmp_path / TRIALS_FILE)
    assert len(after) == 4 and after[0] == full[0]
    assert all(json.loads(x) for x in after)            # the partial line is gone
    assert read_csv(tmp_path / "table5.csv") == read_csv(reference / "table5.csv")


@pytest.mark.slow
def test_resume_after_kill(tmp_path):
    """Kill a real run mid-way (SIGKILL), rerun: the table equals an uninterrupted run's."""
    args = ["--controllers", "ctpd", "--quick", "--trials", "10", "--jobs", "1"]
    proc = subprocess.Popen([sys.executable, "-m", "benchmarks.table5", "--out", str(tmp_path / "a"), *args],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    path = tmp_path / "a" / TRIALS_FILE
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= 2:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_killed = path.read_bytes().count(b"\n")
    assert 2 <= n_killed < 10, f"the run was not interrupted mid-way ({n_killed} lines)"
    assert table5.main(["--out", str(tmp_path / "a"), *args]) == 0
    assert len(lines(path)) == 10
    assert table5.main(["--out", str(tmp_path / "b"), *args]) == 0
    assert read_csv(tmp_path / "a" / "table5.csv") == read_csv(tmp_path / "b" / "table5.csv")


def test_changed_params_rerun_only_that_controller(reference, tmp_path, capsys):
    for f in (TRIALS_FILE,):
        (tmp_path / f).write_bytes((reference / f).read_bytes())
    capsys.readouterr()
    assert run5(tmp_path, "--controllers", f"ctpd,{PD}", "--params", 'ctpd={"omega_n": [1.2, 1.2, 1.5]}') == 0
    assert "2 trial(s) run, 2 reused" in capsys.readouterr().out
    recs = [json.loads(x) for x in lines(tmp_path / TRIALS_FILE)]
    assert len(recs) == 6
    new = recs[4:]
    assert {r["controller"] for r in new} == {"ctpd"}
    assert {r["params"]["omega_n"] == [1.2, 1.2, 1.5] for r in new} == {True}
    old, now = read_csv(reference / "table5.csv"), read_csv(tmp_path / "table5.csv")
    assert now[1] == old[1] and now[0] != old[0]
    # Giving the defaults explicitly is the same controller: nothing reruns.
    assert run5(tmp_path, "--controllers", "ctpd", "--params", 'ctpd={"omega_n": [0.8, 0.8, 1.0]}') == 0
    assert "0 trial(s) run, 2 reused" in capsys.readouterr().out


def test_more_trials_and_other_seed_run_only_whats_new(reference, tmp_path, capsys):
    (tmp_path / TRIALS_FILE).write_bytes((reference / TRIALS_FILE).read_bytes())
    capsys.readouterr()
    assert table5.main(["--out", str(tmp_path), "--jobs", "1", "--quick", "--no-companion", "--trials", "3",
                        "--controllers", "ctpd"]) == 0
    out = capsys.readouterr()
    assert "1 trial(s) run, 2 reused" in out.out
    assert out.err == ""                               # no progress bar when not a terminal
    assert table5.main(["--out", str(tmp_path), "--jobs", "1", "--quick", "--no-companion", "--trials", "1",
                        "--controllers", "ctpd", "--seed", "7"]) == 0
    assert "1 trial(s) run, 0 reused" in capsys.readouterr().out


def test_failing_controllers_are_counted_not_fatal(tmp_path):
    assert run5(tmp_path, "--controllers", f"ctpd,{ME}:Exploding") == 0
    rows = {r["method"]: r for r in read_csv(tmp_path / "table5.csv", drop_timing=False)}
    assert rows["ctpd"]["n_failed"] == "0"
    r = rows[f"{ME}:Exploding"]
    assert r["n_trials"] == "2" and r["n_failed"] == "2"
    assert r["e_rms_mean"] == "nan"
    recs = [json.loads(x) for x in lines(tmp_path / TRIALS_FILE)]
    st = {r["status"] for r in recs if r["controller"].endswith("Exploding")}
    assert st == {"failed: controller raised RuntimeError: solver exploded"}
    md = (tmp_path / "table5.md").read_text()
    assert "| 0-1 (2) | failed: controller raised RuntimeError: solver exploded |" in md


def test_unbuildable_controller_is_a_bad_argument(tmp_path, capsys):
    """Every controller is built once in the main process before any trial: one that cannot
    be built stops the run with one line (exit 2), nothing run or written."""
    assert run5(tmp_path / "o", "--controllers", f"ctpd,{ME}:Unbuildable") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "cannot be built: RuntimeError: licence server unreachable" in err
    assert not (tmp_path / "o").exists()


def test_paired_normalisation_with_asmc_row(tmp_path, monkeypatch):
    """With ASMC and APTSMC-APF registered (stand-ins here), the defaults run the Table 5 rows
    in the article's order, normalise J by ASMC and pair against APTSMC-APF."""
    # Only the two stand-ins are Table 5 rows here, whatever else is registered today.
    reg = {"ctpd": controllers.REGISTRY["ctpd"], "asmc-apf": PD, "aptsmc-apf": "controllers.ctpd:CTPD"}
    monkeypatch.setattr(controllers.registry, "REGISTRY", reg)
    monkeypatch.setattr(controllers, "REGISTRY", controllers.registry.REGISTRY)
    assert table5.main(["--out", str(tmp_path), "--jobs", "1", "--quick", "--no-companion", "--trials", "2"]) == 0
    rows = read_csv(tmp_path / "table5.csv")
    assert [r["method"] for r in rows] == ["ASMC", "APTSMC-APF"]
    assert rows[0]["j_ch"] == "1" and rows[0]["j_tau"] == "1"
    recs = [json.loads(x) for x in lines(tmp_path / TRIALS_FILE)]
    ratio = np.mean([
        next(r for r in recs if r["controller"] == "aptsmc-apf" and r["index"] == i)["metrics"]["j_ch"]
        / next(r for r in recs if r["controller"] == "asmc-apf" and r["index"] == i)["metrics"]["j_ch"]
        for i in range(2)])
    assert float(rows[1]["j_ch"]) == pytest.approx(ratio, rel=1e-5)
    md = (tmp_path / "table5.md").read_text()
    assert "J_ch (÷ ASMC)" in md and "normalised by ASMC on the same trial" in md
    assert "## Paired differences against APTSMC-APF" in md
    assert "| *article* | *0.318 ± 0.047*" in md       # the article's ASMC row beside ours


BAD = [
    (["--controllers", "nope"], "unknown controller 'nope'"),
    (["--controllers", "ctpd", "--trials", "0"], "--trials: must be >= 1"),
    (["--controllers", "ctpd", "--scenario", "lake-v9"], "unknown scenario 'lake-v9'"),
    (["--controllers", "ctpd", "--params", "ctpd={oops"], "--params ctpd: invalid JSON"),
    (["--controllers", "ctpd", "--params", "ctpd=[1, 2]"], "must be a JSON object"),
    (["--controllers", "ctpd", "--params", 'asmc={"k": 1}'], "'asmc', which is not in --controllers"),
    (["--controllers", "ctpd", "--params", 'ctpd={"omega_n": [-1, 1, 1]}'], "CTPDParams.omega_n"),
    (["--controllers", "ctpd", "--params", 'ctpd={"kp": 1}'], "unknown parameter 'kp'"),
    (["--controllers", "ctpd,ctpd"], "listed twice"),
    (["--controllers", "no_such_module_xyz:Cls"], "cannot import controller module"),
    (["--controllers", "ctpd", "--jobs", "0"], "--jobs: must be >= 1"),
    (["--controllers", "ctpd", "--executor", "localhost"], "Dask scheduler address"),
    (["--controllers", "ctpd", "--bogus"], "unrecognized arguments"),
]


@pytest.mark.parametrize("args,message", BAD, ids=[m for _a, m in BAD])
def test_bad_arguments_exit_2_with_one_line(args, message, tmp_path, capsys):
    rc = table5.main(["--out", str(tmp_path / "o"), "--quick", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert message in err
    assert not (tmp_path / "o").exists()              # nothing created on a bad argument


def test_help_exits_0(capsys):
    assert table5.main(["--help"]) == 0
    assert "--controllers" in capsys.readouterr().out


def test_unwritable_out_dir(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    assert table5.main(["--out", str(blocker / "sub"), "--quick", "--controllers", "ctpd"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot write to output directory" in err


def test_progress_bar_draws_counts_and_eta():
    import io

    buf = io.StringIO()
    bar = runner.Progress({"A": 2, "B": 2}, {"A": 1, "B": 0}, enabled=True, stream=buf)
    bar.update("B")
    bar.close()
    text = buf.getvalue()
    assert "[2/4]" in text and "A 1/2" in text and "B 1/2" in text and "ETA" in text
    silent = io.StringIO()
    runner.Progress({"A": 1}, {}, enabled=False, stream=silent).update("A")
    assert silent.getvalue() == ""


def _distributed():
    """``distributed``: a declared test extra (usvopt[distributed]) that CI installs, so required
    there (an ImportError fails the test); elsewhere a missing install skips."""
    if os.environ.get("CI"):
        import distributed
        return distributed
    return pytest.importorskip("distributed")


def test_dask_executor(reference, tmp_path):
    distributed = _distributed()
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert run5(tmp_path, "--controllers", f"ctpd,{PD}", "--executor", cluster.scheduler_address) == 0
    assert read_csv(tmp_path / "table5.csv") == read_csv(reference / "table5.csv")
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["executor"].startswith("tcp://")


@pytest.mark.slow   # waits for Dask's 10 s connection timeout
def test_dask_unreachable_scheduler_is_a_bad_argument(tmp_path, capsys):
    _distributed()
    rc = run5(tmp_path, "--controllers", "ctpd", "--executor", "tcp://127.0.0.1:9")
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "cannot connect to the Dask scheduler" in err


def test_summarize_definitions():
    def rec(i, status="ok", **m):
        base = {"e_rms": 1.0, "e_max": 2.0, "ts": 3.0, "settled": 1.0, "dmin": 0.7, "violation": 0.0,
                "j_ch": 10.0, "j_tau": 4.0, "compute_ms_mean": 0.1, "compute_ms_p95": 0.2,
                "compute_ms_max": 0.3}
        base.update(m)
        return {"index": i, "status": status, "metrics": base}

    recs = [rec(0, e_rms=1.0, j_ch=10.0), rec(1, e_rms=3.0, ts=float("nan"), settled=0.0, j_ch=30.0),
            rec(2, status="failed: boom", e_rms=100.0), rec(3, dmin=float("nan"), violation=1.0, j_ch=5.0)]
    norm = [rec(0, j_ch=5.0), rec(1, j_ch=10.0), rec(2, j_ch=1.0), rec(3, status="failed: x")]
    s = table5.summarize(recs)
    assert (s["n_trials"], s["n_failed"], s["n_ok"], s["n_settled"], s["n_dmin"]) == (4, 1, 3, 2, 2)
    assert s["e_rms_mean"] == pytest.approx(5 / 3)
    assert s["e_rms_std"] == pytest.approx(np.std([1, 3, 1], ddof=1))
    assert s["ts_mean"] == 3.0 and s["violation_pct"] == pytest.approx(100 / 3)
    assert s["j_ch"] == pytest.approx(15.0)
    sn = table5.summarize(recs, norm)                # pairs 0 and 1 only: (10/5 + 30/10) / 2
    assert sn["j_ch"] == pytest.approx(2.5) and sn["n_norm"] == 2
    assert sn["compute_ms_max"] == 0.3


def test_paired_tests_known_answers():
    def rec(v, status="ok"):
        return {"status": status, "metrics": {"e_rms": v, "violation": float(v > 0.5), "settled": 1.0,
                                              "ts": v}}

    a = [rec(0.1 * i + 1.0) for i in range(10)]
    b = [rec(0.1 * i) for i in range(10)]
    pt = table5.paired_tests(a, b)
    assert pt["e_rms"]["diff"] == pytest.approx(1.0) and pt["e_rms"]["n"] == 10
    assert pt["e_rms"]["p"] == pytest.approx(2 / 2**10)     # exact: all 10 differences positive
    # Violation: a violates on all 10, b on 4 (0.6 ... 0.9): 6 discordant pairs, all one way,
    # so McNemar's exact p = 2 * 0.5^6.
    assert pt["violation"]["diff"] == pytest.approx(60.0)
    assert pt["violation"]["p"] == pytest.approx(2 * 0.5**6)
    assert np.isnan(pt["dmin"]["p"]) and pt["dmin"]["n"] == 0
    same = table5.paired_tests(b, b)
    assert same["e_rms"]["p"] == 1.0 and same["e_rms"]["diff"] == 0.0


def test_params_hash_is_canonical():
    assert params_hash({"a": 1, "b": [1, 2]}) == params_hash({"b": [1, 2], "a": 1})
    assert params_hash({"a": 1}) != params_hash({"a": 1.5})


def test_provenance():
    import shutil

    g = provenance.git_state()
    if (ROOT / ".git").exists() and shutil.which("git"):
        # In a git checkout the revision is required: it is the checkout's HEAD.
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        assert g["revision"] == head and len(head) == 40
        assert isinstance(g["dirty"], bool) and g["branch"]
        assert provenance.git_label(g).startswith(head[:10])
    else:
        assert g == {"revision": None, "branch": None, "dirty": None, "modified": []}
    assert provenance.command_line("benchmarks.table5", ["--quick", "--out", "a b"]) == \
        "python -m benchmarks.table5 --quick --out 'a b'"
    m = provenance.machine()
    assert m["cores"] >= 1 and m["cpu"]
    v = provenance.package_versions()
    assert v["casadi"] and v["numpy"] and v["usvopt"]


def test_paper_table_copy_has_the_article_rows():
    paper = table5.paper_table()
    assert list(paper) == ["ASMC", "NFTSMC", "FSMC", "NMPC", "GP-MPC", "RL-based", "APTSMC-APF"]
    assert paper["APTSMC-APF"]["e_rms_mean"] == 0.154 and paper["ASMC"]["j_ch"] == 1.0
    assert set(paper) <= set(TABLE5_ROWS.values())


def test_readme_plugin_example_works(tmp_path, monkeypatch):
    """The README's plug-in is complete, under 30 lines, conforms, and gets its Table 5 row."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Adding a plug-in controller", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    assert len(code.splitlines()) < 30
    (tmp_path / "my_pd_readme.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    name = "my_pd_readme:MyPD"
    summary = controllers.check_controller(name)
    assert summary["period_steps"] == 5
    out = tmp_path / "out"
    assert table5.main(["--controllers", f"{name},ctpd", "--params", f'{name}={{"kp": 1.0, "kd": 2.0}}',
                        "--quick", "--trials", "1", "--jobs", "1", "--out", str(out)]) == 0
    rows = read_csv(out / "table5.csv")
    assert [r["method"] for r in rows] == [name, "ctpd"] and rows[0]["n_failed"] == "0"
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["controllers"][0]["params"] == {"kp": 1.0, "kd": 2.0, "period_steps": 5}


def test_quick_without_out_writes_scratch_not_results(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert table5.main(["--quick", "--trials", "1", "--jobs", "1", "--controllers", "ctpd"]) == 0
    assert (tmp_path / "out" / "table5-quick" / "table5.csv").exists()
    assert not (tmp_path / "results").exists()
