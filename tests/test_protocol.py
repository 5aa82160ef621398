"""The interval of the multi-seed protocol (bench/protocol.py, used by bench/train_recipe.py)."""

import numpy as np

from bench.protocol import seeds_games_gain, simulate_seeds

CONFIDENCE = 0.95


def test_equal_arms_give_an_interval_around_zero():
    rng = np.random.default_rng(1)
    counts, a, b = simulate_seeds(rng, 3, 10, 0.0)
    g = seeds_games_gain(a, b, counts, confidence=CONFIDENCE)
    assert g.lo < 0 < g.hi and abs(g.value) < 0.1
    assert (g.games, g.seeds, g.covers) == (10, 3, "seeds and games")
    assert len(g.per_seed) == 3 and g.games_only.games == 10


def test_a_clearly_better_arm_gives_a_positive_interval():
    rng = np.random.default_rng(2)
    counts, a, b = simulate_seeds(rng, 3, 10, 0.30)
    g = seeds_games_gain(a, b, counts, confidence=CONFIDENCE)
    assert 0.2 < g.lo <= g.value <= g.hi < 0.4
    # and the sign follows the arms: b over a is a loss
    r = seeds_games_gain(b, a, counts, confidence=CONFIDENCE)
    assert r.hi < 0


def test_the_seed_term_widens_the_interval_where_the_games_alone_miss_it():
    """Training noise shared by every game (a seed shifts its model's errors everywhere) does not
    show in the spread over games: the games-only interval misses the truth far more often than
    5 %, the seeds-and-games one keeps its coverage."""
    rng = np.random.default_rng(3)
    hit, hit_games = 0, 0
    n = 600
    for _ in range(n):
        counts, a, b = simulate_seeds(rng, 3, 10, 0.0, seed_sd=0.05, wobble=0.05)
        g = seeds_games_gain(a, b, counts, confidence=CONFIDENCE)
        hit += g.lo <= 0 <= g.hi
        hit_games += g.games_only.lo <= 0 <= g.games_only.hi
    assert hit / n >= 0.91  # nominal 0.95 (0.94 over 2000 replicates)
    assert hit_games / n < 0.85


def test_one_seed_is_the_games_only_interval_and_says_so():
    rng = np.random.default_rng(4)
    counts, a, b = simulate_seeds(rng, 1, 8, 0.1)
    g = seeds_games_gain(a, b, counts, confidence=CONFIDENCE)
    assert g.covers == "games only (one seed)"
    assert np.isclose(g.lo, g.games_only.lo) and np.isclose(g.hi, g.games_only.hi)


def test_games_without_slots_are_left_out_and_one_game_gives_none():
    a = np.array([[1.0, 2.0, 0.0], [1.1, 2.1, 0.0]])
    b = np.array([[1.2, 2.4, 0.0], [1.3, 2.2, 0.0]])
    g = seeds_games_gain(a, b, np.array([5, 6, 0]), confidence=CONFIDENCE)
    assert g.games == 2
    assert seeds_games_gain(a[:, :1], b[:, :1], confidence=CONFIDENCE) is None


def test_learning_curve_sizes_are_nested_with_the_same_held_out_games():
    from bench.learning_curve import game_order, plan_sizes

    pool = [f"g{i:02d}" for i in range(12)]
    order = game_order(pool[::-1], 0)
    assert sorted(order) == pool and order == game_order(pool, 0) and order != game_order(pool, 1)
    plan = plan_sizes(order, ["v1"], [], [2, 4, 8], test_from_train=3)
    assert plan["test"] == order[:3] and plan["validation"] == ["v1"]
    assert plan["sizes"][2] == plan["sizes"][4][:2] == plan["sizes"][8][:2]
    assert plan["sizes"][4] == plan["sizes"][8][:4]
    assert not set(plan["sizes"][8]) & set(plan["test"])
