"""Test-suite settings.

The horizon-problem functions are interpreted by CasADi in the tests (NEUROPLAN_JIT=0):
compiling them to C costs minutes on a fresh machine, and the compiled path has its own
test (tests/test_problems.py::test_compiled_functions_agree).

``recorded_bank``: the committed bank of recorded horizon problems for the tests that solve
real problems (test_neuro_bank, test_multiple_shooting, test_shooting_derivatives, test_stageqp).
"""

import os
from pathlib import Path

import pytest

os.environ.setdefault("NEUROPLAN_JIT", "0")

#: the bank of recorded horizon problems (committed with the repository, neuroplan/bench/bank.py)
BANK = Path(__file__).resolve().parents[1] / "results" / "bench" / "bank.npz"
REBUILD_BANK = ("re-record it with `neuroplan bench --rebuild-bank` (records the bank, then runs "
                "the bench: about 20 min on 2 cores) and commit results/bench/")


@pytest.fixture(scope="session")
def recorded_bank():
    """The recorded bank, loaded once per worker. A missing bank or one recorded for another
    layout fails the tests that use it (it never skips them: the solver tests on real problems
    must not vanish when the bank goes stale), saying how to record it again."""
    from neuroplan.bench import bank as B
    if not BANK.exists():
        pytest.fail(f"{BANK} is missing (git restores the committed one); or {REBUILD_BANK}", pytrace=False)
    bk = B.load_bank(BANK)
    if bk.layout != B.BANK_LAYOUT:
        pytest.fail(f"{BANK} was recorded for bank layout {bk.layout}, today's is {B.BANK_LAYOUT}: "
                    f"{REBUILD_BANK}", pytrace=False)
    return bk
