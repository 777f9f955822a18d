"""Test-suite settings.

The horizon-problem functions are interpreted by CasADi in the tests (NEUROPLAN_JIT=0):
compiling them to C costs minutes on a fresh machine, and the compiled path has its own
test (tests/test_problems.py::test_compiled_functions_agree).
"""

import os

os.environ.setdefault("NEUROPLAN_JIT", "0")
