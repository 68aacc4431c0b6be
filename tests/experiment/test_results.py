"""The typed result of a run and the keys of metrics.json (mirror_imitation.experiment.results)."""

from __future__ import annotations

import numpy as np
import pytest

from mirror_imitation import __version__
from mirror_imitation.core.joints import nmae_per_posture
from mirror_imitation.core.memory import AssociativeMemory
from mirror_imitation.experiment import testsets
from mirror_imitation.experiment.phase1 import Phase1Record
from mirror_imitation.experiment.phase2 import Imitation
from mirror_imitation.experiment.results import (
    SCHEMA_VERSION,
    focus_stats,
    keep_stats,
    make_result,
    score_test_sets,
)
from mirror_imitation.posture.codec import PostureCodec


def _sets(codec: PostureCodec, n: int = 4) -> testsets.TestSets:
    rng = np.random.default_rng(3)
    heldout = codec.decode(rng.uniform(-1, 1, (n, codec.latent_dim)))
    showcase = codec.decode(rng.uniform(-1, 1, (2, codec.latent_dim)))
    return testsets.TestSets(
        {
            "heldout": testsets.TestSet("held-out", heldout, heldout, raw=heldout + 1.0),
            "showcase": testsets.TestSet("showcase", showcase, showcase),
        },
        main="heldout",
    )


def _memory(codec: PostureCodec) -> AssociativeMemory:
    memory = AssociativeMemory(3, codec.latent_dim, rule="cosine", d=0.05, eps=0.0, capacity=10, encoder="pixels:test")
    rng = np.random.default_rng(0)
    for _ in range(5):
        memory.add(rng.normal(size=3), rng.uniform(-1, 1, codec.latent_dim))
    return memory


def _record(n: int = 6, focus_keep: np.ndarray | None = None) -> Phase1Record:
    kept = np.array([True, False] * (n // 2))
    return Phase1Record(np.zeros((n, 10)), np.zeros((n, 2)), kept, cap_hit=True, seconds=1.234, focus_keep=focus_keep)


def test_keep_stats_counts_empty_and_full_frames_and_the_mean_share() -> None:
    assert keep_stats(np.array([0.0, 1.0, 1.0, 0.5])) == {"frames": 4, "empty": 1, "full": 2, "mean_keep": 0.625}
    assert np.isnan(keep_stats(np.array([]))["mean_keep"])


def test_focus_stats_is_none_without_a_focus_and_carries_the_alignment_with_one() -> None:
    plain = {"heldout": Imitation(np.zeros((2, 2)), np.zeros((2, 10)))}
    assert focus_stats(_record(), plain) is None
    align = {"dy": -8.0, "dx": 2.0, "peak": 0.7, "unaligned": 0.0}
    focused = {
        "heldout": Imitation(np.zeros((2, 2)), np.zeros((2, 10)), keep=np.array([0.5, 1.0]), alignment=align),
        "showcase": Imitation(np.zeros((1, 2)), np.zeros((1, 10)), keep=np.array([0.0])),
    }
    out = focus_stats(_record(4, focus_keep=np.array([0.2, 0.2, 0.2, 0.2])), focused)
    assert out is not None
    assert out["phase1"] == {"frames": 4, "empty": 0, "full": 0, "mean_keep": 0.2}
    assert out["phase2"]["frames"] == 3 and out["phase2"]["empty"] == 1 and out["phase2"]["full"] == 1
    assert out["phase2"]["align"] == align


def test_a_perfect_imitation_scores_zero_and_the_baseline_and_raw_errors_are_those_of_their_targets(
    codec: PostureCodec,
) -> None:
    sets, memory = _sets(codec), _memory(codec)
    perfect = {key: Imitation(np.zeros((len(ts.target), 2)), ts.target.copy()) for key, ts in sets.items()}
    scored = score_test_sets(sets, perfect, memory, codec)
    held = scored["heldout"]
    assert held.nmae_percent == 0.0 and held.nmae_moving_percent == 0.0 and held.errors_percent == (0.0,) * 4
    assert held.nmae_raw_percent == pytest.approx(
        float(nmae_per_posture(sets["heldout"].target, sets["heldout"].raw).mean())
    )
    assert held.nmae_raw_percent > 0
    assert scored["showcase"].nmae_raw_percent is None
    assert held.mean_baseline_percent > 0  # always answering the mean stored value is not perfect


def test_metrics_name_the_main_set_plainly_and_every_other_set_by_its_key(codec: PostureCodec) -> None:
    sets, memory = _sets(codec), _memory(codec)
    rng = np.random.default_rng(1)
    imitations = {
        key: Imitation(np.zeros((len(ts.target), 2)), ts.target + rng.normal(0, 5, ts.target.shape))
        for key, ts in sets.items()
    }
    result = make_result(sets, imitations, memory, codec, _record(), 2.345, "abc123", calibrated_scale=0.1)
    metrics = result.metrics()
    assert result.headline is result.sets["heldout"] and result.n_postures == 4
    assert metrics["nmae_percent"] == result.sets["heldout"].nmae_percent > 0
    assert metrics["nmae_showcase_percent"] == result.sets["showcase"].nmae_percent
    assert "nmae_raw_percent" in metrics and "nmae_showcase_raw_percent" not in metrics
    assert len(metrics["errors_heldout_percent"]) == 4 and len(metrics["errors_showcase_percent"]) == 2
    assert (metrics["pairs"], metrics["frames"], metrics["frame_cap_hit"]) == (5, 6, True)
    assert (metrics["seconds_phase1"], metrics["seconds_phase2"]) == (1.23, 2.35)
    assert (metrics["encoder"], metrics["key_dim"]) == ("pixels:test", 3)
    assert (metrics["config_hash"], metrics["package_version"]) == ("abc123", __version__)
    assert metrics["schema_version"] == SCHEMA_VERSION
    assert metrics["d_calibrated"] == 0.1 and "focus" not in metrics
    uncalibrated = make_result(sets, imitations, memory, codec, _record(), 2.345, "abc123").metrics()
    assert "d_calibrated" not in uncalibrated
    assert {k: v for k, v in uncalibrated.items()} == {k: v for k, v in metrics.items() if k != "d_calibrated"}
    assert "postures_clamped" not in metrics, "held-out postures are never clamped"


def test_the_clamped_angles_of_a_postures_file_are_counted_in_the_metrics(codec: PostureCodec) -> None:
    shown = codec.decode(np.zeros((2, codec.latent_dim)))
    clamped = {"postures": 1, "angles": 2}
    sets = testsets.TestSets({"postures": testsets.TestSet("postures", shown, shown, clamped=clamped)}, "postures")
    imitations = {"postures": Imitation(np.zeros((2, 2)), shown.copy())}
    metrics = make_result(sets, imitations, _memory(codec), codec, _record(), 1.0, "abc123").metrics()
    assert metrics["postures_clamped"] == clamped
