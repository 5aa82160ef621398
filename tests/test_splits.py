"""Splits by game: deterministic, order-free, by hash / batch / explicit lists."""

from __future__ import annotations

import pytest

from pipeline.splits import SplitSpec, assign_splits, hash_split, unit_hash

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
    from pipeline.splits import SplitSpec, assign_splits, hash_split, unit_hash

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
