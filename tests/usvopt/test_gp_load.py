"""Issue 15 item 8: a GP model file is loaded only when its arrays carry the recorded sha256.

Copies of the committed ``controllers/data/gp_residual.*`` in tmp_path: a tampered ``.npz``
(y_scale x 10, which the posterior check cannot see), a JSON whose ``arrays_sha256`` is null or
missing, and malformed files all give a ValueError naming the file; ``gpmpc`` never records
``gp_model_sha256: "None"``.
"""

import hashlib
import json
import shutil

import numpy as np
import pytest

from controllers.gpmpc import DATA_DIR, GPMPCParams, model_sha256
from usvopt.gp import GPResidual, checked_arrays_sha256


@pytest.fixture
def model(tmp_path):
    for ext in (".json", ".npz"):
        shutil.copy(DATA_DIR / f"gp_residual{ext}", tmp_path / f"m{ext}")
    return tmp_path / "m"


def _meta(stem):
    return json.loads(stem.with_suffix(".json").read_text())


def _write_meta(stem, meta):
    stem.with_suffix(".json").write_text(json.dumps(meta))


def _tamper_y_scale(stem):
    npz = stem.with_suffix(".npz")
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["y_scale"] = arrays["y_scale"] * 10
    np.savez(npz, **arrays)


def test_untouched_copy_loads_and_reports_its_hash(model):
    gp = GPResidual.load(model)
    assert gp.n_outputs_ == 3
    digest = hashlib.sha256(model.with_suffix(".npz").read_bytes()).hexdigest()
    assert checked_arrays_sha256(model) == model_sha256(model) == digest == _meta(model)["arrays_sha256"]


def test_tampered_arrays_are_refused(model):
    _tamper_y_scale(model)
    npz, js = model.with_suffix(".npz"), model.with_suffix(".json")
    msg = rf"GPResidual\.load: '{npz}' does not match its JSON '{js}' \(sha256 differs"
    with pytest.raises(ValueError, match=msg):
        GPResidual.load(model)
    with pytest.raises(ValueError, match=msg):
        model_sha256(model)


@pytest.mark.parametrize("edit", ["null", "missing", "short", "number"])
def test_a_missing_or_invalid_hash_is_refused(model, edit):
    _tamper_y_scale(model)  # before the fix a null/missing hash loaded this, predicting x 10
    meta = _meta(model)
    if edit == "missing":
        del meta["arrays_sha256"]
    else:
        meta["arrays_sha256"] = {"null": None, "short": "abc", "number": 12}[edit]
    _write_meta(model, meta)
    shown = {"null": "None", "missing": "None", "short": "'abc'", "number": "12"}[edit]
    msg = (rf"GPResidual\.load: '{model.with_suffix('.json')}' records no valid sha256 of its "
           rf"arrays \(arrays_sha256 must be 64 hex digits; got {shown}\)")
    with pytest.raises(ValueError, match=msg):
        GPResidual.load(model)
    with pytest.raises(ValueError, match=msg):
        model_sha256(model)  # never the string "None"
    with pytest.raises(ValueError, match=r"records no valid sha256"):
        GPMPCParams(gp_model=str(model), gp_model_sha256="None")


def test_malformed_files_give_a_value_error_naming_them(model):
    js, npz = model.with_suffix(".json"), model.with_suffix(".npz")
    good = js.read_text()
    js.write_text(good[: len(good) // 2])
    with pytest.raises(ValueError, match=rf"GPResidual\.load: '{js}' is not a readable JSON file"):
        GPResidual.load(model)
    js.write_text("[1, 2]")
    with pytest.raises(ValueError, match=rf"'{js}' is not a GPResidual model of format"):
        GPResidual.load(model)
    meta = json.loads(good)
    del meta["kernels"]
    _write_meta(model, meta)
    with pytest.raises(ValueError, match=rf"'{js}' / '{npz}' is not a valid GPResidual model "
                                         r"\(KeyError: 'kernels'\)"):
        GPResidual.load(model)
    # Not a zip at all, with a hash that matches the garbage: numpy's error is wrapped.
    npz.write_bytes(b"not an npz file")
    meta = json.loads(good)
    meta["arrays_sha256"] = hashlib.sha256(npz.read_bytes()).hexdigest()
    _write_meta(model, meta)
    with pytest.raises(ValueError, match=rf"'{npz}' is not a valid GPResidual model"):
        GPResidual.load(model)


def test_gpmpc_params_pin_the_checked_hash(model):
    digest = model_sha256(model)
    assert GPMPCParams(gp_model=str(model), gp_model_sha256=digest).gp_model_sha256 == digest
    with pytest.raises(ValueError, match=r"GPMPCParams\.gp_model_sha256 does not match"):
        GPMPCParams(gp_model=str(model), gp_model_sha256="0" * 64)


def test_gpmpc_refuses_a_tampered_model(model):
    import controllers
    from usvopt.model import VesselModel

    _tamper_y_scale(model)
    with pytest.raises(ValueError, match=r"does not match its JSON .*sha256 differs"):
        controllers.make("gpmpc", VesselModel(), 0.01, gp_model=str(model))
