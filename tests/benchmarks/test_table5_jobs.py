"""Determinism across ``--jobs`` for controllers with internal state, through the table5 command.

With ``--jobs 1`` every trial of a controller runs in one process on one cached controller, trial
1 right after trial 0. The ``--jobs 2`` table is built in two calls, trial 0 and then trial 1
(the second call reuses trial 0's record), so in it every trial runs on a controller that a
fresh worker process has just built. Identical tables therefore mean that ``reset`` leaves
nothing of one trial in the next: the adaptive gain K_hat (ASMC), the warm start of GP-MPC,
the error integral of the RL policy and the APF layer's filter state (rl-apf).
"""

import csv

from benchmarks import table5

# ASMC without its adaptation dead-zone, so that K_hat moves on the quick scenario (with the
# tuned dead-zone it can stay at K0 and a stale K_hat would go unseen). GP-MPC with its RTI
# solver: the GP residual enters every OCP and the warm start carries the last plan as with
# IPOPT, at a fraction of the cost (its period stays the GP's 0.1 s training step).
ARGS = ["--quick", "--controllers", "asmc,gpmpc,rl-apf",
        "--params", 'asmc={"adapt_deadzone": 0.0}', "--params", 'gpmpc={"solver": "rti"}']


def _table(path):
    """table5.csv without the wall-clock columns (compute_ms_*)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [{k: v for k, v in r.items() if not k.startswith("compute_ms")} for r in rows]


def test_stateful_controllers_are_deterministic_across_jobs(tmp_path, capsys):
    a, b = tmp_path / "jobs1", tmp_path / "jobs2"
    assert table5.main(["--out", str(a), "--jobs", "1", "--trials", "2", *ARGS]) == 0
    assert table5.main(["--out", str(b), "--jobs", "2", "--trials", "1", *ARGS]) == 0
    capsys.readouterr()
    assert table5.main(["--out", str(b), "--jobs", "2", "--trials", "2", *ARGS]) == 0
    assert "3 trial(s) run, 3 reused" in capsys.readouterr().out
    ta, tb = _table(a / "table5.csv"), _table(b / "table5.csv")
    assert [r["method"] for r in ta] == ["asmc", "GP-MPC", "RL-based"]
    assert all(r["n_trials"] == "2" and r["n_failed"] == "0" for r in ta)
    assert len(ta[0]) > 10                               # the metric columns are compared
    assert ta == tb
