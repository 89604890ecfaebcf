"""Issue 15: one bad controller, worker or file never changes, blocks or loses other results.

Each test reproduces one item of the issue and checks the harness now contains it: Dask
threads (1), crashes, exits and hangs of a trial (3), a damaged ``trials.jsonl`` (4), a failed
start (5), two runs on one ``--out`` and a killed main process (6), things that are not
controllers and bad command-line values (7). Runs use the --quick scenario, ctpd/fsmc and
1-4 trials; plug-ins are defined here and given as ``tests.benchmarks.test_isolation:Class``.
No test asserts a wall-clock time: the timeout test asserts the recorded status.
"""

import csv
import ctypes
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks import table4, table5
from benchmarks.harness import TRIALS_FILE, runner
from benchmarks.harness.records import OutDirLock, read_records, validate_record
from controllers.base import BaseController
from usvopt.interface import Command

ROOT = Path(__file__).resolve().parents[2]
ME = __name__
QUICK = ["--quick", "--trials", "2", "--no-companion"]   # the companion doubles each trial


class _Late(BaseController):
    """Zero force until t = 0.5 s, then ``fault()``: the fault hits mid-trial."""

    def fault(self):  # pragma: no cover - overridden
        raise NotImplementedError

    def step(self, obs):
        if obs.t > 0.5:
            self.fault()
        return Command(np.zeros(3))


class Abort(_Late):
    def fault(self):
        os.abort()


class Segfault(_Late):
    def fault(self):
        ctypes.string_at(0)


class Exits(_Late):
    def fault(self):
        raise SystemExit(3)


class Interrupts(_Late):
    def fault(self):
        raise KeyboardInterrupt("pressed inside step")


class Hangs(_Late):
    def fault(self):
        time.sleep(3600)


class NoPeriod:
    """step and reset, but no period_steps (used to run silently at period 1)."""

    def __init__(self, model, dt):
        pass

    def reset(self, *, seed=None):
        pass

    def step(self, obs):
        return Command(np.zeros(3))


class PeriodZero(NoPeriod):
    period_steps = 0


class PeriodText(NoPeriod):
    period_steps = "5"


class NoStep:
    period_steps = 1

    def __init__(self, model, dt):
        pass

    def reset(self, *, seed=None):
        pass


class NoReset:
    period_steps = 1

    def __init__(self, model, dt):
        pass

    def step(self, obs):
        return Command(np.zeros(3))


@dataclasses.dataclass
class Data:
    model: object
    dt: float


def a_function(model, dt):
    return None


class Gains(NoPeriod):
    period_steps = 1

    def __init__(self, model, dt, kp=1.0):
        self.kp = kp


def run5(out, *args, jobs=1):
    return table5.main(["--out", str(out), "--jobs", str(jobs), *QUICK, *args])


def records(out):
    return [json.loads(x) for x in (Path(out) / TRIALS_FILE).read_text().splitlines()]


def status_of(out, name):
    return {r["status"] for r in records(out) if r["controller"].endswith(name)}


def read_rows(path, drop=("compute_ms_",)):
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if not k.startswith(drop)} for r in rows]


@pytest.fixture(scope="module")
def ctpd_ref(tmp_path_factory):
    """ctpd alone, 2 quick trials, --jobs 1: what ctpd's rows must be whatever runs beside it."""
    out = tmp_path_factory.mktemp("ctpd")
    assert run5(out, "--controllers", "ctpd") == 0
    return out


def ctpd_records(out):
    drop = ("wall_s", "build_s", "git", "cpu")   # timings (build_s: the worker's build) and provenance
    return [{k: v for k, v in r.items() if k not in drop} | {"metrics": {
        k: v for k, v in r["metrics"].items() if not k.startswith("compute_ms")}}
        for r in records(out) if r["controller"] == "ctpd"]


