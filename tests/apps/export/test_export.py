"""End to end: a small real run exported as LeRobot v3.0 datasets, read back by real readers."""

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from mirror_imitation.apps.export import export_lerobot
from mirror_imitation.apps.export.rerender import learner_body, mirror_frames, opened, twin_body
from mirror_imitation.apps.export.runread import read_run
from mirror_imitation.apps.export.video import decoded_frames
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.core.joints import JOINT_NAMES
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.parts import build_encoder

pytestmark = pytest.mark.e2e

SMALL = dict(encoder="pixels:16", t=5, n_test=3, dataset_n=240, max_frames=60, step_deg=6.0)
DOCTOR = Path(sys.executable).with_name("lerobot-doctor")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    config = ExperimentConfig.from_preset("paper", **SMALL)
    run_experiment(config, root / "run", progress=False)
    report = export_lerobot(root / "run", root / "lerobot")
    return root / "run", root / "lerobot", report


def _table(path: Path) -> dict:
    return pq.read_table(path).to_pydict()


def test_the_export_writes_two_datasets_and_says_what_it_checked(exported) -> None:
    run, out, report = exported
    assert sorted(p.name for p in out.iterdir()) == ["export.json", "mirror", "twin"]
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".lerobot.tmp")]  # renamed, nothing left
    metrics = json.loads((run / "metrics.json").read_text())
    assert report.datasets == {
        "mirror": {"episodes": 1, "frames": metrics["frames"]},
        "twin": {"episodes": 2, "frames": 11},
    }
    assert report.checked == [
        "phase-1 frame 0 encodes to its stored key",
        "the twin's first showcase image gives the recorded answer",
    ]
    manifest = json.loads((out / "export.json").read_text())
    assert manifest["config_hash"] == metrics["config_hash"] and manifest["codebase_version"] == "v3.0"


