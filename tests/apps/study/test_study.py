"""Studies: a replayed cell equals its run bit for bit; the table's intervals; resume; Ray; bad specs fail early."""

import importlib.util
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from conftest import small_run_group  # type: ignore[import-not-found]
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.apps.study import runner
from mirror_imitation.apps.study.backends import LocalBackend, make_backend
from mirror_imitation.apps.study.cells import CellContext, replay_cell
from mirror_imitation.apps.study.replays import record_stream, record_twin
from mirror_imitation.apps.study.runner import run_study
from mirror_imitation.apps.study.spec import StudySpec, inline_spec, parse_seeds
from mirror_imitation.apps.study.table import interval, t_quantile
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.posture.babbling import load_or_build

pytestmark = pytest.mark.e2e

SMALL = dict(n_test=3, dataset_n=240, max_frames=300, step_deg=6.0)
TIMING = ("seconds_phase1", "seconds_phase2", "provenance")  # provenance: the machine's software, which run writes


def _strip(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING}


def _toy(name: str = "toy", **extra) -> StudySpec:
    data = {
        "name": name,
        "presets": ["best"],
        "seeds": "0-1",
        "grid": {"t": [3, 6]},
        "fixed": {**SMALL, "encoder": "pixels:8"},
        **extra,
    }
    return StudySpec.from_mapping(data)


@pytest.mark.parametrize(
    "preset, extra",
    [
        pytest.param("best", {}, marks=small_run_group("best")),  # the golden case's run, shared with its test
        ("paper", {"present_test": True, "t": 9}),
        pytest.param("best-vit", {}, marks=small_run_group("best-vit")),  # the golden case's run, as best's
        ("best", {"scene": "shaky", "twin_scene": "room:background=brick,noise=0.02,occlusion=0.05", "color": "blue"}),
        ("imitate", {"encoder": "pixels:8", "step_deg": 20.0, "flip": True}),
        ("imitate", {"encoder": "pixels:8", "step_deg": 20.0, "flip": True, "focus": "motion:warmup=8"}),
        ("best", {"focus": "align:warmup=6,crop=1", "twin_scene": "background=brick", "camera_offset": (0, 0.05, 0)}),
    ],
)
def test_a_replayed_cell_is_its_run_bit_for_bit(preset: str, extra: dict, small_runs) -> None:  # type: ignore[no-untyped-def]
    config = ExperimentConfig.from_preset(preset, **{"t": 5, **SMALL, **extra})
    ran = small_runs(config)[1]
    stream, twin = record_stream(config, 16), record_twin(config)
    replayed = None
    while replayed is None:  # the recording grows until the memory fills, as a study does
        replayed = replay_cell(config, stream, twin, CellContext())
        stream = record_stream(config, 2 * len(stream)) if replayed is None else stream
    assert _strip(replayed.metrics()) == _strip(ran)
    if config.perception.focus != "none":
        assert ran["focus"]["phase1"]["frames"] == ran["frames"] and ran["focus"]["phase2"]["mean_keep"] < 0.5


def test_a_recording_is_extended_not_made_again(linked_cache) -> None:
    config = ExperimentConfig.from_preset("best", t=5, encoder="pixels:8", **SMALL)
    load_or_build(config.dataset_config())  # in the real cache, so that both fresh caches link it
    linked_cache("a")
    record_stream(config, 10)
    grown = record_stream(config, 30)
    linked_cache("b")
    fresh = record_stream(config, 30)
    for name in ("postures", "values", "keys"):
        np.testing.assert_array_equal(getattr(grown, name), getattr(fresh, name))


def test_the_interval_is_the_t_interval() -> None:
    assert t_quantile(0.975, 1) == pytest.approx(12.7062, abs=1e-4)
    assert t_quantile(0.975, 4) == pytest.approx(2.7764, abs=1e-4)
    assert t_quantile(0.975, 30) == pytest.approx(2.0423, abs=1e-4)
    stats = interval([1.0, 2.0, 4.0])
    sd = np.std([1.0, 2.0, 4.0], ddof=1)
    assert stats["sd"] == pytest.approx(sd) and stats["ci_high"] - stats["mean"] == pytest.approx(
        4.3027 * sd / math.sqrt(3), rel=1e-4
    )
    assert interval([5.0])["ci_low"] == 5.0


