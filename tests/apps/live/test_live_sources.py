"""Phase 2 from a video (a clip made from the twin's renders stands in for a person) and bad sources."""

import numpy as np
import pytest

from mirror_imitation.apps.live.app import run_live
from mirror_imitation.apps.live.session import LiveConfig
from mirror_imitation.apps.live.sources import FrameSource, SourceSpec, parse_source, square, write_clip
from mirror_imitation.cli import main
from mirror_imitation.core.joints import nmae_per_posture
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.pipeline import build

pytest.importorskip("cv2", reason="the live extra (OpenCV) is missing: pip install -e '.[live]'")

SMALL = ["--clock", "sim", "--encoder", "pixels:16", "--t", "5", "--n-test", "2", "--no-showcase", "-q"]


def test_source_words_are_parsed() -> None:
    assert parse_source(None) == SourceSpec()
    assert parse_source(["webcam"]) == SourceSpec("webcam", 0)
    assert parse_source(["webcam:2"]) == SourceSpec("webcam", 2)
    assert parse_source(["video", "a.mp4"]) == SourceSpec("video", "a.mp4")
    too_big = ["webcam:99999999999999999999"]
    for bad in (["webcam:x"], too_big, ["webcam:256"], ["webcam:²"], ["video"], ["radio"], ["twin", "x"]):
        with pytest.raises(ValueError, match="--source"):
            parse_source(bad)


def test_frames_are_cropped_to_the_centre_square_and_resized() -> None:
    image = np.zeros((240, 320, 3), np.uint8)
    image[:, 40:280] = 200
    out = square(image, 224)
    assert out.shape == (224, 224, 3) and out.min() == 200


@pytest.mark.parametrize(
    "source, message",
    [
        (["video", "missing.avi"], "video file not found"),
        (["webcam:7"], "no webcam answers at index 7"),
        (["webcam:99999999999999999999"], "a camera index N from 0 to 255"),
    ],
)
def test_an_unusable_source_is_one_error_line_and_no_folder(tmp_path, capsys, source, message) -> None:
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), "--source", *source]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and message in err[0]
    assert not out.exists()


def test_a_file_that_is_not_a_video_is_refused(tmp_path, capsys) -> None:
    fake = tmp_path / "notes.avi"
    fake.write_text("not a video")
    out = tmp_path / "out"
    assert main(["live", *SMALL, "--out", str(out), "--source", "video", str(fake)]) == 2
    assert "is not a video file OpenCV can read" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.e2e
def test_the_imitator_imitates_every_frame_of_a_video_of_the_twin(tmp_path) -> None:
    config = ExperimentConfig.from_preset("paper", encoder="pixels:16", t=5, n_test=2, dataset_n=240)
    pipe = build(config)
    heldout = pipe.test_sets["heldout"]
    twin = pipe.twin()
    clip = tmp_path / "twin.avi"
    try:
        n = write_clip(clip, twin, heldout.shown, fps=10.0, hold=3)
    finally:
        twin.close()
    source = FrameSource(SourceSpec("video", str(clip)))
    assert source.fps == 10.0 and source.shape == (224, 224, 3)
    source.close()
    live = LiveConfig(clock="sim", joint_speed=90.0)
    report = run_live(config, live, tmp_path / "run", source=SourceSpec("video", str(clip)), announce=lambda t: None)
    assert report.metrics["live"]["status"] == "done" and report.metrics["live"]["source_frames"] == n == 6
    with np.load(tmp_path / "run" / "source.npz") as z:
        index, postures = z["frame_index"], z["postures"]
    assert index.tolist() == list(range(n))
    assert np.isfinite(postures).all() and postures.shape == (n, 10)
    error = nmae_per_posture(postures, np.repeat(heldout.target, 3, axis=0))
    assert np.isfinite(error).all() and 0 <= error.mean() < 50


def _moves(postures: np.ndarray, hold: int, between: int) -> np.ndarray:
    """Each posture held ``hold`` frames, with ``between`` frames of straight movement from one to the next."""
    frames = []
    for i, posture in enumerate(postures):
        if i:
            for s in np.linspace(0, 1, between + 2)[1:-1]:
                frames.append(postures[i - 1] + s * (posture - postures[i - 1]))
        frames.extend([posture] * hold)
    return np.stack(frames)


@pytest.mark.e2e
@pytest.mark.parametrize("preset", ["paper", "imitate"])
def test_the_imitation_game_with_a_video_person(tmp_path, preset) -> None:
    from mirror_imitation.core.joints import REST_POSTURE, as_postures, mirror_posture

    config = ExperimentConfig.from_preset(
        preset, encoder="pixels:16", t=3, eps=0.0, n_test=2, dataset_n=240, focus="none"
    )
    pipe = build(config)
    # The robot shows the goals of its babbling policy (G(z) for paper, cover goals of the repertoire for imitate).
    chooser = pipe.goal_chooser(np.random.default_rng(config.phase1.seed), first=False)
    shown_by_robot = as_postures(chooser.postures(REST_POSTURE, 3))
    heldout = pipe.test_sets["heldout"]
    # The person faces the robot: it shows the mirror image of each robot posture, then two test postures.
    person = np.concatenate([mirror_posture(shown_by_robot), heldout.shown])
    twin = pipe.twin()
    clip = tmp_path / "person.avi"
    try:
        n = write_clip(clip, twin, _moves(person, hold=4, between=3), fps=10.0)
        held_keys = []
        for posture in person[:3]:
            twin.set_posture(posture)
            held_keys.append(pipe.encoder.encode(twin.render()[None])[0])
    finally:
        twin.close()
    live = LiveConfig(clock="sim", game=True, still_threshold=0.05, still_frames=3)
    report = run_live(config, live, tmp_path / "game", source=SourceSpec("video", str(clip)), announce=lambda t: None)
    assert report.metrics["live"]["status"] == "done" and report.metrics["live"]["source_frames"] == n
    memory = report.outcome.memory
    assert len(memory) == 3
    np.testing.assert_allclose(memory.values, pipe.codec.encode(shown_by_robot), atol=1e-9)
    np.testing.assert_array_equal(memory.keys, np.stack(held_keys))  # each key is of a still frame
    with np.load(tmp_path / "game" / "source.npz") as z:
        index, postures = z["frame_index"], z["postures"]
    assert np.isfinite(postures).all()
    # Frames 3 * (4 + 3) onwards are the test postures: 4 held frames, 3 moving, 4 held.
    first_test = 3 * 7
    for j, frames in enumerate((range(first_test, first_test + 4), range(first_test + 7, first_test + 11))):
        answered = postures[np.isin(index, list(frames))]
        assert len(answered) == 4
        assert nmae_per_posture(answered, np.repeat(heldout.target[j : j + 1], 4, axis=0)).mean() < 50


def test_the_game_needs_a_person(tmp_path, capsys) -> None:
    assert main(["live", *SMALL, "--out", str(tmp_path / "out"), "--game"]) == 2
    assert "--game needs a person to watch" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
