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
    for bad in (["webcam:x"], ["video"], ["radio"], ["twin", "x"]):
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
