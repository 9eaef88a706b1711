"""Selection's rankings: by P(good) (the model) and the random baseline. (Seed 002's orthogonal and
componentwise planners are search strategies now: tests/test_search.py.)"""

from __future__ import annotations

import numpy as np
import pytest

from stairgrasp.services.selection import RANKERS, SelectionError, random_ranking, ranking_by_score


def test_random_baseline_is_uniform_over_feasible_and_seeded() -> None:
    assert RANKERS == ("model", "random")
    feasible = np.zeros(20, dtype=bool)
    feasible[[2, 5, 11, 17]] = True
    firsts = [int(random_ranking(feasible, seed=s)[0]) for s in range(400)]  # the candidate tried first
    assert set(firsts) == {2, 5, 11, 17}
    counts = np.bincount(firsts, minlength=20)[[2, 5, 11, 17]]
    assert counts.min() > 60  # expected 100 each
    np.testing.assert_array_equal(random_ranking(feasible, seed=9), random_ranking(feasible, seed=9))
    assert sorted(random_ranking(feasible, seed=1).tolist()) == [2, 5, 11, 17]
    assert random_ranking(np.zeros(3, dtype=bool)).size == 0
    with pytest.raises(SelectionError, match="1-D bool mask"):
        random_ranking(np.zeros((2, 2), dtype=bool))


@pytest.mark.parametrize("n", [1, 2, 7, 300])
def test_random_ranking_of_all_candidates_is_the_seeded_permutation(n: int) -> None:
    """The baseline's order over a whole batch is ``default_rng(seed).permutation(n)``: a request's seed gives
    the order it gave before selection served it."""
    for seed in (0, 3, 2**31 - 1):
        order = random_ranking(np.ones(n, dtype=bool), seed)
        np.testing.assert_array_equal(order, np.random.default_rng(seed).permutation(n))
        np.testing.assert_array_equal(np.sort(order), np.arange(n))
    with pytest.raises(SelectionError, match="bool mask"):
        random_ranking(np.ones(n), 0)


def test_ranking_by_score_is_best_first_and_stable() -> None:
    rng = np.random.default_rng(4)
    p_good = rng.choice(np.float32([0.1, 0.5, 0.9]), 50)  # many ties
    order = ranking_by_score(p_good)
    np.testing.assert_array_equal(order, np.argsort(-p_good.astype(np.float64), kind="stable"))
    assert np.all(np.diff(p_good[order]) <= 0)
    for value in (0.1, 0.5, 0.9):  # ties keep the candidates' order
        tied = order[p_good[order] == np.float32(value)]
        assert np.all(np.diff(tied) > 0)
    assert ranking_by_score(np.zeros(0)).shape == (0,)
    with pytest.raises(SelectionError, match="1-D"):
        ranking_by_score(np.zeros((2, 2)))
