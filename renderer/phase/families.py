"""Parametric phase-function families (Sec. 3.3, 8.1), and their unbounded coordinates.

Each family is a set of named parameters with physical bounds, a map to
unbounded coordinates for the optimiser and the sampler (a logistic map of
each bounded interval, so every real vector is a valid phase function), and
a builder of the :class:`~renderer.phase.PhaseFunction`.

=========  ============================================  =====================
family     phase function                                parameters
=========  ============================================  =====================
hg         HG(g)                                         g in [0, 0.98]
vmf        vMF(kappa)                                    kappa in [0.05, 150]
hg+iso     w HG(g) + (1 - w) iso                         g, w in [0.05, 1]
vmf+iso    w vMF(kappa) + (1 - w) iso                    kappa, w
hg+hg      w HG(g_f) + (1 - w) HG(g_b)                   g_f, g_b in [-0.95, 0], w in [0.5, 1]
vmf+hg     w vMF(kappa_f) + (1 - w) HG(g_b)              kappa_f, g_b, w
hg+vmf     w HG(g_f) + (1 - w) vMF(kappa_b)              g_f, kappa_b in [-150, -0.05], w
vmf+vmf    w vMF(kappa_f) + (1 - w) vMF(kappa_b)         kappa_f, kappa_b, w
=========  ============================================  =====================

The forward lobe is forward and the backward lobe backward by construction
(their bounds), and ``w >= 0.5`` keeps the forward lobe the main one. C-bar
>= 0 (the paper's set, Sec. 4.1) is checked by :meth:`Family.feasible`; the
fit treats an infeasible point as having no likelihood. kappa is mapped on a
log scale (its effect on the phase function is roughly logarithmic).
Optionally ``sigma_s_per_mm`` and ``sigma_a_per_mm`` are fitted too, on log
scales, within [0.05, 50] and [1e-4, 5] per mm.

The *appearance coordinates* (:meth:`Family.appearance_from_unit`) are the
unit box with the forward lobe's coordinate replaced by the family's C-bar
(Eq. 5): C-bar is the first appearance axis (Sec. 6), so phase functions of
one appearance (Fig. 1a: w g = const for hg+iso) lie along the other axes
there, not on a curve across them. The posterior samples in them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from renderer.phase import (HenyeyGreenstein, Isotropic, Mixture, PhaseFunction, VonMisesFisher, langevin,
                            vmf_kappa_from_mean_cosine)

__all__ = ["Parameter", "Family", "FAMILIES", "family", "family_of", "FamilyError"]


class FamilyError(ValueError):
    """An unknown family name or a parameter vector of the wrong size."""


@dataclass(frozen=True)
class Parameter:
    """A bounded parameter; ``log`` maps it on a log scale of its magnitude."""

    name: str
    lo: float
    hi: float
    log: bool = False

    def _edges(self):
        if self.log:
            sign = -1.0 if self.hi < 0 else 1.0
            a, b = sorted((math.log(abs(self.lo)), math.log(abs(self.hi))))
            return sign, a, b
        return 1.0, self.lo, self.hi

    def to_unbounded(self, value: float) -> float:
        sign, a, b = self._edges()
        x = math.log(abs(value)) if self.log else value
        f = (x - a) / (b - a)
        f = min(max(f, 1e-12), 1.0 - 1e-12)
        return math.log(f / (1.0 - f))

    def from_unbounded(self, z: float) -> float:
        sign, a, b = self._edges()
        f = 0.5 * (1.0 + math.tanh(0.5 * float(np.clip(z, -700.0, 700.0))))  # logistic
        x = a + f * (b - a)
        value = sign * math.exp(x) if self.log else x
        return min(max(value, min(self.lo, self.hi)), max(self.lo, self.hi))

    def values_from_unit(self, unit) -> np.ndarray:
        """Vectorised: unit-box coordinates (the logistic of the unbounded ones) -> values."""
        sign, a, b = self._edges()
        x = a + np.clip(np.asarray(unit, dtype=np.float64), 0.0, 1.0) * (b - a)
        values = sign * np.exp(x) if self.log else x
        return np.clip(values, min(self.lo, self.hi), max(self.lo, self.hi))

    def unit_from_values(self, values) -> np.ndarray:
        """Vectorised inverse of :meth:`values_from_unit` (clipped to [1e-12, 1 - 1e-12])."""
        sign, a, b = self._edges()
        values = np.asarray(values, dtype=np.float64)
        x = np.log(np.maximum(np.abs(values), 1e-300)) if self.log else values
        return np.clip((x - a) / (b - a), 1e-12, 1.0 - 1e-12)


_G_FORWARD = Parameter("g", 0.0, 0.98)
_KAPPA_FORWARD = Parameter("kappa", 0.05, 150.0, log=True)
_WEIGHT_ISO = Parameter("w", 0.05, 1.0)
_WEIGHT_MIX = Parameter("w", 0.5, 1.0)
_G_BACKWARD = Parameter("g_b", -0.95, 0.0)
_KAPPA_BACKWARD = Parameter("kappa_b", -150.0, -0.05, log=True)
_MEDIUM = (Parameter("sigma_s_per_mm", 0.05, 50.0, log=True),
           Parameter("sigma_a_per_mm", 1e-4, 5.0, log=True))
#: The reduced scattering coefficient sigma_s (1 - C-bar) of the similarity coordinates: sigma_s's
#: range times 1 - C-bar over C-bar in [-1, the vMF lobe's largest, 0.9933] (3.3e-4 to 100).
_REDUCED_SCATTERING = Parameter("reduced_sigma_s_per_mm", 1e-4, 100.0, log=True)
#: The effective attenuation sqrt(3 sigma_a (sigma_a + sigma_s')) of the similarity coordinates: over
#: sigma_a's and sigma_s''s ranges, 2.4e-4 to 40 per mm.
_EFFECTIVE_ATTENUATION = Parameter("sigma_tr_per_mm", 1e-4, 50.0, log=True)


def _lobe(kind: str, value: float) -> PhaseFunction:
    return HenyeyGreenstein(value) if kind == "hg" else VonMisesFisher(value)


def _lobe_mean_cosine(kind: str, values) -> np.ndarray:
    """Vectorised C-bar of HG lobes (g) or vMF lobes (the Langevin function of kappa)."""
    values = np.asarray(values, dtype=np.float64)
    return values if kind == "hg" else langevin(values)


@dataclass(frozen=True)
class Family:
    """A phase-function family (module docstring).

    Attributes
    ----------
    name : str
    parameters : tuple of Parameter
        Phase-function parameters, then the medium's when ``fit_medium``.
    fit_medium : bool
    """

    name: str
    parameters: tuple
    fit_medium: bool = False
    _forward: str = field(default="hg", repr=False)
    _second: str | None = field(default=None, repr=False)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def dimension(self) -> int:
        return len(self.parameters)

    @property
    def has_vmf_forward_lobe(self) -> bool:
        return self._forward == "vmf"

    def with_medium(self, fit_medium: bool = True) -> "Family":
        params = tuple(p for p in self.parameters if p not in _MEDIUM)
        if fit_medium:
            params = params + _MEDIUM
        return Family(self.name, params, fit_medium, self._forward, self._second)

    def _values(self, values) -> list[float]:
        values = [float(v) for v in np.atleast_1d(values)]
        if len(values) != self.dimension:
            raise FamilyError(f"family {self.name!r} has {self.dimension} parameters "
                              f"({', '.join(self.names)}), got {len(values)}")
        return values

    def phase(self, values) -> PhaseFunction:
        """The phase function at natural parameter ``values``."""
        v = self._values(values)
        forward = _lobe(self._forward, v[0])
        if self._second is None:
            return forward
        if self._second == "iso":
            return Mixture(v[1], forward, Isotropic())
        backward = _lobe(self._second, v[1])
        return Mixture(v[2], forward, backward)

    def medium(self, values) -> tuple[float, float] | None:
        """(sigma_s, sigma_a) when the medium is fitted, else None."""
        if not self.fit_medium:
            return None
        v = self._values(values)
        return v[-2], v[-1]

    def feasible(self, values) -> bool:
        """C-bar >= 0 (Sec. 4.1)."""
        return self.phase(values).mean_cosine >= 0.0

    def to_unbounded(self, values) -> np.ndarray:
        return np.array([p.to_unbounded(x) for p, x in zip(self.parameters, self._values(values))])

    def from_unbounded(self, z) -> np.ndarray:
        z = np.atleast_1d(np.asarray(z, dtype=np.float64))
        if z.shape != (self.dimension,):
            raise FamilyError(f"family {self.name!r} takes {self.dimension} coordinates, got {z.shape}")
        return np.array([p.from_unbounded(x) for p, x in zip(self.parameters, z)])

    def to_unit(self, values) -> np.ndarray:
        """Natural values -> the unit box (the logistic of the unbounded coordinates)."""
        return 1.0 / (1.0 + np.exp(-self.to_unbounded(values)))

    def from_unit(self, unit) -> np.ndarray:
        """The unit box (the optimiser's coordinates) -> natural values."""
        unit = np.clip(np.asarray(unit, dtype=np.float64), 1e-9, 1.0 - 1e-9)
        return self.from_unbounded(np.log(unit / (1.0 - unit)))

    def _other_lobe(self, unit: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(w, C-bar of the second lobe) at unit-box rows: (1, 0) for a single lobe."""
        n = unit.shape[0]
        if self._second is None:
            return np.ones(n), np.zeros(n)
        k = self._weight_index
        w = self.parameters[k].values_from_unit(unit[:, k])
        if self._second == "iso":
            return w, np.zeros(n)
        return w, _lobe_mean_cosine(self._second, self.parameters[1].values_from_unit(unit[:, 1]))

    def forward_mean_cosine_range(self) -> tuple[float, float]:
        """C-bar of the forward lobe at its parameter's bounds (the family's C-bar lies below the top)."""
        p = self.parameters[0]
        lo, hi = _lobe_mean_cosine(self._forward, [p.lo, p.hi])
        return float(lo), float(hi)

    def appearance_from_unit(self, unit) -> np.ndarray:
        """Unit-box points -> appearance coordinates (module docstring).

        The forward lobe's coordinate becomes the family's C-bar, Eq. (5):
        ``w C_f + (1 - w) C_b`` (``C_f`` = g for HG, the Langevin function of
        kappa for vMF); the other coordinates are kept. Rows are points.
        """
        unit = np.asarray(unit, dtype=np.float64)
        rows = np.atleast_2d(unit)
        w, c_b = self._other_lobe(rows)
        c_f = _lobe_mean_cosine(self._forward, self.parameters[0].values_from_unit(rows[:, 0]))
        z = rows.copy()
        z[:, 0] = w * c_f + (1.0 - w) * c_b
        return z.reshape(unit.shape)

    def unit_from_appearance(self, z) -> np.ndarray:
        """Appearance coordinates -> unit-box points; NaN rows where there is none.

        The forward lobe's C-bar that gives the row's C-bar with its other
        coordinates, ``(C-bar - (1 - w) C_b) / w``, inverted (vMF: Newton on the
        Langevin function). Rows with C-bar < 0 (infeasible, Sec. 4.1) or whose
        forward lobe would leave its bounds are NaN.
        """
        z = np.asarray(z, dtype=np.float64)
        rows = np.atleast_2d(z)
        w, c_b = self._other_lobe(rows)
        c_f = (rows[:, 0] - (1.0 - w) * c_b) / w
        lo, hi = self.forward_mean_cosine_range()
        ok = (rows[:, 0] >= 0.0) & (c_f >= lo) & (c_f <= hi) & np.all(np.isfinite(rows), axis=1)
        c_f = np.clip(np.where(ok, c_f, 0.5 * (lo + hi)), lo, hi)
        value = c_f if self._forward == "hg" else vmf_kappa_from_mean_cosine(c_f)
        unit = rows.copy()
        unit[:, 0] = self.parameters[0].unit_from_values(value)
        unit[~ok] = np.nan
        return unit.reshape(z.shape)

    def similarity_from_unit(self, unit) -> np.ndarray:
        """Unit-box points -> similarity coordinates (rows are points): with the medium fitted, its
        coordinates replaced by those of the reduced scattering coefficient sigma_s' = sigma_s
        (1 - C-bar) and of the diffusion's effective attenuation sigma_tr = sqrt(3 sigma_a (sigma_a +
        sigma_s')), on log scales (``_REDUCED_SCATTERING``, ``_EFFECTIVE_ATTENUATION``); the unit box
        without it.

        The similarity relation [Wyman1989]_: a slab's diffuse glow far from the entry point depends
        on sigma_s and the phase function through sigma_s' (and sigma_a), and with the exposure
        profiled out its decay is set by sigma_tr [Farrell1992]_. So the likelihood of a lobe with its
        medium has curved ridges across the unit box's g, sigma_s and sigma_a axes (soap_hg: log L
        -30,500 at the truth's g 0.5, sigma_s 0.99; -32,000 at g 0.3 with sigma_s 0.71; CRS2 in the
        unit box ended at g 0.18 with sigma_s 0.54 and at g 0.91 with 3.9, session 31); here they
        follow the axes. The phase function's coordinates are kept.

        .. [Wyman1989] D. R. Wyman, M. S. Patterson, J. Bonen, "Similarity relations for the
           interaction parameters in radiation transport", Appl. Opt. 28 (1989) 5243.
        .. [Farrell1992] T. J. Farrell, M. S. Patterson, B. Wilson, "A diffusion theory model of
           spatially resolved, steady-state diffuse reflectance", Med. Phys. 19 (1992) 879.
        """
        unit = np.asarray(unit, dtype=np.float64)
        rows = np.atleast_2d(unit).copy()
        if self.fit_medium:
            k = self.dimension - 2
            c = self.appearance_from_unit(rows)[:, 0]
            sigma_s = self.parameters[k].values_from_unit(rows[:, k])
            sigma_a = self.parameters[k + 1].values_from_unit(rows[:, k + 1])
            reduced = sigma_s * (1.0 - c)
            rows[:, k] = _REDUCED_SCATTERING.unit_from_values(reduced)
            rows[:, k + 1] = _EFFECTIVE_ATTENUATION.unit_from_values(np.sqrt(3.0 * sigma_a * (sigma_a + reduced)))
        return rows.reshape(unit.shape)

    def unit_from_similarity(self, z) -> np.ndarray:
        """Similarity coordinates -> unit-box points (:meth:`similarity_from_unit`); NaN rows where
        sigma_s = sigma_s' / (1 - C-bar) or sigma_a (the positive root of 3 sigma_a^2 + 3 sigma_a
        sigma_s' = sigma_tr^2) leaves its range, or where a row is NaN already."""
        z = np.asarray(z, dtype=np.float64)
        rows = np.atleast_2d(z).copy()
        if self.fit_medium:
            k = self.dimension - 2
            c = self.appearance_from_unit(rows)[:, 0]
            reduced = _REDUCED_SCATTERING.values_from_unit(rows[:, k])
            sigma_tr = _EFFECTIVE_ATTENUATION.values_from_unit(rows[:, k + 1])
            # the root without cancellation: 2 sigma_tr^2 / (3 sigma_s' + sqrt(9 sigma_s'^2 + 12 sigma_tr^2))
            sigma_a = 2.0 * sigma_tr**2 / (3.0 * reduced + np.sqrt(9.0 * reduced**2 + 12.0 * sigma_tr**2))
            with np.errstate(divide="ignore", invalid="ignore"):
                sigma_s = reduced / (1.0 - c)
            ps, pa = self.parameters[k], self.parameters[k + 1]
            ok = (np.all(np.isfinite(rows), axis=1) & (c < 1.0) & (sigma_s >= ps.lo) & (sigma_s <= ps.hi)
                  & (sigma_a >= pa.lo) & (sigma_a <= pa.hi))
            rows[:, k] = ps.unit_from_values(np.where(ok, sigma_s, ps.lo))
            rows[:, k + 1] = pa.unit_from_values(np.where(ok, sigma_a, pa.lo))
            rows[~ok] = np.nan
        return rows.reshape(z.shape)

    def coordinates_from_unit(self, unit, appearance: bool = False, similarity: bool = False) -> np.ndarray:
        """Unit-box points -> the search's coordinates: with ``similarity`` the medium's
        (:meth:`similarity_from_unit`), then with ``appearance`` the phase function's
        (:meth:`appearance_from_unit`). In that order: the similarity map reads C-bar from the phase
        function's unit-box coordinates."""
        unit = self.similarity_from_unit(unit) if similarity else np.asarray(unit, dtype=np.float64)
        return self.appearance_from_unit(unit) if appearance else unit

    def unit_from_coordinates(self, z, appearance: bool = False, similarity: bool = False) -> np.ndarray:
        """The search's coordinates -> unit-box points (:meth:`coordinates_from_unit`'s inverse); NaN
        rows where there is no phase function of the family or the medium leaves its range."""
        z = self.unit_from_appearance(z) if appearance else np.asarray(z, dtype=np.float64)
        return self.unit_from_similarity(z) if similarity else z

    @property
    def nested_lobe(self) -> str | None:
        """The single-lobe family this one holds at ``w = 1`` (its forward lobe's); None for a lobe.

        Every two-component family holds its forward lobe alone at the upper bound of ``w``, so its
        maximum likelihood is at least the lobe's (``fitting.model_selection`` relies on it).
        """
        return None if self._second is None else self._forward

    @property
    def _weight_index(self) -> int | None:
        """Where ``w`` is among the parameters (after the lobes' own); None for a single lobe."""
        if self._second is None:
            return None
        return 1 if self._second == "iso" else 2

    def second_share(self, values) -> float:
        """The weight of the second component, ``1 - w`` (0 for a single lobe)."""
        if self._second is None:
            return 0.0
        return 1.0 - self._values(values)[self._weight_index]

    def values_at_nested(self, lobe_values) -> np.ndarray:
        """This family's natural values for the phase function of its nested lobe at ``lobe_values``.

        ``lobe_values`` are the lobe family's (its parameter, then the medium's when fitted); the
        result has ``w = 1`` and the other lobe's parameter at its centre (it carries no weight).
        """
        if self._second is None:
            raise FamilyError(f"family {self.name!r} is a single lobe: it nests no other family")
        lobe = FAMILIES[self._forward].with_medium(self.fit_medium)
        v = lobe._values(lobe_values)
        middle = [] if self._second == "iso" else [float(self.centre()[1])]
        return np.array([v[0], *middle, self.parameters[self._weight_index].hi, *v[1:]], dtype=float)

    def centre(self) -> np.ndarray:
        """A feasible interior starting point (the middle of every mapped interval)."""
        return self.from_unbounded(np.zeros(self.dimension))