def test_a_toy_study_tabulates_every_seed_and_its_interval(tmp_path: Path) -> None:
    spec = _toy()
    outcome = run_study(spec, tmp_path / "s", LocalBackend(1), progress=False)
    rows = [json.loads(line) for line in (tmp_path / "s" / "results.jsonl").read_text().splitlines()]
    assert len(rows) == 4 and {r["knob.seed"] for r in rows} == {0, 1} and {r["knob.t"] for r in rows} == {3, 6}
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    for s in summary:
        values = [r["nmae_percent"] for r in rows if r["knob.t"] == s["t"]]
        mean, sd = sum(values) / 2, abs(values[0] - values[1]) / math.sqrt(2)
        half = 12.7062047 * sd / math.sqrt(2)
        assert s["nmae_percent.mean"] == pytest.approx(mean, rel=1e-12)
        assert s["nmae_percent.sd"] == pytest.approx(sd, rel=1e-9)
        assert (s["nmae_percent.ci_low"], s["nmae_percent.ci_high"]) == pytest.approx(
            (mean - half, mean + half), rel=1e-6
        )
    assert (tmp_path / "s" / "nmae_vs_t.png").stat().st_size > 1000 and (tmp_path / "s" / "results.csv").is_file()
    cell = outcome.cells[0]
    again = run_experiment(cell.config, tmp_path / "again", progress=False).metrics()
    assert _strip(again) == _strip(outcome.results[cell.id]), "a cell reruns alone as an ordinary run"


