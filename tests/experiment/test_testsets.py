"""The postures of phase 2: held-out indices, the user's postures file, the main set."""

import json

import numpy as np
import pytest

from mirror_imitation.core.joints import mirror_posture
from mirror_imitation.experiment.testsets import build_test_sets, heldout_indices, load_postures_file
from mirror_imitation.posture.codec import PostureCodec


@pytest.mark.parametrize("n_split", [7, 240, 10_000])
def test_test_and_validation_never_overlap_for_any_n(n_split: int) -> None:
    largest = heldout_indices(n_split, n_split // 2, test_seed=3)
    for n in range(1, n_split // 2 + 1, max(1, n_split // 200)):
        sets = heldout_indices(n_split, n, test_seed=3)
        assert not set(sets["test"]) & set(sets["validation"]), f"n={n}"
        assert len(sets["test"]) == len(sets["validation"]) == n
        assert set(sets["validation"]) <= set(largest["validation"]), "validation is one fixed half for every n"
        assert set(sets["test"]) <= set(largest["test"]), "test is one fixed half for every n"


def test_the_test_set_is_the_one_drawn_before_the_fixed_partition() -> None:
    order = np.random.default_rng(0).permutation(10_000)
    for n in (3, 30, 100):
        np.testing.assert_array_equal(heldout_indices(10_000, n, 0)["test"], np.sort(order[:n]))


def test_heldout_and_validation_sets_are_disjoint() -> None:
    sets = heldout_indices(10_000, 100, test_seed=0)
    assert len(set(sets["test"]) | set(sets["validation"])) == 200
    np.testing.assert_array_equal(heldout_indices(10_000, 100, 0)["test"], sets["test"])
    with pytest.raises(ValueError, match="needs 200 postures.*--n-test 75"):
        heldout_indices(150, 100, 0)


def test_postures_file_errors_name_the_file_and_the_posture(tmp_path) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[0.0] * 10, [0.0] * 9]))
    with pytest.raises(ValueError, match="posture 1 has 9 angles; every posture needs 10"):
        load_postures_file(path)
    path.write_text("not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_postures_file(path)
    path.write_text(json.dumps([[0.0] * 9 + [None]]))
    with pytest.raises(ValueError, match="posture 0, angle 9 is null"):
        load_postures_file(path)
    path.write_bytes(bytes(range(256)))
    with pytest.raises(ValueError, match=r"p\.json is not UTF-8 text"):
        load_postures_file(path)
    with pytest.raises(ValueError, match="is a folder"):
        load_postures_file(tmp_path)
    with pytest.raises(FileNotFoundError, match="postures file not found"):
        load_postures_file(tmp_path / "none.json")
    path.write_text(json.dumps([[0.0] * 10]))
    assert load_postures_file(path).shape == (1, 10)


def test_the_main_set_is_named_once(tmp_path) -> None:
    codec = PostureCodec.default()
    split = codec.decode(np.random.default_rng(0).uniform(-1, 1, (20, 2)))
    sets = build_test_sets(codec, mirror=True, split_postures=split, n_test=4)
    assert sets.main == "heldout" and list(sets) == ["showcase", "heldout"] and sets.n_shown == 12
    np.testing.assert_array_equal(sets["heldout"].shown, mirror_posture(sets["heldout"].target))
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[-60, 90, 0, 50, 0, -30, 30, 0, 45, 0]]))
    mine = build_test_sets(codec, mirror=False, postures_file=str(path))
    assert mine.main == "postures" and mine["postures"].raw is None
    np.testing.assert_array_equal(mine["postures"].shown, mine["postures"].target)


@pytest.mark.parametrize(
    "text, says",
    [
        ("[[1" + "0" * 400 + ", 0, 0, 0, 0, 0, 0, 0, 0, 0]]", "angle 0 is a number of 401 characters; every angle"),
        ("[[1" + "0" * 5000 + ", 0, 0, 0, 0, 0, 0, 0, 0, 0]]", "holds an integer of 5001 digits"),
        ("[" * 100_000, r"not valid JSON \(nested too deeply"),
        (json.dumps([[0] * 10] * 5001), "holds 5001 postures; a postures file may hold at most 5000"),
    ],
)
def test_a_postures_file_beyond_what_can_be_read_is_one_clear_error(text: str, says: str, tmp_path) -> None:
    path = tmp_path / "p.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=says):
        load_postures_file(path)


def test_a_huge_postures_file_is_refused_by_its_size_before_it_is_read(tmp_path, monkeypatch) -> None:
    path = tmp_path / "p.json"
    with path.open("wb") as f:
        f.truncate(2 * 10**9)  # sparse: 2 GB on paper, nothing on disk
    monkeypatch.setattr(type(path), "read_text", lambda *a, **k: pytest.fail("the file was read"))
    with pytest.raises(ValueError, match=r"is 2,000.0 MB, larger than such a file may be \(10 MB\)"):
        load_postures_file(path)


def test_out_of_range_angles_are_clamped_with_one_warning_and_counted(tmp_path, caplog) -> None:
    path = tmp_path / "p.json"
    path.write_text(json.dumps([[0, 5, 0, 20, 0, 0, 0, 0, 20, 0], [1000, 5, 0, 20, 0, 0, 0, 0, 1e300, 0]]))
    with caplog.at_level("WARNING", logger="mirror_imitation"):
        sets = build_test_sets(PostureCodec.default(), mirror=False, postures_file=str(path))
    assert sets["postures"].clamped == {"postures": 1, "angles": 2}
    assert caplog.text.count("outside the joints' ranges") == 1 and "1 of 2 postures" in caplog.text
    assert np.abs(sets["postures"].shown).max() < 1000
    path.write_text(json.dumps([[0, 5, 0, 20, 0, 0, 0, 0, 20, 0]]))
    caplog.clear()
    with caplog.at_level("WARNING", logger="mirror_imitation"):
        assert build_test_sets(PostureCodec.default(), mirror=False, postures_file=str(path))["postures"].clamped == {
            "postures": 0,
            "angles": 0,
        }
    assert "outside" not in caplog.text
