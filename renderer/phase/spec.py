"""The compact text form of a phase function, for the CLI, reports and JSON.

Grammar (whitespace around ``*`` and ``+`` is ignored)::

    spec    := lobe | weight "*" lobe "+" weight "*" lobe
    lobe    := "hg:" G | "vmf:" KAPPA | "iso" | "tab:" THETA/VALUE{,THETA/VALUE}
    weights : two numbers in [0, 1] that sum to 1

Examples: ``hg:0.8``, ``vmf:25``, ``vmf:-5``, ``iso``,
``0.9*vmf:25+0.1*hg:-0.3``, ``0.7*hg:0.8+0.3*iso``.

Round trip. ``parse_phase(p.to_spec()) == p`` for every phase function, and
``parse_phase(s).to_spec() == s`` for every canonical ``s``: numbers are
written in Python's shortest exact form without a trailing ``.0``; the second
weight of a mixture is written as ``1 - w`` to 15 significant digits (the
first weight carries the exact value).
"""

from __future__ import annotations

import math
import re

from renderer.phase.base import ParameterRangeError, PhaseFunction
from renderer.phase.henyey_greenstein import G_MAX, HenyeyGreenstein
from renderer.phase.isotropic import Isotropic
from renderer.phase.mixture import Mixture
from renderer.phase.tabulated import Tabulated
from renderer.phase.von_mises_fisher import KAPPA_MAX, VonMisesFisher

__all__ = ["parse_phase", "PhaseSpecError", "format_number", "SPEC_HELP"]

SPEC_HELP = (
    f"a phase function is hg:G (G in [-{G_MAX:g}, {G_MAX:g}]), vmf:KAPPA "
    f"(KAPPA in [-{KAPPA_MAX:g}, {KAPPA_MAX:g}], negative = backward), iso, "
    "tab:THETA/VALUE,..., or a mixture W*LOBE+(1-W)*LOBE such as 0.9*vmf:25+0.1*hg:-0.3"
)

_WEIGHT_SUM_TOLERANCE = 1e-9


class PhaseSpecError(ValueError):
    """A phase-function text form that does not parse or is out of range."""


def format_number(x: float) -> str:
    """Shortest exact decimal form of ``x``, without a trailing ``.0``."""
    x = float(x) + 0.0
    text = repr(x)
    return text[:-2] if text.endswith(".0") else text


def format_mixture(mixture: Mixture) -> str:
    """The text form of a two-lobe mixture."""
    w = mixture.weight
    second = format(1.0 - w, ".15g")
    return f"{format_number(w)}*{mixture.first.to_spec()}+{second}*{mixture.second.to_spec()}"


def format_tabulated(table: Tabulated) -> str:
    """The text form of a tabulated phase function (exact, and long)."""
    pairs = ",".join(
        f"{format_number(t)}/{format_number(v)}" for t, v in zip(table.theta_rad, table.values)
    )
    return f"tab:{pairs}"


def _number(text: str, what: str, spec: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise PhaseSpecError(f"{what} {text!r} in {spec!r} is not a number; {SPEC_HELP}") from None
    if not math.isfinite(value):
        raise PhaseSpecError(f"{what} {text!r} in {spec!r} must be finite")
    return value


def _parse_lobe(text: str, spec: str) -> PhaseFunction:
    text = text.strip()
    name, _, arg = text.partition(":")
    name = name.strip().lower()
    try:
        if name == "iso" and not arg:
            return Isotropic()
        if name == "hg" and arg:
            return HenyeyGreenstein(_number(arg, "hg g", spec))
        if name == "vmf" and arg:
            return VonMisesFisher(_number(arg, "vmf kappa", spec))
        if name == "tab" and arg:
            thetas, values = [], []
            for pair in arg.split(","):
                theta_text, slash, value_text = pair.partition("/")
                if not slash:
                    raise PhaseSpecError(
                        f"tabulated entry {pair!r} in {spec!r} must be THETA_RAD/VALUE"
                    )
                thetas.append(_number(theta_text, "tab theta", spec))
                values.append(_number(value_text, "tab value", spec))
            return Tabulated(thetas, values)
    except PhaseSpecError:
        raise
    except (ParameterRangeError, ValueError) as err:
        raise PhaseSpecError(f"in {spec!r}: {err}") from None
    raise PhaseSpecError(f"unknown lobe {text!r} in {spec!r}; {SPEC_HELP}")


_TERM = re.compile(r"^\s*([^*]+?)\s*\*\s*(.+?)\s*$")


def _split_terms(spec: str) -> list[str]:
    """Split at the ``+`` that joins two terms (not a sign inside a number)."""
    body = spec.strip()
    cuts = [m.start() for m in re.finditer(r"\+", body)
            if m.start() > 0 and body[m.start() - 1] not in "eE:*/,+"]
    if not cuts:
        return [body]
    if len(cuts) > 1:
        raise PhaseSpecError(f"{spec!r} has more than two terms; slabfit mixes two lobes")
    return [body[: cuts[0]], body[cuts[0] + 1:]]


def parse_phase(spec: str) -> PhaseFunction:
    """Parse the text form of a phase function.

    Parameters
    ----------
    spec : str
        See the module docstring for the grammar.

    Returns
    -------
    PhaseFunction

    Raises
    ------
    PhaseSpecError
        Naming the part of ``spec`` that is malformed or out of range, and the
        valid range.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise PhaseSpecError(f"empty phase spec; {SPEC_HELP}")
    terms = _split_terms(spec)
    if len(terms) == 1:
        match = _TERM.match(terms[0])
        if match and not match.group(1).strip().lower().startswith(("hg", "vmf", "iso", "tab")):
            weight = _number(match.group(1), "weight", spec)
            if abs(weight - 1.0) > _WEIGHT_SUM_TOLERANCE:
                raise PhaseSpecError(f"a single lobe in {spec!r} must have weight 1, got {weight!r}")
            return _parse_lobe(match.group(2), spec)
        return _parse_lobe(terms[0], spec)
    parsed = []
    for term in terms:
        match = _TERM.match(term)
        if not match:
            raise PhaseSpecError(f"mixture term {term.strip()!r} in {spec!r} needs a weight: W*LOBE")
        weight = _number(match.group(1), "weight", spec)
        if not 0.0 <= weight <= 1.0:
            raise PhaseSpecError(
                f"weight {match.group(1)!r} in {spec!r} is outside the valid range [0, 1]"
            )
        parsed.append((weight, _parse_lobe(match.group(2), spec)))
    (w1, first), (w2, second) = parsed
    if abs(w1 + w2 - 1.0) > _WEIGHT_SUM_TOLERANCE:
        raise PhaseSpecError(f"weights {w1!r} and {w2!r} in {spec!r} must sum to 1")
    return Mixture(w1, first, second)