def test_info_json_follows_the_v3_layout_with_named_joints(exported) -> None:
    _, out, _ = exported
    info = json.loads((out / "mirror" / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10 and info["robot_type"] == "icub"
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    assert features["observation.state"]["names"] == list(JOINT_NAMES) == features["action"]["names"]
    assert features["observation.images.mirror"]["dtype"] == "video"
    assert features["observation.images.mirror"]["shape"] == [224, 224, 3]
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index", "kept", "posture_value"):
        assert name in features, name
    twin = json.loads((out / "twin" / "meta" / "info.json").read_text())["features"]
    assert twin["error.hand_mm"]["names"] == ["right", "left"] and "observation.images.twin" in twin


def test_rows_hold_the_run_in_degrees(exported) -> None:
    run, out, _ = exported
    record = read_run(run)
    rows = _table(out / "mirror" / "data" / "chunk-000" / "file-000.parquet")
    assert np.allclose(rows["observation.state"], record.postures, atol=1e-4)
    assert np.allclose(rows["action"], record.goals, atol=1e-4)
    assert rows["kept"] == record.kept.tolist() and sum(rows["kept"]) == 5
    twin = _table(out / "twin" / "data" / "chunk-000" / "file-000.parquet")
    held = record.sets[1]
    assert np.allclose(twin["action"][8:], held.taken, atol=1e-4)
    assert np.allclose(twin["observation.twin_state"][8:], held.shown, atol=1e-4)
    metrics = json.loads((run / "metrics.json").read_text())
    assert np.mean(twin["error.nmae_percent"][8:]) == pytest.approx(metrics["nmae_percent"], abs=1e-4)
    assert np.mean(twin["error.mae_deg"][8:]) == pytest.approx(metrics["mae_deg"], abs=1e-4)
    assert np.mean(np.array(twin["error.hand_mm"][8:])[:, 0]) == pytest.approx(metrics["hand_right_mm"], abs=1e-3)


def test_each_frames_action_is_the_goal_it_moves_towards(exported) -> None:
    run, _, _ = exported
    record = read_run(run)
    p, goal = record.postures, record.goals
    gap_now = np.abs(goal[:-1] - p[:-1]).max(axis=1)
    gap_next = np.abs(goal[:-1] - p[1:]).max(axis=1)
    assert (gap_next <= gap_now + 1e-9).all()  # the next posture is never farther from the goal
    reached = np.flatnonzero(np.all(np.isclose(p[1:], goal[:-1]), axis=1))
    assert len(reached) >= 1  # a movement ended at its goal within the run


def test_a_rerendered_frame_encodes_to_the_key_the_run_stored(exported) -> None:
    run, _, _ = exported
    record = read_run(run)
    encoder = build_encoder(record.config)
    kept = np.flatnonzero(record.kept)
    with opened(learner_body(record.config)) as learner:
        images = np.stack(list(mirror_frames(learner, record.postures[kept], flip=False)))
    assert np.array_equal(encoder.encode(images), record.memory.keys)
    with opened(twin_body(record.config)) as twin:
        twin.set_posture(record.sets[0].shown[0])
        answer, _ = record.memory.query(encoder.encode(twin.render()[None]))
    assert np.allclose(answer[0], record.sets[0].answers[0], atol=1e-6)


@pytest.mark.parametrize("name", ["mirror", "twin"])
def test_the_mp4_frames_match_the_parquet_rows(exported, name: str) -> None:
    run, out, _ = exported
    root = out / name
    key = f"observation.images.{name}"
    fps = json.loads((root / "meta" / "info.json").read_text())["fps"]
    rows = _table(root / "data" / "chunk-000" / "file-000.parquet")
    episodes = _table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    frames = list(decoded_frames(root / "videos" / key / "chunk-000" / "file-000.mp4"))
    assert len(frames) == len(rows["index"]) == sum(episodes["length"])
    starts = dict(zip(episodes["episode_index"], episodes[f"videos/{key}/from_timestamp"], strict=True))
    for i, (ep, ts) in enumerate(zip(rows["episode_index"], rows["timestamp"], strict=True)):
        assert frames[i].time == pytest.approx(starts[ep] + ts, abs=1e-4), i
        assert ts == pytest.approx(rows["frame_index"][i] / fps, abs=1e-6)
    for e, (lo, hi) in enumerate(zip(episodes["dataset_from_index"], episodes["dataset_to_index"], strict=True)):
        assert episodes[f"videos/{key}/to_timestamp"][e] == pytest.approx(starts[e] + (hi - lo) / fps)
    record = read_run(run)
    with opened(learner_body(record.config) if name == "mirror" else twin_body(record.config)) as body:
        body.set_posture(record.postures[0] if name == "mirror" else record.sets[0].shown[0])
        image = body.render()
    assert np.abs(frames[0].image.astype(int) - image).mean() < 3.0  # H.264 at crf 18: close to the render


def test_tasks_read_back_as_lerobot_reads_them(exported) -> None:
    pd = pytest.importorskip("pandas")
    _, out, _ = exported
    tasks = pd.read_parquet(out / "twin" / "meta" / "tasks.parquet")
    assert tasks.index.name == "task" and tasks.iloc[0].name.startswith("imitate the twin")
    assert int(tasks.loc[tasks.iloc[0].name].task_index) == 0


@pytest.mark.parametrize("name", ["mirror", "twin"])
def test_lerobot_doctor_finds_no_fault(exported, name: str) -> None:
    if not DOCTOR.is_file():
        pytest.skip(f"lerobot-doctor is not installed beside {sys.executable} (test extra)")
    _, out, _ = exported
    done = subprocess.run([str(DOCTOR), str(out / name), "--json"], capture_output=True, text=True, timeout=300)
    report = json.loads(done.stdout)
    severities = {check["name"]: check["severity"] for check in report["checks"]}
    assert report["codebase_version"] == "v3.0" and report["overall_severity"] != "FAIL", done.stdout
    assert "FAIL" not in severities.values(), done.stdout
    for check in ("Metadata & Format Compliance", "Temporal Consistency", "Video Integrity", "Portability"):
        assert severities[check] == "PASS", (check, done.stdout)
    assert done.returncode == 0


def test_the_export_is_the_same_bit_for_bit_when_repeated(exported, tmp_path) -> None:
    run, out, _ = exported
    again = export_lerobot(run, tmp_path / "again")
    for name in ("mirror/data/chunk-000/file-000.parquet", "twin/meta/stats.json", "mirror/meta/info.json"):
        assert (again.out / name).read_bytes() == (out / name).read_bytes(), name
    shutil.rmtree(again.out)


def test_a_run_whose_twin_is_another_body_exports_with_that_body(tmp_path) -> None:
    """Before, the twin was rendered with the learner's body: every such run was 'renders differently now'."""
    if any(importlib.util.find_spec(m) is None for m in ("mujoco", "dm_control")):  # MuJoCo: after MUJOCO_GL
        pytest.skip('the humanoid twin needs the extra humanoid (pip install -e ".[humanoid]")')
    small = {**SMALL, "t": 4, "n_test": 2, "max_frames": 40, "step_deg": 8.0}
    config = ExperimentConfig.from_preset("paper", twin_body="mujoco-humanoid", **small)
    run_experiment(config, tmp_path / "run", progress=False, cache=False)
    report = export_lerobot(tmp_path / "run", tmp_path / "lerobot")
    assert "the twin's first showcase image gives the recorded answer" in report.checked  # the humanoid's image
    assert report.datasets["twin"] == {"episodes": 2, "frames": 8 + 2}
