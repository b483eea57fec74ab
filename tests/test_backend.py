"""Backend choice: LLVM version checked before the LLVM backend is used."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from renderer.backend import MIN_LLVM_MAJOR, find_libllvm, select_backend


def test_find_libllvm_parses_versions_newest_first(tmp_path):
    for name in ("libLLVM-14.so.1", "libLLVM-15.so", "libLLVM.so.19.1", "libLLVM-17.so", "libLTO.so"):
        (tmp_path / name).write_bytes(b"")
    found = [(v, Path(p).name) for v, p in find_libllvm((str(tmp_path),)) if str(tmp_path) in p]
    assert [v[0] for v, _ in found] == [19, 17, 15, 14]


def test_unknown_backend_name_lists_the_valid_ones():
    with pytest.raises(ValueError, match="valid backends: auto, cuda, llvm, numpy"):
        select_backend("vulkan")


def test_numpy_backend_is_always_available():
    backend = select_backend("numpy")
    assert backend.name == "numpy" and backend.mitsuba_variant == "scalar_rgb"


def _old_llvm():
    return next((p for v, p in find_libllvm() if v[0] < MIN_LLVM_MAJOR), None)


_PROBE = """
import sys
from renderer.backend import select_backend, BackendUnavailableError
try:
    b = select_backend()
    print("chose", b.name, b.reason)
except BackendUnavailableError as err:
    print("refused", err)
    sys.exit(3)
"""


@pytest.mark.skipif(_old_llvm() is None, reason="no libLLVM < 16 on this machine to test against")
@pytest.mark.parametrize("requested,expect_rc,expect", [
    ("llvm", 3, "refused backend 'llvm' requested but Dr.Jit loaded libLLVM 1"),
    ("auto", 0, "chose numpy fallback"),
])
def test_old_llvm_is_refused_or_avoided_never_aborts(requested, expect_rc, expect):
    # With libLLVM 14/15 Dr.Jit aborts the process on its first kernel; the
    # check must run first and turn that into an error or a fallback.
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=_old_llvm(), SLABFIT_BACKEND=requested)
    done = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == expect_rc, done.stderr
    assert expect in done.stdout
    assert "apt-get install -y libllvm19" in done.stdout or requested == "auto"


def test_the_default_backend_here_compiles_a_kernel_with_minimum():
    # The operation that aborts with LLVM 15 (fminimum) runs with the chosen backend.
    from renderer.backend import array_namespace

    backend = select_backend()
    if backend.name == "numpy":
        pytest.skip(backend.reason)
    xp = array_namespace()
    import drjit as dr
    from renderer.backend import dr_float_type

    x = dr_float_type()([1.0, 2.0, 3.0])
    assert list(xp.minimum(x, 2.0)) == [1.0, 2.0, 2.0]
    assert dr is not None
