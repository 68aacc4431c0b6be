"""``mirror-imitation bench`` and runs with render workers (mirror_imitation.apps.bench, apps.run)."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import statistics
import threading
import time
from pathlib import Path

import pytest

from conftest import small_run_group  # type: ignore[import-not-found]
from mirror_imitation.apps.bench.config import BenchConfig, parse_list
from mirror_imitation.apps.bench.limits import best_limits, rescale_to, vit_gmac
from mirror_imitation.apps.bench.stages import overlap_bound
from mirror_imitation.apps.run.batch import run_experiment
from mirror_imitation.cli import main
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.overlap import RenderWorkerError


def test_vit_s14_work_is_counted_from_its_shape() -> None:
    assert vit_gmac(224) == pytest.approx(6.12, abs=0.01)  # 257 tokens, 12 blocks of width 384
    assert vit_gmac(112) < vit_gmac(168) < vit_gmac(224) / 1.5
    assert vit_gmac(224, blocks=6) == pytest.approx(vit_gmac(224) / 2, rel=0.01)


def test_bench_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="frames"):
        BenchConfig(frames=0)
    with pytest.raises(ValueError, match="worker counts"):
        BenchConfig(workers=(-1,))
    with pytest.raises(ValueError, match="unknown focus 'blur'"):
        BenchConfig(foci=("blur",))
    with pytest.raises(ValueError, match="focus IoU scene"):
        BenchConfig(focus_iou=("nowhere",))
    assert parse_list("1, 8", int) == (1, 8)
    with pytest.raises(ValueError, match="comma-separated"):
        parse_list(" , ")


SMALL_RUN = {"t": 5, "dataset_n": 240, "max_frames": 300, "step_deg": 6.0}
"""The whole run's settings that no ``bench`` option reaches (``--run-n-test`` sets its ``n_test``): the golden
cases' small run, so the run stage is a run, not the preset's 100 pairs."""


@pytest.fixture
def small_bench(monkeypatch: pytest.MonkeyPatch) -> None:
    """``bench`` as the CLI calls it, with the two settings it has no option for made small: the whole run's
    (:data:`SMALL_RUN`, under what ``--run-n-test`` sets) and the compute limit's matrices (256, not 768)."""
    from dataclasses import replace

    from mirror_imitation.apps.bench import runner

    real = runner.run_bench

    def small(config: BenchConfig, log=None):  # type: ignore[no-untyped-def]
        return real(replace(config, run_overrides={**SMALL_RUN, **config.run_overrides}, gemm_size=256), log)

    monkeypatch.setattr(runner, "run_bench", small)


@pytest.mark.e2e
def test_bench_writes_every_stage_for_every_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], small_bench: None
) -> None:
    out = tmp_path / "bench.json"
    argv = ["bench", "--out", str(out), "--encoders", "pixels:16,dinov2-vits14", "--batch-sizes", "1,2"]
    argv += ["--workers", "0,1", "--frames", "4", "--images", "2", "--repeats", "1", "--t", "10", "-q"]
    argv += ["--bodies", "pybullet-icub", "--twin-postures", "3", "--run-preset", "best", "--run-n-test", "2"]
    assert main(argv) == 0
    data = json.loads(out.read_text())
    assert [r["body"] for r in data["render"]] == ["pybullet-icub"]
    render = data["render"][0]
    encode = {(r["encoder"], r["batch"]): r for r in data["encode"]}
    assert set(encode) == {("pixels:16", 1), ("pixels:16", 2), ("dinov2-vits14", 1), ("dinov2-vits14", 2)}
    assert encode["pixels:16", 1]["ratio_to_limit"] is None
    vit = encode["dinov2-vits14", 1]
    assert vit["gmac"] == pytest.approx(6.12, abs=0.01)
    assert vit["ratio_to_limit"] == pytest.approx(vit["ms_per_image"] / vit["limit_ms"])
    # the limit is the ViT's multiply-adds at the measured fp32 rate: 2 flop a multiply-add
    assert vit["limit_ms"] == pytest.approx(2e3 * vit["gmac"] / data["limits"]["ort_fp32_gflops"])
    # a ViT image costs far more than its pixels, and than the VAE's value or decode of a posture
    assert vit["ms_per_image"] > 10 * encode["pixels:16", 1]["ms_per_image"]
    assert vit["ms_per_image"] > max(data["value_ms"], data["decode_ms"])
    assert {q["rule"] for q in data["query"]} == {"dot", "cosine"}
    phase1 = {(r["encoder"], r["render_workers"]): r for r in data["phase1"]}
    assert len(phase1) == 4
    for workers in (0, 1):  # phase 1 with pixels is faster than with the ViT, whatever renders
        assert phase1["pixels:16", workers]["frames_per_s"] > phase1["dinov2-vits14", workers]["frames_per_s"]
    row = phase1["dinov2-vits14", 1]
    assert row["limit_ms"] == vit["limit_ms"] and phase1["pixels:16", 0]["ratio_to_limit"] is None
    assert row["ratio_to_limit"] == pytest.approx(
        row["frames"] / row["frames_per_s"] / (row["frames"] * vit["limit_ms"] / 1e3)
    )
    phase2 = {(r["encoder"], r["render_workers"]): r for r in data["phase2"]}
    assert len(phase2) == 4 and phase2["dinov2-vits14", 0]["postures"] == 3
    twin = phase2["dinov2-vits14", 0]
    assert twin["ratio_to_limit"] == pytest.approx(
        statistics.median(twin["runs_s"]) / (twin["postures"] * vit["limit_ms"] / 1e3)
    )
    assert twin["best_ratio_to_limit"] <= twin["ratio_to_limit"]
    assert phase2["pixels:16", 0]["postures_per_s"] > twin["postures_per_s"]
    sessions = {r["settings"]: r for r in data["sessions"]}
    assert sessions["threads=auto,opt=all,arena,sequential"]["same_keys"] and len(sessions) >= 5
    assert sessions["threads=auto,opt=all,arena,sequential,no-spin"]["same_keys"]  # spinning is only scheduling
    bound = phase2["dinov2-vits14", 1]["bound_ratio"]
    assert phase1["pixels:16", 1]["bound_ratio"] is None
    encode8 = max((r for r in data["encode"] if r["encoder"] == "dinov2-vits14"), key=lambda r: r["batch"])
    assert bound == pytest.approx(overlap_bound(render, encode8, 1, int(data["machine"]["cpus"] or 1)))
    assert bound <= phase2["dinov2-vits14", 0]["bound_ratio"]  # a worker can only help the bound
    run = data["run"]
    assert run["preset"] == "best" and run["twin_postures"] == 2 + 8 and run["overrides"] == {**SMALL_RUN, "n_test": 2}
    assert run["frames"] >= SMALL_RUN["t"] and data["limits"]["gemm_size"] == 256
    assert run["wall_s"] >= run["phase1_s"] + run["phase2_s"]  # the whole run holds both phases
    assert run["ratio_to_limit"] is None  # best encodes pixels: no multiply-adds counted
    assert len(data["machine"]["load_before"]) == 3 and len(data["machine"]["load_after"]) == 3
    assert "frames/s" in capsys.readouterr().out