FAMILIES: dict[str, Family] = {
    "hg": Family("hg", (_G_FORWARD,), _forward="hg"),
    "vmf": Family("vmf", (_KAPPA_FORWARD,), _forward="vmf"),
    "hg+iso": Family("hg+iso", (_G_FORWARD, _WEIGHT_ISO), _forward="hg", _second="iso"),
    "vmf+iso": Family("vmf+iso", (_KAPPA_FORWARD, _WEIGHT_ISO), _forward="vmf", _second="iso"),
    "hg+hg": Family("hg+hg", (_G_FORWARD, _G_BACKWARD, _WEIGHT_MIX), _forward="hg", _second="hg"),
    "vmf+hg": Family("vmf+hg", (_KAPPA_FORWARD, _G_BACKWARD, _WEIGHT_MIX), _forward="vmf", _second="hg"),
    "hg+vmf": Family("hg+vmf", (_G_FORWARD, _KAPPA_BACKWARD, _WEIGHT_MIX), _forward="hg", _second="vmf"),
    "vmf+vmf": Family("vmf+vmf", (_KAPPA_FORWARD, _KAPPA_BACKWARD, _WEIGHT_MIX), _forward="vmf",
                      _second="vmf"),
}


def family(name: str, fit_medium: bool = False) -> Family:
    """The family called ``name``; an unknown name lists the valid ones."""
    try:
        found = FAMILIES[name.strip().lower()]
    except KeyError:
        raise FamilyError(f"unknown family {name!r}; valid families: {', '.join(FAMILIES)}") from None
    return found.with_medium(fit_medium)


