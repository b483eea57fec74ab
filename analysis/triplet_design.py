"""The design of the paired-comparison (triplet) experiment (Sec. 6.1-6.4).

Each trial shows a reference image in the middle and two candidates left and
right; the observer answers which candidate is more similar to the
reference (keys Q and P, Sec. 6.1). The design follows Sec. 6.2-6.3:

* **main parts**: all n C(n-1, 2) triplets (29,640 for n = 40; the paper
  rounds to 30,000) randomly permuted and divided into ``observers`` parts
  of ``trials_per_observer`` (15 x 2000 in the paper). If the parts need
  fewer triplets than there are, a random subset is used; if more, the
  permutation is repeated (a fresh one each time) and the design says so;
* **consistency group** (Sec. 6.4): ``consistency_observers`` observers all
  judge the same ``consistency_trials`` randomly chosen triplets (8 x 2000 in
  the paper), each in their own order and positions;
* **within-observer repeats** and **catch trials** (this implementation's
  quality control, not in the paper): a few main triplets shown again later
  with the candidates swapped, and trials where one candidate *is* the
  reference image (the right answer is certain);
* **practice**: ``practice_trials`` (20) random triplets before the blocks,
  excluded from every analysis;
* **positions**: for every observer, exactly half of the trials (rounded)
  show the first candidate on the left, the rest on the right, in random
  order (counterbalanced); the positions are part of the design and logged;
* **blocks** of ``block_size`` (100) trials with rests between them.

Everything is decided by ``seed``: the same arguments give the same design.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from analysis.observers import all_triplets

__all__ = ["Trial", "ObserverPlan", "ExperimentDesign", "make_design", "TRIAL_KINDS"]

#: What a trial is for.
TRIAL_KINDS = ("practice", "main", "repeat", "catch")


@dataclass(frozen=True)
class Trial:
    """One trial: stimulus indices shown in the middle, left and right.

    ``kind`` is one of :data:`TRIAL_KINDS`; ``block`` is the block number
    (0-based; practice trials have block -1).
    """

    reference: int
    left: int
    right: int
    kind: str
    block: int


@dataclass(frozen=True)
class ObserverPlan:
    """The trials of one observer, in the order shown; ``group`` is ``"main"`` or ``"consistency"``."""

    group: str
    part: int
    trials: list

    def counts(self) -> dict:
        return {kind: sum(t.kind == kind for t in self.trials) for kind in TRIAL_KINDS}


@dataclass
class ExperimentDesign:
    """Every observer's trials and the settings that made them (JSON round trip)."""

    n_stimuli: int
    observers: list
    settings: dict
    notes: list = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> "ExperimentDesign":
        d = json.loads(text)
        d["observers"] = [ObserverPlan(o["group"], o["part"], [Trial(**t) for t in o["trials"]])
                          for o in d["observers"]]
        return cls(**d)


