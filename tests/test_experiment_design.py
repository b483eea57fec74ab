"""The triplet experiment's design (Sec. 6.2-6.4) and the consistency tests against chance."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest
from scipy import stats

from analysis.axis_statistics import log_chi2_sf
from analysis.observers import consistency_test, flip_probability_for_consistency, judged_triplets
from analysis.triplet_design import ExperimentDesign, make_design


def _canonical(t):
    return (t.reference, *sorted((t.left, t.right)))


def test_paper_sized_parts_cover_every_triplet_once_before_any_repeats():
    design = make_design(40, observers=15, trials_per_observer=2000, practice_trials=0, seed=3)
    main = Counter(_canonical(t) for o in design.observers for t in o.trials)
    assert design.settings["distinct_triplets"] == 40 * 39 * 38 // 2 == 29640
    # 30,000 trials from 29,640 triplets: every triplet once, 360 of them a second time
    assert len(main) == 29640 and sum(main.values()) == 30000
    assert sorted(Counter(main.values()).items()) == [(1, 29280), (2, 360)]
    assert any("exceed" in note for note in design.notes)


def test_positions_are_counterbalanced_within_each_observer():
    design = make_design(12, observers=3, trials_per_observer=301, practice_trials=0, seed=1)
    for plan in design.observers:
        first_left = sum(t.left < t.right for t in plan.trials)
        assert abs(first_left - len(plan.trials) / 2) <= 0.5


def test_consistency_group_judges_the_same_triplets_in_its_own_order():
    design = make_design(15, observers=0, consistency_observers=4, consistency_trials=200,
                         practice_trials=5, seed=2)
    sets = [sorted(_canonical(t) for t in o.trials if t.kind == "main") for o in design.observers]
    assert all(s == sets[0] for s in sets) and len(sets[0]) == 200
    orders = [[_canonical(t) for t in o.trials if t.kind == "main"] for o in design.observers]
    assert orders[0] != orders[1]


def test_practice_blocks_repeats_and_catch_trials_are_where_the_design_says():
    design = make_design(10, observers=2, trials_per_observer=250, practice_trials=20, repeats_per_observer=10,
                         catch_per_observer=5, block_size=100, seed=4)
    plan = design.observers[0]
    assert plan.counts() == {"practice": 20, "main": 250, "repeat": 10, "catch": 5}
    assert all(t.kind == "practice" and t.block == -1 for t in plan.trials[:20])
    blocks = Counter(t.block for t in plan.trials[20:])
    assert blocks == {0: 100, 1: 100, 2: 65}
    for t in plan.trials:
        if t.kind == "catch":
            assert t.reference in (t.left, t.right) and t.left != t.right
        else:
            assert len({t.reference, t.left, t.right}) == 3
    main = {_canonical(t): i for i, t in enumerate(plan.trials) if t.kind == "main"}
    for i, t in enumerate(plan.trials):
        if t.kind == "repeat":
            assert _canonical(t) in main


def test_design_round_trips_json_and_is_reproducible_from_its_seed():
    a = make_design(8, observers=2, trials_per_observer=50, seed=9)
    assert ExperimentDesign.from_json(a.to_json()) == a
    assert make_design(8, observers=2, trials_per_observer=50, seed=9) == a
    assert make_design(8, observers=2, trials_per_observer=50, seed=10) != a


@pytest.mark.parametrize("bad", [dict(n_stimuli=2), dict(observers=-1), dict(block_size=0),
                                 dict(observers=0, consistency_observers=0), dict(trials_per_observer=1.5)])
def test_bad_design_arguments_name_the_argument(bad):
    args = dict(n_stimuli=10, observers=2, trials_per_observer=20) | bad
    with pytest.raises(ValueError, match="`"):
        make_design(**args)


def test_judged_triplets_put_the_chosen_candidate_last():
    t = judged_triplets([0, 0], [1, 2], [2, 1], [True, False])
    assert t.tolist() == [[0, 2, 1], [0, 2, 1]]


def test_chance_observers_are_not_significant_and_the_papers_consistency_is():
    rng = np.random.default_rng(5)
    chance = consistency_test(rng.random((8, 2000)) < 0.5)
    assert chance.consistency == pytest.approx(chance.chance_consistency, abs=0.01)
    assert not chance.significant(0.001)
    # observers that agree with a hidden truth at the paper's 75.94 % consistency (Sec. 6.4)
    flip = flip_probability_for_consistency(0.7594, observers=8)
    truth = rng.random(2000) < 0.5
    answers = np.array([truth ^ (rng.random(2000) < flip) for _ in range(8)])
    real = consistency_test(answers)
    assert real.consistency == pytest.approx(0.7594, abs=0.01)
    assert real.significant(0.01) and math.isfinite(real.log10_p_chi2) and real.log10_p_g < -300


def test_chance_consistency_p_values_are_uniform_over_repeats():
    rng = np.random.default_rng(6)
    p = [10 ** consistency_test(rng.random((5, 400)) < 0.5).log10_p_chi2 for _ in range(300)]
    assert stats.kstest(p, "uniform").pvalue > 1e-3


def test_log_chi2_sf_matches_scipy_where_scipy_is_finite_and_continues_past_it():
    for x, dof in ((60.0, 4), (300.0, 9), (1200.0, 3)):
        assert log_chi2_sf(x, dof, force_asymptotic=True) == pytest.approx(stats.chi2.logsf(x, dof), rel=1e-9)
    far = log_chi2_sf(5000.0, 4)
    assert math.isfinite(far) and far < -2400
