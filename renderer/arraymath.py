"""Array operations shared by the numpy and Dr.Jit code paths.

The phase-function maths (``renderer.phase``) and the slab tracer are written
once, against a small namespace of element-wise operations. ``NUMPY`` runs them
on numpy arrays; ``drjit_namespace(Float)`` runs the very same code inside a
Dr.Jit kernel. Nothing here chooses a backend: see ``renderer.backend``.

Only operations that both libraries can express element-wise belong here.
Dr.Jit 1.5 has no ``log1p``/``expm1``; both namespaces use Kahan's
compensated forms [Kahan2004]_ so the two paths round alike.

References
----------
.. [Kahan2004] W. Kahan, "A logarithm too clever by half", 2004.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

__all__ = ["ArrayNamespace", "NUMPY", "drjit_namespace"]


@dataclass(frozen=True)
class ArrayNamespace:
    """The element-wise operations the shared maths may use.

    Attributes
    ----------
    name : str
        ``"numpy"`` or ``"drjit"``.
    sqrt, exp, log, abs, tanh, sin, cos, floor : callable
        Element-wise functions.
    to_int : callable
        Truncation of a float array to a signed integer array.
    where : callable
        ``where(cond, a, b)``: ``a`` where ``cond`` holds, else ``b``.
    maximum, minimum : callable
        Element-wise extrema of two arguments.
    param : callable
        ``param(value, like)`` turns a Python float into an array value of the
        precision of ``like`` (``dr.opaque`` for Dr.Jit, so that a new
        parameter value does not compile a new kernel).
    table : callable
        ``table(values, like)``: a 1-D numpy array as a backend array.
    lookup : callable
        ``lookup(table, index)``: ``table[index]`` element-wise (a gather).
    interval : callable
        ``interval(table, x)``: for an increasing ``table`` of n nodes, the
        index i in [0, n-2] with ``table[i] <= x < table[i+1]`` (clamped).
    """

    name: str
    sqrt: Callable[[Any], Any]
    exp: Callable[[Any], Any]
    log: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    tanh: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    floor: Callable[[Any], Any]
    to_int: Callable[[Any], Any]
    where: Callable[[Any, Any, Any], Any]
    maximum: Callable[[Any, Any], Any]
    minimum: Callable[[Any, Any], Any]
    param: Callable[[float, Any], Any]
    table: Callable[[Any, Any], Any]
    lookup: Callable[[Any, Any], Any]
    interval: Callable[[Any, Any], Any]

    def clip(self, x, lo, hi):
        """``x`` limited to ``[lo, hi]``."""
        return self.minimum(self.maximum(x, lo), hi)

    def log1p(self, x):
        """``log(1 + x)`` accurate for small ``x`` (Kahan's compensated form)."""
        u = 1.0 + x
        d = u - 1.0
        safe_d = self.where(d == 0.0, 1.0, d)
        return self.where(d == 0.0, x, self.log(u) * (x / safe_d))

    def expm1(self, x):
        """``exp(x) - 1`` accurate for small ``x`` (Kahan's compensated form)."""
        u = self.exp(x)
        lu = self.log(u)
        safe_lu = self.where((u == 1.0) | (lu == 0.0), 1.0, lu)
        general = (u - 1.0) * (x / safe_lu)
        return self.where(u == 1.0, x, self.where(u == 0.0, -1.0, general))


def _np_log(x):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.log(x)


def _np_param(value, like):
    dtype = np.asarray(like).dtype
    if dtype not in (np.float32, np.float64):
        dtype = np.dtype(np.float64)
    return np.asarray(value, dtype=dtype)


def _np_table(values, like):
    return np.asarray(values, dtype=_np_param(0.0, like).dtype)


def _np_interval(table, x):
    i = np.searchsorted(table, x, side="right") - 1
    return np.clip(i, 0, len(table) - 2)


NUMPY = ArrayNamespace(
    name="numpy",
    sqrt=np.sqrt,
    exp=np.exp,
    log=_np_log,
    abs=np.abs,
    tanh=np.tanh,
    sin=np.sin,
    cos=np.cos,
    floor=np.floor,
    to_int=lambda x: np.asarray(x).astype(np.int64),
    where=np.where,
    maximum=np.maximum,
    minimum=np.minimum,
    param=_np_param,
    table=_np_table,
    lookup=lambda table, index: table[index],
    interval=_np_interval,
)


def drjit_namespace(float_type) -> ArrayNamespace:
    """The namespace for Dr.Jit arrays of type ``float_type``.

    Parameters
    ----------
    float_type : type
        A Dr.Jit floating-point array type, for example ``drjit.llvm.Float``.
        Import it through ``renderer.backend`` so the LLVM check runs first.
    """
    import drjit as dr

    index_type = dr.uint32_array_t(float_type)
    int_type = dr.int32_array_t(float_type)

    def interval(table, x):
        n = dr.width(table)
        i = dr.binary_search(0, n - 1, lambda j: dr.gather(float_type, table, j) <= x)
        return dr.clip(index_type(i), 1, n - 1) - 1

    return ArrayNamespace(
        name="drjit",
        sqrt=dr.sqrt,
        exp=dr.exp,
        log=dr.log,
        abs=dr.abs,
        tanh=dr.tanh,
        sin=dr.sin,
        cos=dr.cos,
        floor=dr.floor,
        to_int=int_type,
        where=dr.select,
        maximum=dr.maximum,
        minimum=dr.minimum,
        param=lambda value, like=None: dr.opaque(float_type, value),
        table=lambda values, like=None: float_type(np.asarray(values, dtype=np.float32)),
        lookup=lambda table, index: dr.gather(float_type, table, index),
        interval=interval,
    )
