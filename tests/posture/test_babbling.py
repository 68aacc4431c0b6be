"""The babbling dataset: modes, ranges, determinism, save/load."""

import numpy as np
import pytest

from mirror_imitation.core.joints import ARM_REST_DEG, PAPER_RANGES_DEG
from mirror_imitation.core.kinematics import ArmKinematics
from mirror_imitation.posture.babbling import BabblingConfig, BabblingDataset, build_dataset, load_or_build

SMALL = BabblingConfig(n=200, n_test=40, seed=5, batch=500)


@pytest.fixture(scope="module")
def small() -> BabblingDataset:
    return build_dataset(SMALL)


def test_sizes_modes_and_ranges(small: BabblingDataset) -> None:
    assert small.train.shape == (160, 10) and small.test.shape == (40, 10)
    modes = np.concatenate([small.train_modes, small.test_modes])
    np.testing.assert_array_equal(np.bincount(modes), [50, 50, 50, 50])
    both = np.vstack([small.train, small.test])
    assert np.all(both >= PAPER_RANGES_DEG[:, 0]) and np.all(both <= PAPER_RANGES_DEG[:, 1])
    assert np.all(both[:, [4, 9]] == 0.0)
    rest = np.array(ARM_REST_DEG)
    train = small.train
    left = train[small.train_modes == 0]
    np.testing.assert_array_equal(left[:, :5], np.broadcast_to(rest, (len(left), 5)))
    right = train[small.train_modes == 1]
    np.testing.assert_array_equal(right[:, 5:], np.broadcast_to(rest, (len(right), 5)))
    sym = train[small.train_modes == 2]
    np.testing.assert_array_equal(sym[:, :5], sym[:, 5:])
    assert 0.1 < small.stats["reach_rate"] < 0.5


def test_wrists_are_inside_the_target_box(small: BabblingDataset) -> None:
    right = small.train[small.train_modes == 1][:, :5]
    wrist_mm = ArmKinematics("r").forward(right) * 1000
    tol = SMALL.tolerance_mm + 1e-6
    assert np.all(wrist_mm >= np.array(SMALL.box_min_mm) - tol) and np.all(wrist_mm <= np.array(SMALL.box_max_mm) + tol)


def test_same_seed_same_dataset_and_round_trip(small: BabblingDataset, tmp_path) -> None:
    again = build_dataset(SMALL)
    np.testing.assert_array_equal(again.train, small.train)
    path = tmp_path / "d.npz"
    small.save(path)
    loaded = BabblingDataset.load(path)
    np.testing.assert_array_equal(loaded.train, small.train)
    np.testing.assert_array_equal(loaded.test_modes, small.test_modes)
    assert loaded.config == small.config
    assert load_or_build(SMALL, cache=tmp_path).train.shape == small.train.shape
    assert load_or_build(SMALL, cache=tmp_path).train.tobytes() == small.train.tobytes()


def test_bad_config_and_missing_file(tmp_path) -> None:
    with pytest.raises(ValueError, match="multiple of 4"):
        BabblingConfig(n=10)
    with pytest.raises(ValueError, match="n_test"):
        BabblingConfig(n=8, n_test=8)
    with pytest.raises(FileNotFoundError, match="mirror-imitation dataset --out"):
        BabblingDataset.load(tmp_path / "none.npz")


def test_a_damaged_cache_file_is_named_and_rebuilt(small: BabblingDataset, tmp_path, caplog) -> None:
    load_or_build(SMALL, cache=tmp_path)
    (path,) = tmp_path.glob("babbling-*.npz")
    path.write_bytes(path.read_bytes()[:300])  # a crash or a full disk cut it short
    with pytest.raises(ValueError, match=rf"{path.name} is not a babbling dataset"):
        BabblingDataset.load(path)
    with caplog.at_level("WARNING", logger="mirror_imitation"):
        again = load_or_build(SMALL, cache=tmp_path)
    assert again.train.tobytes() == small.train.tobytes()
    assert "damaged" in caplog.text and path.name in caplog.text
    assert BabblingDataset.load(path).train.tobytes() == small.train.tobytes()


def test_a_folder_at_the_datasets_cache_path_is_refused_before_the_build(tmp_path, monkeypatch) -> None:
    from mirror_imitation.posture import babbling

    (tmp_path / f"babbling-{SMALL.key()}.npz").mkdir()
    monkeypatch.setattr(babbling, "build_dataset", lambda *a, **k: pytest.fail("the dataset was built first"))
    with pytest.raises(ValueError, match=rf"a folder at .*babbling-{SMALL.key()}\.npz, where the babbling dataset"):
        load_or_build(SMALL, cache=tmp_path)
