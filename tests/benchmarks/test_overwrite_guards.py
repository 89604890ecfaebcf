"""Issue 15 item 9 (and inspect --codegen): a command overwrites only files it wrote itself.

Every check happens before any work: the commands' work functions are replaced by a stub that
raises ``_Started``, so a test sees either exit status 2 with one line on stderr (nothing
written) or the command getting past its checks. Nothing here trains, fits or downloads.
"""

import hashlib
import json

import numpy as np
import pytest

from benchmarks.harness import provenance
from benchmarks.tools import get_hpipm
from benchmarks.training import train_gp, train_rl, tune
from controllers.rl import DEFAULT_POLICY, N_FEATURES, LinearPolicy
from usvopt import inspect as usv_inspect

DATA = provenance.COMMITTED_DATA


class _Started(Exception):
    """The command passed its checks and started its work."""


def _stub(*args, **kwargs):
    raise _Started


def _digest(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err


def _policy(path, command):
    LinearPolicy(np.zeros((3, N_FEATURES)), np.zeros(3), np.zeros(N_FEATURES),
                 np.ones(N_FEATURES), {"command": command}).save(path)


# ---------------------------------------------------------------------- train_rl
@pytest.fixture
def no_training(monkeypatch):
    monkeypatch.setattr(train_rl, "train", _stub)


def test_train_rl_zero_iterations_exits_2_and_keeps_the_committed_policy(capsys, no_training,
                                                                         tmp_path):
    before = _digest(DEFAULT_POLICY)
    assert train_rl.main(["--iterations", "0", "--out", str(tmp_path / "rl")]) == 2
    assert "train_rl.--iterations must be an integer in [1, inf); got 0" in _one_line(capsys)
    assert _digest(DEFAULT_POLICY) == before and not (tmp_path / "rl").exists()


def test_train_rl_replaces_the_committed_policy_only_with_force(capsys, no_training, tmp_path):
    before = _digest(DEFAULT_POLICY)
    assert train_rl.main(["--iterations", "1", "--out", str(tmp_path / "rl")]) == 2
    assert (f"train_rl: {DEFAULT_POLICY} is a committed default (controllers/data); pass --force "
            "to overwrite it") in _one_line(capsys)
    assert _digest(DEFAULT_POLICY) == before
    with pytest.raises(_Started):
        train_rl.main(["--iterations", "1", "--out", str(tmp_path / "rl"), "--force"])


def test_train_rl_finds_an_unwritable_policy_out_before_training(capsys, no_training, tmp_path):
    (tmp_path / "file").write_text("x")
    pol = tmp_path / "file" / "policy.npz"
    assert train_rl.main(["--policy-out", str(pol), "--out", str(tmp_path / "rl")]) == 2
    assert f"train_rl: cannot write {pol}: {tmp_path / 'file'} is not a folder" in _one_line(capsys)
    assert train_rl.main(["--policy-out", str(tmp_path), "--out", str(tmp_path / "rl")]) == 2
    assert f"train_rl: {tmp_path} is a folder, not a file" in _one_line(capsys)


def test_train_rl_overwrites_its_own_files_but_not_others(capsys, no_training, tmp_path):
    pol, out = tmp_path / "p.npz", tmp_path / "rl"
    argv = ["--policy-out", str(pol), "--out", str(out)]
    with pytest.raises(_Started):  # nothing there yet
        train_rl.main(argv)
    _policy(pol, "python -m benchmarks.train_rl --iterations 3")
    with pytest.raises(_Started):  # a policy this command wrote
        train_rl.main(argv)
    _policy(pol, "python -m somebody.else")
    assert train_rl.main(argv) == 2
    assert f"train_rl: {pol} exists and was not written by train_rl; pass --force" in _one_line(capsys)
    pol.unlink()
    out.mkdir(exist_ok=True)
    (out / "learning_curve.csv").write_text("someone's numbers\n")
    assert train_rl.main(argv) == 2
    assert f"{out / 'learning_curve.csv'} exists and was not written by train_rl" in _one_line(capsys)
    (out / "config.json").write_text(json.dumps({"command": "python -m benchmarks.train_rl"}))
    with pytest.raises(_Started):  # the folder's config.json marks it as train_rl's
        train_rl.main(argv)
    (out / "config.json").write_text(json.dumps({"command": "python -m benchmarks.table5"}))
    assert train_rl.main(argv) == 2
    capsys.readouterr()
    with pytest.raises(_Started):
        train_rl.main(argv + ["--force"])


# ---------------------------------------------------------------------- train_gp
@pytest.fixture
def no_fit(monkeypatch):
    monkeypatch.setattr(train_gp, "train", _stub)


def test_train_gp_replaces_committed_models_only_with_force(capsys, no_fit, tmp_path):
    before = _digest(DATA / "gp_residual.npz")
    assert train_gp.main(["--variant", "table5", "--out", str(tmp_path / "gp")]) == 2
    assert (f"python -m benchmarks.training.train_gp: error: {DATA / 'gp_residual.json'} is a committed "
            "default (controllers/data); pass --force to overwrite it") in _one_line(capsys)
    assert _digest(DATA / "gp_residual.npz") == before
    with pytest.raises(_Started):
        train_gp.main(["--variant", "table5", "--out", str(tmp_path / "gp"), "--force"])


def test_train_gp_guards_its_results_and_model_folders(capsys, no_fit, tmp_path):
    out = tmp_path / "gp"
    argv = ["--quick", "--variant", "set-a", "--out", str(out)]
    with pytest.raises(_Started):
        train_gp.main(argv)
    (out / "set-a").mkdir(parents=True)
    (out / "set-a" / "residual.png").write_bytes(b"someone's figure")
    assert train_gp.main(argv) == 2
    assert f"{out / 'set-a' / 'residual.png'} exists and was not written by train_gp" in _one_line(capsys)
    (out / "set-a" / "config.json").write_text(json.dumps({"benchmark": "benchmarks.train_gp"}))
    with pytest.raises(_Started):
        train_gp.main(argv)
    # --quick writes its models into --out: one without train_gp's provenance is refused.
    (out / "gp_residual_set_a.json").write_text(json.dumps({"provenance": {"command": "other"}}))
    assert train_gp.main(argv) == 2
    assert f"{out / 'gp_residual_set_a.json'} exists and was not written by train_gp" in _one_line(capsys)
    (out / "gp_residual_set_a.json").write_text(
        json.dumps({"provenance": {"command": "benchmarks.train_gp"}}))
    with pytest.raises(_Started):
        train_gp.main(argv)
    assert train_gp.main(["--quick", "--out", "/dev/null/gp"]) == 2
    assert "cannot write /dev/null/gp: /dev/null is not a folder" in _one_line(capsys)


# ---------------------------------------------------------------------- tune
@pytest.fixture
def no_tuning(monkeypatch):
    monkeypatch.setattr(tune, "_run", _stub)


def test_tune_write_defaults_needs_force(capsys, no_tuning, tmp_path):
    before = _digest(DATA / "asmc.json")
    argv = ["--quick", "--controllers", "asmc", "--workers", "1", "--out", str(tmp_path / "t"),
            "--write-defaults"]
    with pytest.raises(SystemExit) as exc:
        tune.main(argv)
    assert exc.value.code == 2
    assert (f"tune: {DATA / 'asmc.json'} is a committed default (controllers/data); pass --force "
            "to overwrite it") in _one_line(capsys)
    assert _digest(DATA / "asmc.json") == before
    with pytest.raises(_Started):
        tune.main(argv + ["--force"])


def test_tune_resumes_its_own_folder_but_refuses_others(capsys, no_tuning, tmp_path):
    out = tmp_path / "t"
    argv = ["--quick", "--controllers", "asmc", "--workers", "1", "--out", str(out)]
    out.mkdir(exist_ok=True)
    (out / "evals.jsonl").write_text(json.dumps({"controller": "asmc", "key": "k", "score": 1.0}) + "\n")
    with pytest.raises(_Started):  # an interrupted run: its records, no config.json yet
        tune.main(argv)
    (out / "summary.md").write_text("someone's notes\n")
    with pytest.raises(SystemExit) as exc:
        tune.main(argv)
    assert exc.value.code == 2
    assert f"tune: {out / 'summary.md'} exists and was not written by tune" in _one_line(capsys)
    (out / "config.json").write_text(json.dumps({"command": "python -m benchmarks.tune --quick"}))
    with pytest.raises(_Started):
        tune.main(argv)


# ---------------------------------------------------------------------- get_hpipm
@pytest.fixture
def no_fetch(monkeypatch):
    monkeypatch.setattr(get_hpipm, "fetch_acados", _stub)
    monkeypatch.setattr(get_hpipm, "fetch", _stub)


@pytest.mark.parametrize("acados", [True, False])
def test_get_hpipm_refuses_a_folder_it_did_not_fill(capsys, no_fetch, tmp_path, acados):
    d = tmp_path / "d"
    d.mkdir()
    (d / "thesis.tex").write_text("years of work")
    argv = ["--dest", str(d)] + (["--acados"] if acados else [])
    assert get_hpipm.main(argv) == 2
    err = _one_line(capsys)
    assert f"get_hpipm: --dest {d} holds files this command did not put there" in err
    assert ("to delete them" if acados else "to write into it") in err
    assert (d / "thesis.tex").read_text() == "years of work"
    with pytest.raises(_Started):
        get_hpipm.main(argv + ["--force"])


def test_get_hpipm_reuses_its_own_folder_and_guards_the_part_folder(capsys, no_fetch, tmp_path):
    d = tmp_path / "acados"
    d.mkdir()
    (d / "PROVENANCE.json").write_text(
        json.dumps({"command": "python -m benchmarks.get_hpipm --acados"}))
    (d / "install").mkdir()
    with pytest.raises(_Started):
        get_hpipm.main(["--acados", "--dest", str(d)])
    with pytest.raises(_Started):  # an empty or new folder is fine too
        get_hpipm.main(["--acados", "--dest", str(tmp_path / "new")])
    (tmp_path / "acados.part").mkdir()
    assert get_hpipm.main(["--acados", "--dest", str(d)]) == 2
    assert f"get_hpipm: {tmp_path / 'acados.part'} exists and would be deleted" in _one_line(capsys)
    (tmp_path / "f").write_text("x")
    assert get_hpipm.main(["--dest", str(tmp_path / "f")]) == 2
    assert "is a file, not a folder" in _one_line(capsys)


# ---------------------------------------------------------------------- inspect --codegen
def test_inspect_codegen_into_an_unwritable_folder_exits_2_with_one_line(capsys, tmp_path):
    (tmp_path / "usvopt_model.c").mkdir()  # CasADi cannot open the file: was a traceback
    assert usv_inspect.main(["--codegen", str(tmp_path)]) == 2
    assert (f"error: cannot write C code to '{tmp_path}': Error opening stream "
            f"'{tmp_path}/usvopt_model.c'.") in _one_line(capsys)
    (tmp_path / "file").write_text("x")
    assert usv_inspect.main(["--codegen", str(tmp_path / "file" / "c")]) == 2
    assert "Not a directory" in _one_line(capsys)