def test_bench_refuses_a_folder_as_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err


@pytest.mark.e2e
@small_run_group("paper")
def test_a_run_with_a_render_worker_gives_the_metrics_of_one_without(tmp_path: Path, golden, small_runs) -> None:  # type: ignore[no-untyped-def]
    config = golden.config("paper")
    here = small_runs(config)[1]
    metrics = run_experiment(config, tmp_path / "run", progress=False, render_workers=1).metrics()
    differ = [f"{k} {metrics[k]!r} vs {here[k]!r}" for k in here if metrics[k] != here[k] and k not in golden.TIMES]
    assert not differ, "with a render worker: " + ", ".join(differ)
    problems = golden.mismatches("paper", metrics)
    assert not problems, "\n".join(problems)


def _kill_the_first_render_worker(stop: threading.Event) -> None:
    while not stop.is_set():
        for child in multiprocessing.active_children():
            if child.name.startswith("mirror-imitation-render") and child.pid:
                os.kill(child.pid, signal.SIGKILL)
                return
        time.sleep(0.02)


@pytest.mark.e2e
def test_a_run_whose_render_worker_dies_stops_and_saves_no_phase1(tmp_path: Path) -> None:
    config = ExperimentConfig.from_preset(
        "paper", t=250, n_test=3, dataset_n=240, max_frames=300, step_deg=6.0, encoder="pixels:16", pooling="cls"
    )
    out = tmp_path / "run"
    stop = threading.Event()
    killer = threading.Thread(target=_kill_the_first_render_worker, args=(stop,), daemon=True)
    killer.start()
    try:
        with pytest.raises(RenderWorkerError, match="died"):
            run_experiment(config, out, progress=False, render_workers=1)
    finally:
        stop.set()
        killer.join()
    assert sorted(p.name for p in out.iterdir()) == [".lock", "config.json"]
    assert not [c for c in multiprocessing.active_children() if c.name.startswith("mirror-imitation-render")]


def test_the_overlap_bound_is_the_slowest_of_encoder_renderer_and_the_cores() -> None:
    render = {"ms_per_frame": 60.0, "cpu_ms_per_frame": 60.0}
    encode = {"ms_per_image": 55.0, "cpu_ms_per_image": 110.0, "limit_ms": 50.0}
    assert overlap_bound(render, encode, 0, 2) == pytest.approx((60 + 55) / 50)  # render and encode take turns
    assert overlap_bound(render, encode, 1, 2) == pytest.approx((60 + 110) / 2 / 50)  # the two cores are the limit
    assert overlap_bound(render, encode, 1, 8) == pytest.approx(60 / 50)  # one worker renders too slowly
    assert overlap_bound(render, encode, 2, 8) == pytest.approx(55 / 50)  # the encoder is the limit
    assert overlap_bound(render, encode | {"limit_ms": None}, 1, 2) is None


def test_ratios_are_restated_against_the_best_limit_sample() -> None:
    first = {"ort_fp32_gflops": 200.0, "ort_int8_gops": 1000.0, "numpy_sgemm_gflops": 100.0}
    late = {"ort_fp32_gflops": 300.0, "ort_int8_gops": 900.0, "numpy_sgemm_gflops": 90.0}
    best = best_limits([first, late])
    assert best["ort_fp32_gflops"] == 300.0 and best["ort_int8_gops"] == 1000.0
    assert best["samples_ort_fp32_gflops"] == [200.0, 300.0]
    rows = [
        {"encoder": "dinov2-vits14", "limit_ms": 60.0, "ratio_to_limit": 1.0, "bound_ratio": 0.8},
        {"encoder": "dinov2-vits14-int8", "limit_ms": 10.0, "ratio_to_limit": 2.0},
        {"encoder": "pixels:16", "limit_ms": None, "ratio_to_limit": None},
    ]
    rescale_to(rows, first, best)
    assert rows[0] == pytest.approx(
        {"encoder": "dinov2-vits14", "limit_ms": 40.0, "ratio_to_limit": 1.5, "bound_ratio": 1.2}
    )
    assert rows[1]["ratio_to_limit"] == 2.0 and rows[2]["ratio_to_limit"] is None
