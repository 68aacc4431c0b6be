"""The numbers must not change: small runs of each preset give the metrics recorded before the restructuring.

``tests/data/golden_metrics.json`` was written by the flat code of version
0.1.0 (commit "Record small-run metrics of each preset before the
restructuring"); every metric it holds must come out bit for bit the same.
"""

import json
from pathlib import Path

import pytest

from mirror_imitation.apps.run import run_experiment
from mirror_imitation.experiment.config import ExperimentConfig

pytestmark = pytest.mark.e2e

GOLDEN = json.loads((Path(__file__).parent.parent / "data" / "golden_metrics.json").read_text())


@pytest.mark.parametrize("case", sorted(GOLDEN))
def test_preset_metrics_are_bit_for_bit_those_recorded(case: str, tmp_path: Path) -> None:
    spec = GOLDEN[case]
    overrides = dict(spec["overrides"])
    if "camera_offset" in overrides:
        overrides["camera_offset"] = tuple(overrides["camera_offset"])
    config = ExperimentConfig.from_preset(spec["preset"], **overrides)
    metrics = run_experiment(config, tmp_path / case, progress=False).metrics()
    for key, value in spec["metrics"].items():
        assert metrics[key] == value, f"{case}: {key} changed from {value!r} to {metrics[key]!r}"
