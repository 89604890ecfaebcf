"""Suite-wide: control laws run in CasADi's VM, unless a test asks for ``compiled_laws``.

Compiling every parameter set the tests build would cost seconds each on a cold cache;
tests/controllers/test_compiled_laws.py checks that the compiled laws give the VM's results.
"""

import pytest


@pytest.fixture(autouse=True)
def _laws_in_the_vm(request, monkeypatch):
    if "compiled_laws" not in request.fixturenames:
        monkeypatch.setenv("USVOPT_COMPILE", "0")
