"""The compile cache is a trust boundary (issue 36 item 7): it holds shared libraries that
neuroplan loads, so a cache folder or a library in it that another user can write is refused
(one line, exit 2), as ssh refuses a key file others can write."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import casadi as ca
import pytest
import yaml

from neuroplan.config import ConfigError
from neuroplan.problems import codegen


def _fn() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("trust_probe", [x], [x * 2.0 + 1.0])


def test_a_cache_folder_others_can_write_is_refused(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("NEUROPLAN_CACHE", str(cache))
    codegen.check_cache()  # owned by us, 0700: trusted
    cache.chmod(0o707)  # o+w
    with pytest.raises(ConfigError) as err:
        codegen.check_cache()
    msg = str(err.value)
    assert "\n" not in msg and str(cache) in msg and "writable by others" in msg
    cache.chmod(0o770)  # g+w
    with pytest.raises(ConfigError, match="writable by its group"):
        codegen.check_cache()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not found")
def test_a_library_others_can_write_is_not_loaded(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("NEUROPLAN_CACHE", str(cache))
    old = os.umask(0o002)  # a group-writable umask must not make the cache untrusted
    try:
        f = codegen.compiled(_fn())
    finally:
        os.umask(old)
    assert float(f(ca.DM([1.0, 2.0]))[1]) == 5.0
    (so,) = cache.glob("trust_probe-*.so")
    assert cache.stat().st_mode & 0o777 == 0o700 and so.stat().st_mode & 0o777 == 0o644
    codegen.compiled(_fn())  # cached and trusted: loaded again
    so.chmod(0o666)
    with pytest.raises(ConfigError) as err:
        codegen.compiled(_fn())
    assert str(so) in str(err.value) and "group and others" in str(err.value)


@pytest.mark.skipif(os.getuid() != 0, reason="needs to chown a file to another user")
def test_a_library_of_another_owner_is_refused(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    cache.mkdir(mode=0o700)
    monkeypatch.setenv("NEUROPLAN_CACHE", str(cache))
    lib = cache / "x.so"
    lib.write_bytes(b"")
    os.chown(lib, 12345, -1)
    with pytest.raises(ConfigError, match="owned by uid 12345"):
        codegen.check_cache(lib)


def test_run_refuses_an_untrusted_cache_with_exit_2_and_writes_nothing(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    cache.chmod(0o777)
    out = tmp_path / "results"
    exp = tmp_path / "e.yaml"
    exp.write_text(yaml.safe_dump({"experiment": "e", "terrains": ["quick"], "vehicles": ["uwv"], "planners": ["dsp"],
                                   "starts": [0], "output": str(out)}))
    env = {**os.environ, "NEUROPLAN_CACHE": str(cache), "NEUROPLAN_JIT": "1"}
    proc = subprocess.run([sys.executable, "-m", "neuroplan.cli", "run", str(exp)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "refusing the compile cache" in lines[0] and str(cache) in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists()
    assert not any(cache.iterdir())