def _positions(rng, triplets: np.ndarray) -> np.ndarray:
    """(reference, left, right) with exactly half the candidate pairs swapped, in random places."""
    n = len(triplets)
    swap = np.zeros(n, dtype=bool)
    swap[: n // 2] = True
    rng.shuffle(swap)
    out = triplets.copy()
    out[swap, 1], out[swap, 2] = triplets[swap, 2], triplets[swap, 1]
    return out


def _plan(rng, group: str, part: int, main: np.ndarray, practice: np.ndarray, n: int,
          repeats: int, catch: int, block_size: int) -> ObserverPlan:
    rows: list[tuple[int, int, int, str]] = [(int(a), int(b), int(c), "main") for a, b, c in
                                             _positions(rng, main)]
    if repeats:
        pick = rng.choice(len(main), size=min(repeats, len(main)), replace=False)
        for idx in pick:  # shown again with the candidates swapped, in the second half of the session
            a, b, c, _ = rows[idx]
            rows.append((a, c, b, "repeat"))
    for _ in range(catch):
        ref, other = rng.choice(n, size=2, replace=False)
        left_is_ref = bool(rng.integers(2))
        rows.append((int(ref), int(ref if left_is_ref else other), int(other if left_is_ref else ref), "catch"))
    main_rows, extra = rows[: len(main)], rows[len(main):]
    order = rng.permutation(len(main_rows)).tolist()
    shuffled = [main_rows[i] for i in order]
    # extras go at random places in the second half (a repeat after its original, with high probability)
    for row in extra:
        at = int(rng.integers(len(shuffled) // 2, len(shuffled) + 1))
        shuffled.insert(at, row)
    trials = [Trial(a, b, c, "practice", -1) for a, b, c in _positions(rng, practice).tolist()]
    trials += [Trial(a, b, c, kind, i // block_size) for i, (a, b, c, kind) in enumerate(shuffled)]
    return ObserverPlan(group, part, trials)


def make_design(n_stimuli: int, observers: int = 15, trials_per_observer: int = 2000,
                consistency_observers: int = 0, consistency_trials: int = 2000, practice_trials: int = 20,
                repeats_per_observer: int = 0, catch_per_observer: int = 0, block_size: int = 100,
                seed: int = 0) -> ExperimentDesign:
    """The experiment's design (module docstring).

    Parameters
    ----------
    n_stimuli : int
        Number of stimulus images (40 in the paper), >= 3.
    observers, trials_per_observer : int
        Main parts (Sec. 6.2: 15 and 2000).
    consistency_observers, consistency_trials : int
        The consistency group of Sec. 6.4 (8 and 2000); 0 observers for none.
    practice_trials : int
        Practice before the blocks (Sec. 6.3: 20).
    repeats_per_observer, catch_per_observer : int
        Quality-control trials added to each observer's session.
    block_size : int
        Trials per block between rests (Sec. 6.3: 100).
    seed : int
    """
    for name, value, low in (("n_stimuli", n_stimuli, 3), ("observers", observers, 0),
                             ("trials_per_observer", trials_per_observer, 1),
                             ("consistency_observers", consistency_observers, 0),
                             ("consistency_trials", consistency_trials, 1),
                             ("practice_trials", practice_trials, 0),
                             ("repeats_per_observer", repeats_per_observer, 0),
                             ("catch_per_observer", catch_per_observer, 0), ("block_size", block_size, 1)):
        if int(value) != value or value < low:
            raise ValueError(f"`{name}` = {value!r} must be an integer >= {low}")
    if observers + consistency_observers == 0:
        raise ValueError("the design needs at least one observer (`observers` or `consistency_observers`)")
    if repeats_per_observer > trials_per_observer:
        raise ValueError("`repeats_per_observer` cannot exceed `trials_per_observer`")
    rng = np.random.default_rng(seed)
    everything = all_triplets(n_stimuli)
    notes = []
    needed = observers * trials_per_observer
    permuted = [everything[rng.permutation(len(everything))]]
    while sum(len(p) for p in permuted) < needed:
        permuted.append(everything[rng.permutation(len(everything))])
    if len(permuted) > 1:
        notes.append(f"{needed} main trials exceed the {len(everything)} distinct triplets: "
                     f"each triplet is judged by up to {len(permuted)} observers")
    elif needed < len(everything):
        notes.append(f"the main parts cover {needed} of the {len(everything)} triplets")
    pool = np.concatenate(permuted)[:needed]
    plans = []
    for part in range(observers):
        main = pool[part * trials_per_observer:(part + 1) * trials_per_observer]
        practice = everything[rng.choice(len(everything), size=practice_trials, replace=True)]
        plans.append(_plan(rng, "main", part, main, practice, n_stimuli, repeats_per_observer,
                           catch_per_observer, block_size))
    if consistency_observers:
        shared = everything[rng.choice(len(everything), size=min(consistency_trials, len(everything)),
                                       replace=False)]
        for m in range(consistency_observers):
            practice = everything[rng.choice(len(everything), size=practice_trials, replace=True)]
            plans.append(_plan(rng, "consistency", m, shared, practice, n_stimuli, repeats_per_observer,
                               catch_per_observer, block_size))
    settings = dict(observers=observers, trials_per_observer=trials_per_observer,
                    consistency_observers=consistency_observers, consistency_trials=consistency_trials,
                    practice_trials=practice_trials, repeats_per_observer=repeats_per_observer,
                    catch_per_observer=catch_per_observer, block_size=block_size, seed=seed,
                    distinct_triplets=int(len(everything)))
    return ExperimentDesign(n_stimuli, plans, settings, notes)
