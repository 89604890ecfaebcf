"""Suite-wide: the APF layer runs in CasADi's VM, unless a test asks for ``compiled_code``.

Compiling the layer for every parameter set the tests build would cost seconds each on a
cold cache; tests/controllers/test_compiled_apf.py checks that compiled code gives the VM's
results.
"""

import pytest


@pytest.fixture(autouse=True)
def _apf_in_the_vm(request, monkeypatch):
    if "compiled_code" not in request.fixturenames:
        monkeypatch.setenv("USVOPT_COMPILE", "0")