# ---------------------------------------------------------------------- item 1
def test_dask_worker_with_two_threads_gives_the_serial_table(tmp_path):
    """A Dask worker with 2 threads used to share one controller between its threads."""
    import distributed  # a test extra: CI installs it, this test never skips there

    args = ["--controllers", "fsmc", "--quick", "--trials", "4", "--no-companion"]
    assert table5.main(["--out", str(tmp_path / "serial"), "--jobs", "1", *args]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                  dashboard_address=None) as cluster:
        assert table5.main(["--out", str(tmp_path / "dask"), *args,
                            "--executor", cluster.scheduler_address]) == 0
    assert read_rows(tmp_path / "dask" / "table5.csv") == read_rows(tmp_path / "serial" / "table5.csv")


# ---------------------------------------------------------------------- item 3
ONE = ["--trials", "1"]   # after QUICK: one trial per controller


def test_dask_trials_are_contained_as_in_the_local_pool(ctpd_ref, tmp_path):
    """On Dask a hang in step used to hang the run (no time limit), a segfault to kill the
    Dask worker (its other thread's trial lost with it), SystemExit and KeyboardInterrupt to
    reach the worker thread. Now every Dask task runs its trial in a supervised child process:
    the same failed records as the local pool, and ctpd's record beside them unchanged."""
    import distributed  # a test extra: CI installs it, this test never skips there

    names = f"{ME}:Hangs,{ME}:Segfault,ctpd,{ME}:Exits,{ME}:Interrupts"
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=True,
                                  dashboard_address=None) as cluster:
        assert run5(tmp_path, "--controllers", names, *ONE, "--trial-timeout", "2",
                    "--executor", cluster.scheduler_address) == 0
        with distributed.Client(cluster) as client:   # the Dask worker survived them all
            assert len(client.scheduler_info()["workers"]) == 1
    assert status_of(tmp_path, "Hangs") == {"failed: timeout after 2 s"}
    assert status_of(tmp_path, "Segfault") == {f"failed: worker died (signal {int(signal.SIGSEGV)})"}
    assert status_of(tmp_path, "Exits") == {"failed: SystemExit: 3"}
    assert status_of(tmp_path, "Interrupts") == {"failed: KeyboardInterrupt: pressed inside step"}
    assert len(records(tmp_path)) == 5
    assert ctpd_records(tmp_path) == ctpd_records(ctpd_ref)[:1]
    assert json.loads((tmp_path / "config.json").read_text())["trial_timeout_s"] == 2.0


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_crashing_trial_is_recorded_and_the_run_goes_on(jobs, ctpd_ref, tmp_path):
    """A segfault used to break the pool (every other pending trial lost) or, with --jobs 1,
    kill the run (rc 139)."""
    names = f"{ME}:Segfault,ctpd,{ME}:Abort"
    assert run5(tmp_path, "--controllers", names, *ONE, jobs=jobs) == 0
    assert status_of(tmp_path, "Segfault") == {f"failed: worker died (signal {int(signal.SIGSEGV)})"}
    assert status_of(tmp_path, "Abort") == {f"failed: worker died (signal {int(signal.SIGABRT)})"}
    assert len(records(tmp_path)) == 3
    assert ctpd_records(tmp_path) == ctpd_records(ctpd_ref)[:1]
    # A failed record is a record: the rerun runs nothing and the table is written.
    assert run5(tmp_path, "--controllers", names, *ONE, jobs=jobs) == 0
    assert len(records(tmp_path)) == 3
    assert "failed: worker died" in (tmp_path / "table5.md").read_text()


def test_exit_and_interrupt_raised_in_step_are_failed_trials(ctpd_ref, tmp_path, capsys):
    """SystemExit in step used to end the run (rc 3), KeyboardInterrupt to look like Ctrl-C."""
    names = f"{ME}:Exits,ctpd,{ME}:Interrupts"
    assert run5(tmp_path, "--controllers", names, *ONE) == 0
    assert status_of(tmp_path, "Exits") == {"failed: SystemExit: 3"}
    assert status_of(tmp_path, "Interrupts") == {"failed: KeyboardInterrupt: pressed inside step"}
    assert ctpd_records(tmp_path) == ctpd_records(ctpd_ref)[:1]
    capsys.readouterr()
    assert run5(tmp_path, "--controllers", names, *ONE) == 0
    assert "0 trial(s) run, 3 reused" in capsys.readouterr().out


