"""Every name of an artifact, recorded: config hashes, phase-1 identities, recording names and cell keys.

For every preset and every cell of every study in ``studies/*.toml``, the
values recorded in ``tests/data/identity.json`` were taken from the code
before the names were gathered in one module; they must stay bit for bit
(a changed name orphans the cache and the results that carry it). Long
values are kept as the SHA-256 of their text. To record a new preset or
study, rerun ``python tests/experiment/test_identity.py`` (it adds; it
never replaces a recorded value).
"""

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from mirror_imitation.apps.study.spec import StudySpec
from mirror_imitation.experiment.config import ExperimentConfig
from mirror_imitation.experiment.keycache import spec_hash, stream_spec, twin_spec
from mirror_imitation.experiment.presets import PRESETS

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "tests" / "data" / "identity.json"


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _codec_key(config: ExperimentConfig) -> str:
    p = config.posture
    return repr((p.model, p.vae_dir, p.latent_dim, p.vae_per_arm, config.memory.per_arm))


def _test_sets_key(config: ExperimentConfig) -> str:
    data = config.to_dict()
    return repr((data["posture"], data["phase2"], config.phase1.mirror))


def _memory_identity(config: ExperimentConfig) -> str:
    m = config.memory
    return repr((m.rule, m.d, m.eps, m.t))


def names(config: ExperimentConfig) -> dict[str, str]:
    """Every name the package gives an artifact of ``config``."""
    return {
        "config_hash": config.config_hash(),
        "phase1": _digest(json.dumps(config.phase1_dict(), sort_keys=True)),
        "stream": spec_hash(stream_spec(config)),
        "twin": spec_hash(twin_spec(config)),
        "codec_key": _digest(_codec_key(config)),
        "test_sets_key": _digest(_test_sets_key(config)),
        "memory": _digest(_memory_identity(config)),
    }


def configs() -> dict[str, ExperimentConfig]:
    """Every preset, and every cell of every study file, by a name that says where it comes from."""
    found = {f"preset {name}": ExperimentConfig.from_preset(name) for name in PRESETS}
    for path in sorted((ROOT / "studies").glob("*.toml")):
        for i, cell in enumerate(StudySpec.from_file(path).cells()):
            found[f"study {path.stem} #{i} {cell.preset} {cell.condition} {cell.point} seed {cell.seed}"] = cell.config
    return found


def identities() -> dict[str, dict[str, str]]:
    """The names of every config of :func:`configs`."""
    return {name: names(config) for name, config in configs().items()}


def test_every_name_is_as_recorded() -> None:
    recorded: dict[str, Any] = json.loads(RECORD.read_text(encoding="utf-8"))
    now = identities()
    missing = sorted(set(recorded) - set(now))
    assert missing == [], f"recorded configs no longer made: {missing[:5]}"
    changed = {k: (v, now[k]) for k, v in recorded.items() if now[k] != v}
    assert changed == {}, f"names changed (recorded, now): {dict(list(changed.items())[:5])}"


if __name__ == "__main__":
    old = json.loads(RECORD.read_text(encoding="utf-8")) if RECORD.exists() else {}
    merged = {**identities(), **old}
    RECORD.write_text(json.dumps(merged, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {RECORD} ({len(merged)} configs)", file=sys.stderr)
