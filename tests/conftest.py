"""Suite-wide: the APF layer and the MPC solvers run in CasADi's VM, unless a test asks for ``compiled_code``.

Compiling the layer for every parameter set the tests build would cost seconds each on a
cold cache; tests/controllers/test_compiled_apf.py checks that compiled code gives the VM's
results.
"""

import pytest


#: Test modules about compiled code: they keep the default (compile where a compiler is found).
_COMPILING_MODULES = ("test_compile_cache", "test_compiled_apf")


@pytest.fixture(autouse=True)
def _apf_in_the_vm(request, monkeypatch):
    # The MPC rows' compile="auto" follows the same switch (controllers/ocp/codegen.py): a cold
    # compile of every OCP shape the suite builds would cost minutes each.
    compiling = (request.module.__name__.rsplit(".", 1)[-1] in _COMPILING_MODULES
                 or "compiled" in request.node.name)
    if "compiled_code" not in request.fixturenames and not compiling:
        monkeypatch.setenv("USVOPT_COMPILE", "0")