def test_resume_skips_finished_cells(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    spec = _toy("resume")
    out = tmp_path / "r"
    first = run_study(spec, out, LocalBackend(1), progress=False)
    lost = first.cells[1].id
    (out / "cells" / f"{lost}.json").unlink()
    (out / "cells" / f"{first.cells[2].id}.json").write_text('{"config": {}, "metr')  # half a file, as after kill -9
    replayed: list[str] = []
    real = runner.stream_task

    def counting(cells, frames, key_dim):
        replayed.extend(cid for cid, _ in cells)
        return real(cells, frames, key_dim)

    monkeypatch.setattr(runner, "stream_task", counting)
    second = run_study(spec, out, LocalBackend(1), progress=False, resume=True)
    assert sorted(replayed) == sorted([lost, first.cells[2].id])
    assert {k: _strip(v) for k, v in second.results.items()} == {k: _strip(v) for k, v in first.results.items()}


def test_the_cli_runs_an_inline_study_and_refuses_bad_specs(tmp_path: Path, capsys) -> None:
    common = [
        "--set",
        "encoder=pixels:8",
        "--set",
        "n_test=3",
        "--set",
        "dataset_n=240",
        "--set",
        "step_deg=6",
        "--no-progress",
    ]
    assert (
        main(
            [
                "study",
                "--preset",
                "best",
                "--grid",
                "t=3,6",
                "--seeds",
                "0-1",
                "--workers",
                "1",
                "--out",
                str(tmp_path / "c"),
                *common,
            ]
        )
        == 0
    )
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith(f"study {tmp_path / 'c'}: 4 cells; best best, t=") and "over 2 seeds" in last
    bad = [
        (["--grid", "tt=1,2"], "unknown knob 'tt'"),
        (["--grid", "t=0,5"], r"t=0.*memory\.t must be >= 1"),
        (["--grid", "t="], "expected knob=value"),
        (["--grid", "t=5", "--seeds", "4-0"], "runs backwards"),
        (["--grid", "rule=magic"], "unknown association rule"),
    ]
    for extra, pattern in bad:
        out = tmp_path / "bad"
        assert main(["study", *extra, "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert "error:" in err and re.search(pattern, err), err
        assert not out.exists()
    assert main(["study", "--grid", "t=5", "--backend", "ray", "--address", "127.0.0.1:1", "--no-progress"]) == 2
    expected = "cannot reach a Ray cluster at 127.0.0.1:1" if importlib.util.find_spec("ray") else "needs the ray extra"
    assert expected in capsys.readouterr().err


def test_spec_errors_are_early_and_named() -> None:
    with pytest.raises(ValueError, match="gives 't' no values"):
        StudySpec.from_mapping({"grid": {"t": []}})
    with pytest.raises(ValueError, match="unknown study key"):
        StudySpec.from_mapping({"gird": {"t": [1]}})
    with pytest.raises(ValueError, match="vary the phase-1 seed with 'seeds'"):
        StudySpec.from_mapping({"grid": {"seed": [1, 2]}})
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4) and parse_seeds([3, 1]) == (3, 1) and parse_seeds("2,5") == (2, 5)
    spec = inline_spec(["d=1/n,0.1,sqrt"], "0", ["paper"], ["n_test=5"], ["shift:camera_offset=0,0.05,0.05"], "x")
    assert spec.grid["d"] == ("1/n", 0.1, "sqrt") and spec.conditions["shift"]["camera_offset"] == (0, 0.05, 0.05)
    assert len(spec.cells()) == 3


def test_ray_gives_the_same_table_as_local(tmp_path: Path) -> None:
    pytest.importorskip("ray", reason="the Ray backend needs the ray extra: pip install -e '.[ray]'")
    local = run_study(_toy("ray-local"), tmp_path / "l", LocalBackend(1), progress=False)
    backend = make_backend("ray", workers=2)
    try:
        remote = run_study(_toy("ray-local"), tmp_path / "r", backend, progress=False)
    finally:
        backend.close()
    assert {k: _strip(v) for k, v in remote.results.items()} == {k: _strip(v) for k, v in local.results.items()}


def test_a_clean_scene_keeps_the_recording_names_and_another_scene_changes_them() -> None:
    from mirror_imitation.experiment.config.identity import spec_hash, stream_spec, twin_spec

    base = ExperimentConfig.from_preset("best")
    clean = base.override({"scene": "clean", "twin_scene": "clean:noise=0"})
    assert spec_hash(stream_spec(clean)) == spec_hash(stream_spec(base)) and clean.config_hash() == base.config_hash()
    assert spec_hash(twin_spec(clean)) == spec_hash(twin_spec(base))
    assert "scene" not in stream_spec(base) and "scene" not in twin_spec(base)["phase2"]
    room = base.override({"twin_scene": "room"})
    assert spec_hash(twin_spec(room)) != spec_hash(twin_spec(base))
    assert spec_hash(stream_spec(room)) == spec_hash(stream_spec(base))  # the twin's scene leaves phase 1 alone
    assert spec_hash(stream_spec(base.override({"scene": "room"}))) != spec_hash(stream_spec(base))
    same = base.override(
        {
            "twin_scene": "clean:"
            + ",".join(
                f"{k}={v}"
                for k, v in {
                    "background": "#d9cdb8",
                    "light": 0.8,
                    "ambient": 0.5,
                    "light_az": 50,
                    "light_el": 35,
                    "noise": 0.01,
                    "shift": 0.01,
                    "roll": 1,
                }.items()
            )
        }
    )
    assert spec_hash(twin_spec(same)) == spec_hash(twin_spec(room))  # the same scene, spelt otherwise


def test_a_focus_names_its_recordings_and_none_keeps_the_old_names() -> None:
    from mirror_imitation.experiment.config.identity import spec_hash, stream_spec, twin_spec

    base = ExperimentConfig.from_preset("imitate", focus="none")
    none = base.override({"focus": "none"})
    assert spec_hash(stream_spec(none)) == spec_hash(stream_spec(base)) and none.config_hash() == base.config_hash()
    motion = base.override({"focus": "motion"})
    spelt = base.override({"focus": "motion:threshold=25,warmup=20"})
    assert spec_hash(stream_spec(motion)) == spec_hash(stream_spec(spelt)) != spec_hash(stream_spec(base))
    assert spec_hash(twin_spec(motion)) != spec_hash(twin_spec(base))
    assert spec_hash(twin_spec(motion)) != spec_hash(twin_spec(base.override({"focus": "motion:warmup=10"})))
    align = base.override({"focus": "align"})
    assert twin_spec(align)["aligned_to"] == spec_hash(stream_spec(align))
    assert spec_hash(twin_spec(align)) != spec_hash(twin_spec(align.override({"seed": 1})))