def family_of(phase: PhaseFunction) -> tuple[Family, np.ndarray]:
    """The family a phase function belongs to, and its natural parameters there.

    Raises
    ------
    FamilyError
        For a phase function outside every family (a tabulated one, a
        backward single lobe, a mixture whose first lobe is not forward).
    """
    def kind(lobe):
        if isinstance(lobe, HenyeyGreenstein):
            return "hg", lobe.g
        if isinstance(lobe, VonMisesFisher):
            return "vmf", lobe.kappa
        if isinstance(lobe, Isotropic):
            return "iso", None
        raise FamilyError(f"{phase.to_spec()[:40]!r} is not in a parametric family (tabulated lobe)")

    if not isinstance(phase, Mixture):
        name, value = kind(phase)
        if name == "iso":
            return FAMILIES["hg"], np.array([0.0])
        fam = FAMILIES[name]
        return fam, np.array([value])
    (fk, fv), (sk, sv) = kind(phase.first), kind(phase.second)
    name = f"{fk}+{sk}"
    if name not in FAMILIES:
        raise FamilyError(f"{phase.to_spec()!r}: no family {name!r}; valid families: {', '.join(FAMILIES)}")
    values = [fv, phase.weight] if sk == "iso" else [fv, sv, phase.weight]
    return FAMILIES[name], np.array(values, dtype=float)
