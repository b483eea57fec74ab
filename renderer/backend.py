"""The one place that chooses the compute backend and the Mitsuba variant.

Dr.Jit's LLVM backend *aborts the process* (it does not raise) when it
compiles some kernels against Debian's default libLLVM 14 or 15 ("LLVM ERROR:
Cannot select: fminimum"). It works with libLLVM >= 16 (``libllvm19`` on
Debian 12). This module therefore

1. before Dr.Jit is imported, points ``DRJIT_LIBLLVM_PATH`` at the newest
   libLLVM >= 16 it can find (unless the user set it);
2. asks Dr.Jit which LLVM it loaded (``drjit.detail.llvm_version``, which
   loads the library but compiles nothing, so it is safe with LLVM 15);
3. uses the LLVM backend only when that version is >= 16.

Choice, in order: the ``SLABFIT_BACKEND`` environment variable (``cuda``,
``llvm`` or ``numpy``; a named backend that is unusable is an error, never a
silent fallback), else CUDA when a GPU is present, else LLVM when usable, else
numpy. The numpy backend runs the same tracer code without JIT (slower); the
Mitsuba variant then is ``scalar_rgb``.

Nothing else in slabfit calls ``mitsuba.set_variant`` or picks a Dr.Jit type:
they ask :func:`select_backend`, :func:`mitsuba_module` and
:func:`array_namespace`.
"""

from __future__ import annotations

import functools
import glob
import os
import re
import sys
from dataclasses import dataclass

from renderer.arraymath import NUMPY, ArrayNamespace, drjit_namespace

__all__ = [
    "Backend",
    "BackendUnavailableError",
    "MIN_LLVM_MAJOR",
    "find_libllvm",
    "select_backend",
    "mitsuba_module",
    "array_namespace",
    "dr_float_type",
    "dr_array_module",
]

#: Oldest LLVM major version whose code generation Dr.Jit 1.5 survives.
MIN_LLVM_MAJOR = 16

_LIB_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)
_FIX = (
    "install LLVM >= 16 (Debian/Ubuntu: `apt-get install -y libllvm19`, which ./setup.sh does) "
    "or set DRJIT_LIBLLVM_PATH to its libLLVM shared library"
)


class BackendUnavailableError(RuntimeError):
    """The requested compute backend cannot run on this machine."""


@dataclass(frozen=True)
class Backend:
    """The compute backend chosen for this process.

    Attributes
    ----------
    name : str
        ``"cuda"``, ``"llvm"`` or ``"numpy"``.
    mitsuba_variant : str
        The Mitsuba 3 variant that goes with it.
    llvm_version : tuple of int or None
        The libLLVM version Dr.Jit loaded, when known.
    reason : str
        Why this backend was chosen (shown by ``slabfit --version``).
    """

    name: str
    mitsuba_variant: str
    llvm_version: tuple[int, int, int] | None
    reason: str


def find_libllvm(extra_dirs: tuple[str, ...] = ()) -> list[tuple[tuple[int, ...], str]]:
    """libLLVM shared libraries on this machine, newest first.

    Returns
    -------
    list of (version, path)
        ``version`` parsed from the file name (``libLLVM-19.so`` ->
        ``(19,)``, ``libLLVM.so.19.1`` -> ``(19, 1)``).
    """
    found: dict[str, tuple[int, ...]] = {}
    pattern = re.compile(r"libLLVM[-.]?(?:so\.)?(\d+)(?:\.(\d+))?")
    for directory in (*extra_dirs, *_LIB_DIRS):
        for path in glob.glob(os.path.join(directory, "libLLVM*.so*")) + glob.glob(
            os.path.join(directory, "libLLVM*.dylib")
        ):
            match = pattern.search(os.path.basename(path))
            if match:
                version = tuple(int(g) for g in match.groups() if g is not None)
                found[os.path.realpath(path)] = version
    return sorted(((v, p) for p, v in found.items()), reverse=True)


def _point_drjit_at_new_llvm() -> None:
    """Set DRJIT_LIBLLVM_PATH to the newest usable libLLVM before Dr.Jit loads one."""
    if "DRJIT_LIBLLVM_PATH" in os.environ or "drjit" in sys.modules:
        return
    for version, path in find_libllvm():
        if version[0] >= MIN_LLVM_MAJOR:
            os.environ["DRJIT_LIBLLVM_PATH"] = path
            return


