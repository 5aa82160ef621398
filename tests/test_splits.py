"""Splits by game: deterministic, order-free, by hash / batch / explicit lists."""

from __future__ import annotations

import pytest

from pipeline.snapshot.splits import SplitSpec, assign_splits, hash_split, unit_hash

IDS = [f"g{i:016x}" for i in range(6000)]


def test_hash_split_is_a_pure_function_of_the_game():
    a = {g: hash_split(g) for g in IDS}
    b = {g: hash_split(g) for g in reversed(IDS)}
    assert a == b
    # adding other games does not move a game
    both = assign_splits([(g, "b1") for g in IDS[:100] + ["gnew"]])
    assert all(both[g] == a[g] for g in IDS[:100])


def test_hash_split_fractions():
    n = len(IDS)
    for fr in [(0.8, 0.1, 0.1), (0.6, 0.2, 0.2), (1.0, 0.0, 0.0)]:
        s = assign_splits([(g, "b") for g in IDS], SplitSpec(fractions=fr))
        share = [sum(v == k for v in s.values()) / n for k in ("train", "validation", "test")]
        assert all(abs(x - f) < 0.02 for x, f in zip(share, fr)), (fr, share)


def test_salt_changes_the_assignment():
    a = assign_splits([(g, "b") for g in IDS[:500]], SplitSpec(salt="a"))
    b = assign_splits([(g, "b") for g in IDS[:500]], SplitSpec(salt="b"))
    assert a != b
    assert 0 <= unit_hash("x") < 1


def test_batch_holdout():
    spec = SplitSpec(method="batch", validation_batches=("b2",), test_batches=("b3",))
    games = [("g1", "b1"), ("g2", "b2"), ("g3", "b3"), ("g4", "b1")]
    assert assign_splits(games, spec) == {"g1": "train", "g2": "validation", "g3": "test", "g4": "train"}


def test_explicit_lists():
    spec = SplitSpec(method="games", validation_games=["g2"], test_games=["g3"])
    assert assign_splits([("g1", "b"), ("g2", "b"), ("g3", "b")], spec) == \
        {"g1": "train", "g2": "validation", "g3": "test"}


def test_bad_specs_are_refused_before_any_work():
    with pytest.raises(ValueError, match="summing to 1"):
        SplitSpec(fractions=(0.5, 0.1, 0.1))
    with pytest.raises(ValueError, match="method"):
        SplitSpec(method="rows")
    with pytest.raises(ValueError, match="both"):
        SplitSpec(method="games", validation_games=("g1",), test_games=("g1",))


def test_a_game_in_two_batches_with_different_splits_is_an_error():
    spec = SplitSpec(method="batch", test_batches=("b2",))
    with pytest.raises(ValueError, match="one split"):
        assign_splits([("g1", "b1"), ("g1", "b2")], spec)


def test_spec_round_trips_through_json_dict():
    spec = SplitSpec(method="batch", test_batches=("b9",), fractions=(0.7, 0.2, 0.1))
    assert SplitSpec.from_dict(spec.to_dict()) == spec


def test_small_hash_split_fills_empty_splits():
    """16 games the 80/10/10 hash puts all in train still get a validation and a test game."""
    from pipeline.snapshot.splits import SplitSpec, assign_splits, hash_split, unit_hash

    games = [f"g{i:04d}" for i in range(400)]
    # 16 games whose hashes all fall in the train interval
    train_only = [g for g in games if hash_split(g) == "train"][:16]
    out = assign_splits([(g, "b") for g in train_only], SplitSpec())
    assert sorted(out.values()).count("validation") == 1 and sorted(out.values()).count("test") == 1
    # the moved games are those whose hashes lie nearest the validation and test intervals
    top2 = sorted(train_only, key=unit_hash)[-2:]
    assert {g for g, s in out.items() if s != "train"} == set(top2)
    # enough games: the plain hash decides every game
    many = assign_splits([(g, "b") for g in games], SplitSpec())
    assert all(many[g] == hash_split(g) for g in games)


def test_floors_top_up_the_hash_split_from_the_games_ranked_by_hash():
    from pipeline.snapshot.splits import split_counts

    games = [(f"g{i:04d}", "b") for i in range(16)]
    spec = SplitSpec(min_games=(3, 2, 5))
    out = assign_splits(games, spec)
    assert split_counts(out) == {"train": 9, "validation": 2, "test": 5}
    ranked = sorted((g for g, _ in games), key=unit_hash, reverse=True)
    assert [out[g] for g in ranked] == ["test"] * 5 + ["validation"] * 2 + ["train"] * 9
    assert assign_splits(list(reversed(games)), spec) == out  # a function of the games, not their order
    # many games: the floors are met by the hash alone, which decides every game
    many = [(f"g{i:04d}", "b") for i in range(400)]
    assert assign_splits(many, spec) == {g: hash_split(g) for g, _ in many}


def test_added_games_never_move_a_game_into_test_or_validation():
    """As games arrive, a game only moves down test -> validation -> train: a champion trained on
    one snapshot never meets its own training games in a later snapshot's test split."""
    rank = {"train": 0, "validation": 1, "test": 2}
    spec = SplitSpec(min_games=(3, 2, 5))
    prev, moved = None, 0
    for n in range(10, 200, 3):
        out = assign_splits([(f"g{i:04d}", "b") for i in range(n)], spec)
        if prev is not None:
            assert all(rank[out[g]] <= rank[s] for g, s in prev.items()), n
            moved += sum(out[g] != s for g, s in prev.items())
        prev = out
    assert moved > 0  # the top-up did move games down while the hash alone was short


def test_too_few_games_for_the_floors_are_refused_in_one_line():
    from pipeline.errors import UsageError

    spec = SplitSpec(min_games=(3, 2, 5))
    with pytest.raises(UsageError, match=r"holds 9 games, fewer than the 10 the split needs") as exc:
        assign_splits([(f"g{i}", "b") for i in range(9)], spec, where="wh")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("wh holds")
    held = SplitSpec(method="games", test_games=("g1", "g2"), validation_games=("g3", "g4"), min_games=(3, 2, 5))
    with pytest.raises(UsageError, match=r"gives 6 train, 2 validation, 2 test games, below its minimum .*short: test"):
        assign_splits([(f"g{i}", "b") for i in range(10)], held)
    with pytest.raises(UsageError, match="three non-negative whole numbers"):
        SplitSpec(min_games=(1, -1, 5))


def test_floors_are_stored_with_the_spec_and_old_specs_still_load():
    spec = SplitSpec(min_games=(3, 2, 5))
    assert spec.to_dict()["min_games"] == [3, 2, 5] and SplitSpec.from_dict(spec.to_dict()) == spec
    # a manifest written before floors existed (no "min_games"): loads, with no floors
    old = {"method": "hash", "fractions": [0.8, 0.1, 0.1], "salt": "ss2d", "validation_batches": [],
           "test_batches": [], "validation_games": [], "test_games": []}
    assert SplitSpec.from_dict(old) == SplitSpec() and SplitSpec().to_dict() == old  # same content ids as before
    assert SplitSpec(min_games=(0, 4, 1)).with_floors((3, 2, 5)).min_games == (3, 4, 5)
