"""One record of a phase function's functionals, as printed by ``slabfit phase describe``."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from renderer.phase.base import PhaseFunction

__all__ = ["PhaseDescription", "describe"]


@dataclass(frozen=True)
class PhaseDescription:
    """The functionals of Sec. 3 and 7.1 for one phase function.

    Attributes
    ----------
    spec : str
        The text form (``renderer.phase.spec``).
    mean_cosine : float
        C-bar, Eq. (5).
    second_moment : float
        M_C, Eq. (6).
    variance : float
        V_C, Eq. (8).
    D_C : float
        1 / sqrt(1 - M_C), Eq. (9): the horizontal (sharpness) axis.
    C2 : float
        C-bar^2: the vertical (diffusion) axis, Sec. 7.1.
    """

    spec: str
    mean_cosine: float
    second_moment: float
    variance: float
    D_C: float  # noqa: N815 - the paper's symbol
    C2: float  # noqa: N815

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "PhaseDescription":
        return cls(**json.loads(text))


def describe(phase: PhaseFunction) -> PhaseDescription:
    """The :class:`PhaseDescription` of ``phase``."""
    return PhaseDescription(
        spec=phase.to_spec(),
        mean_cosine=phase.mean_cosine,
        second_moment=phase.second_moment,
        variance=phase.variance,
        D_C=phase.D_C,
        C2=phase.C2,
    )