def test_a_hanging_trial_times_out(ctpd_ref, tmp_path):
    assert run5(tmp_path, "--controllers", f"{ME}:Hangs,ctpd", *ONE, "--trial-timeout", "2") == 0
    assert status_of(tmp_path, "Hangs") == {"failed: timeout after 2 s"}
    assert ctpd_records(tmp_path) == ctpd_records(ctpd_ref)[:1]
    assert json.loads((tmp_path / "config.json").read_text())["trial_timeout_s"] == 2.0


def _spawn_run(out, *args):
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks.table5", "--out", str(out), "--quick", "--trials", "1",
         "--jobs", "1", "--no-companion", "--controllers", f"ctpd,{ME}:Hangs",
         "--trial-timeout", "600", *args],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
        # A shell without job control starts background commands with SIGINT ignored, and
        # Python then installs no KeyboardInterrupt handler: give the run the terminal's default.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _children(pid):
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid):
    try:
        st = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return st.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_for_hang(proc, out):
    """Until ctpd's trial is recorded (the Hangs trial is then running in a worker)."""
    path = out / TRIALS_FILE
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= 1:
            return
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"the run did not reach its hanging trial: {proc.stderr.read().decode()}")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_of_the_main_process_still_stops_the_run(tmp_path):
    proc = _spawn_run(tmp_path)
    _wait_for_hang(proc, tmp_path)
    kids = _children(proc.pid)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=60) == 130
    assert len(records(tmp_path)) == 1                     # nothing recorded for the Ctrl-C
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    assert not any(_alive(k) for k in kids)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigkill_of_the_main_process_leaves_no_worker(tmp_path):
    proc = _spawn_run(tmp_path)
    _wait_for_hang(proc, tmp_path)
    kids = _children(proc.pid)
    assert kids, "the run has no worker process"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(k) for k in kids):
        time.sleep(0.1)
    assert [k for k in kids if _alive(k)] == []


# ---------------------------------------------------------------------- item 4
def _damage(path, lines):
    path.write_text("".join(x + "\n" for x in lines))


def test_invalid_records_never_win_over_valid_ones(ctpd_ref, tmp_path, capsys):
    good = (ctpd_ref / TRIALS_FILE).read_text().splitlines()
    rec = json.loads(good[0])
    no_metrics = {k: v for k, v in rec.items() if k != "metrics"}
    no_status = {k: v for k, v in rec.items() if k != "status"}
    empty_ok = {**rec, "metrics": {}}
    bad = [json.dumps(no_metrics), json.dumps(no_status), json.dumps(empty_ok), "{not json"]
    _damage(tmp_path / TRIALS_FILE, bad + good)
    capsys.readouterr()
    assert run5(tmp_path, "--controllers", "ctpd") == 0
    out = capsys.readouterr()
    assert "0 trial(s) run, 2 reused" in out.out
    assert out.err.count("warning:") == 4 and "no metrics object" in out.err
    assert read_rows(tmp_path / "table5.csv") == read_rows(ctpd_ref / "table5.csv")
    # The only record of a key invalid: the trial runs again, its table is the real one.
    _damage(tmp_path / TRIALS_FILE, [json.dumps(no_metrics), good[1]])
    assert run5(tmp_path, "--controllers", "ctpd") == 0
    assert read_rows(tmp_path / "table5.csv") == read_rows(ctpd_ref / "table5.csv")


def test_complete_last_line_without_newline_is_kept(ctpd_ref, tmp_path, capsys):
    good = (ctpd_ref / TRIALS_FILE).read_text().splitlines()
    (tmp_path / TRIALS_FILE).write_text(good[0] + "\n" + good[1])     # no final newline
    capsys.readouterr()
    assert run5(tmp_path, "--controllers", "ctpd", "--trials", "3") == 0
    assert "1 trial(s) run, 2 reused" in capsys.readouterr().out
    text = (tmp_path / TRIALS_FILE).read_text()
    assert text.startswith(good[0] + "\n" + good[1] + "\n") and text.count("\n") == 3


