"""The numbers must not change: small runs of each preset give the metrics recorded in ``tests/data/golden_metrics.json``.

What holds where (docs/testing.md):
- on one machine a run is repeatable bit for bit: a case runs twice and both runs must agree
  exactly, every float to the last bit. That is checked once for each code path
  (:data:`TWICE`), not for every preset: the other cases differ from one of those only in values
  (a colour, an offset, an encoder of the same kind), and ``paper``'s repeat is
  ``tests/apps/test_run.py``'s (and the render-worker test's), so running them twice proves nothing more;
- across machines the recorded file holds: integers, flags and names exactly, floats within
  1e-5 relative (numpy's and onnxruntime's kernels depend on the instruction set, which the file
  records under ``recorded_on``). A count that differs says which threshold decision flipped.

Run this module as a script to record the file again on this machine (after a change that is
meant to move the numbers): ``.venv/bin/python tests/experiment/test_golden.py``.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import pytest

from conftest import small_run_group  # type: ignore[import-not-found]
from mirror_imitation.apps.run.batch import run_experiment

pytestmark = pytest.mark.e2e

CASES = sorted(
    json.loads((Path(__file__).resolve().parent.parent / "data" / "golden_metrics.json").read_text())["cases"]
)
TWICE = ("best", "best-present-test", "paper-nomirror-validation", "imitate-self")
"""The cases run twice, one a code path: pixels with the cosine rule (the ViT and the dot rule are ``paper``'s,
repeated in tests/apps/test_run.py), the test postures shown in phase 1, no mirror on the validation split, and
the self-model's key (a trained network, MuJoCo, the pooled align focus)."""
SHARED = ("paper", "best", "best-vit")
"""The cases whose run other tests read too (tests/apps/test_run.py, the render-worker and study replay tests)."""


def _case(case: str):  # type: ignore[no-untyped-def]
    return pytest.param(case, marks=small_run_group(case)) if case in SHARED else case


@pytest.mark.parametrize("case", [_case(case) for case in CASES])
def test_preset_metrics_repeat_bit_for_bit_and_match_the_recorded_ones(  # type: ignore[no-untyped-def]
    case: str, tmp_path: Path, golden, small_runs
) -> None:
    config = golden.config(case)
    first = small_runs(config)[1]
    problems = golden.mismatches(case, first)
    assert not problems, "\n".join(problems)
    if case in TWICE:
        again = run_experiment(config, tmp_path / "again", progress=False).metrics()
        differ = [
            f"{k} {first[k]!r} vs {again[k]!r}"
            for k in first
            if _untimed(first[k]) != _untimed(again[k]) and k not in golden.TIMES
        ]
        assert not differ, f"{case}: two runs on this machine differ: " + ", ".join(differ)


def _untimed(value: object) -> object:
    """A metric without the times inside it (a self-model's ``selfmodel`` entry holds its ms a frame and seconds)."""
    if isinstance(value, dict):
        return {k: v for k, v in value.items() if k not in SELFMODEL_TIMES}
    return value


SELFMODEL_TIMES = ("ms_per_frame", "seconds_training", "seconds_selfimages")
"""What of a ``selfmodel`` metric is a time, so may differ between two runs."""


def test_every_case_run_twice_is_a_recorded_one() -> None:
    assert set(TWICE) <= set(CASES) and set(SHARED) <= set(CASES)


def test_the_comparison_is_exact_for_counts_and_tolerant_only_in_the_last_bits(golden) -> None:  # type: ignore[no-untyped-def]
    case = CASES[0]
    recorded = dict(golden.cases[case]["metrics"])
    assert golden.mismatches(case, recorded) == []
    nudged = {k: (v * (1 + 5e-6) if isinstance(v, float) else v) for k, v in recorded.items()}
    assert golden.mismatches(case, nudged) == []
    moved = dict(recorded, nmae_raw_percent=recorded["nmae_raw_percent"] * (1 + 1e-4))
    assert any("nmae_raw_percent" in p for p in golden.mismatches(case, moved))
    flipped = dict(recorded, pairs=recorded["pairs"] + 1)
    assert any("novelty decision" in p for p in golden.mismatches(case, flipped))


def test_a_trained_case_is_tolerant_across_machines_only_to_what_another_instruction_set_moves(golden) -> None:  # type: ignore[no-untyped-def]
    (case,) = sorted(golden.TRAINED)
    recorded = dict(golden.cases[case]["metrics"])
    measured = {k: (v * (1 + 4e-5) if isinstance(v, float) else v) for k, v in recorded.items()}
    measured["errors_showcase_percent"] = [v + 0.0027 for v in recorded["errors_showcase_percent"]]
    assert golden.mismatches(case, measured) == [], "what AVX-512 against AVX2 moved must pass"
    moved = dict(recorded, nmae_raw_percent=recorded["nmae_raw_percent"] * 1.01)
    assert any("nmae_raw_percent" in p for p in golden.mismatches(case, moved))
    shifted = dict(recorded, errors_showcase_percent=[v + 0.1 for v in recorded["errors_showcase_percent"]])
    assert any("errors_showcase_percent" in p for p in golden.mismatches(case, shifted))
    assert set(golden.TRAINED) <= set(golden.cases)


def _record() -> None:
    """Run every case on this machine and write the file again, with the instruction set it was written on."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from conftest import GOLDEN_FILE, Golden, instruction_set  # type: ignore[import-not-found]
    from mirror_imitation.fileio import write_bytes

    golden = Golden()
    cases = {}
    with tempfile.TemporaryDirectory() as tmp:
        for case, spec in golden.cases.items():
            metrics = run_experiment(golden.config(case), Path(tmp) / case, progress=False).metrics()
            cases[case] = {**spec, "metrics": {k: metrics[k] for k in spec["metrics"]}}  # type: ignore[dict-item]
            print(case, {k: metrics[k] for k in ("nmae_percent", "nmae_raw_percent", "pairs", "frames")})
    write_bytes(GOLDEN_FILE, (json.dumps({"recorded_on": instruction_set(), "cases": cases}, indent=1) + "\n").encode())


if __name__ == "__main__":
    _record()