def _llvm_status() -> tuple[tuple[int, int, int] | None, str]:
    """(version, problem) for Dr.Jit's LLVM backend; problem is "" when usable."""
    _point_drjit_at_new_llvm()
    try:
        import drjit as dr
    except ImportError as err:  # pragma: no cover - drjit is a hard dependency
        return None, f"Dr.Jit is not installed ({err})"
    try:
        if not dr.has_backend(dr.JitBackend.LLVM):
            return None, f"Dr.Jit found no libLLVM; {_FIX}"
        version = tuple(int(v) for v in dr.detail.llvm_version())
    except Exception as err:  # noqa: BLE001 - any failure means "not usable"
        return None, f"Dr.Jit could not initialise LLVM ({err}); {_FIX}"
    if version[0] < MIN_LLVM_MAJOR:
        return version, (
            f"Dr.Jit loaded libLLVM {'.'.join(map(str, version))}, which aborts the process "
            f"while compiling kernels (needs >= {MIN_LLVM_MAJOR}); {_FIX}"
        )
    return version, ""


def _cuda_status() -> str:
    try:
        import drjit as dr

        return "" if dr.has_backend(dr.JitBackend.CUDA) else "no CUDA device or driver"
    except Exception as err:  # noqa: BLE001
        return f"CUDA unavailable ({err})"


@functools.cache
def select_backend(requested: str | None = None) -> Backend:
    """Choose the compute backend (cached: one choice per process and request).

    Parameters
    ----------
    requested : {"auto", "cuda", "llvm", "numpy"} or None
        ``None`` reads ``SLABFIT_BACKEND`` (default ``"auto"``).

    Raises
    ------
    BackendUnavailableError
        When a backend is requested by name and cannot run here, with the
        reason and how to fix it.
    ValueError
        For an unknown backend name.
    """
    choice = (requested or os.environ.get("SLABFIT_BACKEND") or "auto").strip().lower()
    valid = ("auto", "cuda", "llvm", "numpy")
    if choice not in valid:
        raise ValueError(f"unknown backend {choice!r}; valid backends: {', '.join(valid)}")
    if choice == "numpy":
        return Backend("numpy", "scalar_rgb", None, "requested")
    llvm_version, llvm_problem = _llvm_status()
    if choice in ("auto", "cuda"):
        cuda_problem = _cuda_status()
        if not cuda_problem:
            return Backend("cuda", "cuda_ad_mono", llvm_version, "CUDA device found")
        if choice == "cuda":
            raise BackendUnavailableError(f"backend 'cuda' requested but {cuda_problem}")
    if not llvm_problem:
        return Backend("llvm", "llvm_ad_mono", llvm_version,
                       f"libLLVM {'.'.join(map(str, llvm_version))}")
    if choice == "llvm":
        raise BackendUnavailableError(f"backend 'llvm' requested but {llvm_problem}")
    return Backend("numpy", "scalar_rgb", llvm_version, f"fallback: {llvm_problem}")


@functools.cache
def mitsuba_module(requested: str | None = None):
    """Mitsuba 3 with the variant of :func:`select_backend` set (once).

    Returns
    -------
    module
        ``mitsuba``, its variant set and slabfit's plugins (``vmf``) registered.
    """
    backend = select_backend(requested)
    import mitsuba as mi

    mi.set_variant(backend.mitsuba_variant)
    from renderer.phase.mitsuba_plugin import register_plugins

    register_plugins(mi)
    return mi


@functools.cache
def array_namespace(requested: str | None = None) -> ArrayNamespace:
    """The array operations of the chosen backend (for the shared maths)."""
    backend = select_backend(requested)
    if backend.name == "numpy":
        return NUMPY
    float_type = dr_float_type(requested)
    return drjit_namespace(float_type)


@functools.cache
def dr_float_type(requested: str | None = None):
    """The single-precision Dr.Jit array type of the chosen backend.

    Raises
    ------
    BackendUnavailableError
        When the chosen backend is numpy (no Dr.Jit type).
    """
    import importlib

    module = dr_array_module(requested)
    return importlib.import_module(module.__name__ + ".ad").Float


@functools.cache
def dr_array_module(requested: str | None = None):
    """``drjit.llvm`` or ``drjit.cuda`` (non-differentiable types) for the chosen backend.

    Raises
    ------
    BackendUnavailableError
        When the chosen backend is numpy.
    """
    backend = select_backend(requested)
    if backend.name == "llvm":
        import drjit.llvm as module

        return module
    if backend.name == "cuda":
        import drjit.cuda as module

        return module
    raise BackendUnavailableError(f"no Dr.Jit module for the numpy backend ({backend.reason})")