def test_committed_records_are_valid():
    """The schema accepts every record of results/ (written before newer metrics existed)."""
    for path in sorted(ROOT.glob("results/**/trials.jsonl")):
        recs, problems = read_records(path)
        assert problems == [] and recs, path


def test_record_schema():
    rec = records_of_one()
    assert validate_record(rec) is None
    assert "status" in validate_record({**rec, "status": None})
    assert "index" in validate_record({**rec, "index": "0"})
    assert "metric" in validate_record({**rec, "metrics": {**rec["metrics"], "e_rms": "1"}})
    failed = {**rec, "status": "failed: x", "metrics": {"e_rms": None}}
    assert validate_record(failed) is None               # a failed record needs no metrics


def records_of_one():
    from usvopt.metrics import METRIC_NAMES

    return {"controller": "c", "params_hash": "h", "scenario": "s", "fingerprint": "f",
            "seed": 1, "index": 0, "status": "ok", "metrics": {k: 0.0 for k in METRIC_NAMES}}


def test_read_records_reports_and_repairs(tmp_path):
    p = tmp_path / TRIALS_FILE
    good = json.dumps(records_of_one())
    p.write_text(good + "\n" + good[:30])
    recs, problems = read_records(p, repair=True)
    assert len(recs) == 1 and problems == []
    assert p.read_text() == good + "\n"


# ---------------------------------------------------------------------- item 5
def test_a_failed_start_leaves_the_config_untouched(tmp_path, monkeypatch, capsys):
    (tmp_path / "config.json").write_text('{"a": "previous run"}\n')

    def no_processes(self):
        raise OSError("Resource temporarily unavailable")

    monkeypatch.setattr(runner.TrialPool, "start", no_processes)
    assert run5(tmp_path, "--controllers", "ctpd") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot start worker processes" in err
    assert (tmp_path / "config.json").read_text() == '{"a": "previous run"}\n'


def test_refused_executor_leaves_the_config_untouched(tmp_path, monkeypatch, capsys):
    """The issue's ``--executor tcp://127.0.0.1:1 --out <existing run>``, without waiting for
    Dask's connection timeout (the slow test below waits): the scheduler refuses."""
    distributed = pytest.importorskip("distributed")

    def refused(address, **kwargs):
        raise OSError(f"Timed out trying to connect to {address}: Connection refused")

    monkeypatch.setattr(distributed, "Client", refused)
    (tmp_path / "config.json").write_text('{"a": "previous run"}\n')
    assert run5(tmp_path, "--controllers", "ctpd", "--executor", "tcp://127.0.0.1:1") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot connect to the Dask scheduler" in err
    assert (tmp_path / "config.json").read_text() == '{"a": "previous run"}\n'
    assert not (tmp_path / TRIALS_FILE).read_text()          # nothing run


@pytest.mark.slow   # waits for Dask's 10 s connection timeout
def test_unreachable_executor_leaves_the_config_untouched(tmp_path, capsys):
    pytest.importorskip("distributed")
    (tmp_path / "config.json").write_text('{"a": "previous run"}\n')
    assert run5(tmp_path, "--controllers", "ctpd", "--executor", "tcp://127.0.0.1:1") == 2
    assert (tmp_path / "config.json").read_text() == '{"a": "previous run"}\n'


# ---------------------------------------------------------------------- item 6
def test_second_run_on_the_same_out_exits_2_naming_the_holder(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}\n")
    with OutDirLock(tmp_path):
        assert run5(tmp_path, "--controllers", "ctpd") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"in use by another run (pid {os.getpid()}" in err
    assert (tmp_path / "config.json").read_text() == "{}\n"
    assert not (tmp_path / TRIALS_FILE).read_text()         # nothing run
    assert run5(tmp_path, "--controllers", "ctpd", "--trials", "1") == 0   # released


# ---------------------------------------------------------------------- item 7
def _malformed_gp(tmp_path):
    (tmp_path / "gp.json").write_text("{ not json")
    (tmp_path / "gp.npz").write_bytes(b"not an npz")
    return str(tmp_path / "gp")


NOT_CONTROLLERS = [
    (f"{ME}:NoPeriod", None, "period_steps must be a positive int; got None"),
    (f"{ME}:PeriodZero", None, "period_steps must be a positive int; got 0"),
    (f"{ME}:PeriodText", None, "period_steps must be a positive int; got '5'"),
    (f"{ME}:NoStep", None, "has no step() method"),
    (f"{ME}:NoReset", None, "has no reset() method"),
    (f"{ME}:Data", None, "not a usable controller"),
    (f"{ME}:a_function", None, "is not a controller class (it is a function)"),
    ("builtins:print", None, "is not a controller class"),
    (f"{ME}:Gains", {"kpp": 1}, "cannot be built: TypeError"),
    ("aptsmc-apf", {"foo": {}}, "cannot be built: TypeError"),
    ("rl-apf", {"policy": "x"}, "cannot be built"),
    ("rl", {"policy": "x"}, "rl:"),
    ("gpmpc", "malformed", "gpmpc"),
]


@pytest.mark.parametrize("name,params,message", NOT_CONTROLLERS,
                         ids=[f"{n.split(':')[-1]}-{p}" for n, p, _m in NOT_CONTROLLERS])
def test_not_a_controller_exits_2_with_one_line(name, params, message, tmp_path, capsys):
    if params == "malformed":
        params = {"gp_model": _malformed_gp(tmp_path)}
    args = ["--controllers", name] + (["--params", f"{name}={json.dumps(params)}"] if params else [])
    assert run5(tmp_path / "o", *args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def test_ill_typed_parameter_exits_2(tmp_path, capsys):
    """``asmc={"lam": "0.5"}`` used to build and fail every trial (exit 0)."""
    import controllers

    assert run5(tmp_path / "o", "--controllers", "asmc", "--params", 'asmc={"lam": "0.5"}') == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m benchmarks.table5: error: asmc")
    try:
        controllers.make("asmc", runner._nominal_model(), 0.01, lam="0.5")
    except ValueError:    # the parameter classes check types (usvopt/_validation.py)
        assert "lam" in err
    except Exception:  # noqa: BLE001 - before they do: the construction error, still exit 2
        pass


def test_plugin_module_that_fails_to_import(tmp_path, monkeypatch, capsys):
    (tmp_path / "broken_plugin_mod.py").write_text("raise RuntimeError('half-written plug-in')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert run5(tmp_path / "o", "--controllers", "broken_plugin_mod:Cls") == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert "cannot import controller module 'broken_plugin_mod': RuntimeError: half-written" in err


BAD_VALUES = [
    (["--trials", "1000000000"], "--trials: must be between 1 and 100000"),
    (["--jobs", "1000"], "--jobs: must be between 1 and 64"),
    (["--trial-timeout", "0"], "--trial-timeout: must be in (0, 86400] s"),
    (["--scenario", "sports-boundary-2usv-v1"], "fleet scenario"),
]


@pytest.mark.parametrize("args,message", BAD_VALUES, ids=[a[0] for a, _m in BAD_VALUES])
def test_bad_values_exit_2(args, message, tmp_path, capsys):
    assert table5.main(["--out", str(tmp_path / "o"), "--controllers", "ctpd", "--quick", *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def test_empty_out_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert table5.main(["--out", "", "--controllers", "ctpd", "--quick"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out must be a directory" in err
    assert list(tmp_path.iterdir()) == []


def test_report_states_the_workers_used(tmp_path):
    assert run5(tmp_path, "--controllers", "ctpd", "--trials", "1", jobs=3) == 0
    assert "; 1 worker process(es)" in (tmp_path / "table5.md").read_text()
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert cfg["jobs_requested"] == 3 and cfg["workers"] == 1


def test_table4_sweep_of_vector_values():
    sw = table4.parse_sweep("w=omega_n:[0.8,0.8,1.0],[1, 1, 1.2],2")
    assert sw.values == ([0.8, 0.8, 1.0], [1, 1, 1.2], 2)
    with pytest.raises(table5.UsageError, match="not a number or a list of numbers"):
        table4.parse_sweep('w=omega_n:[1,"a"]')
