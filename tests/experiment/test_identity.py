"""Every name of an artifact, recorded: config hashes, phase-1 identities, recording names and cell keys.

For every preset and every cell of every study in ``studies/*.toml``, the
values recorded in ``tests/data/identity.json`` were taken from the code
before the names were gathered in one module
(:mod:`mirror_imitation.experiment.config.identity`; then the phase-1
identity was ``json.dumps(config.phase1_dict(), sort_keys=True)``, the cell
keys were the ``repr`` of tuples in ``apps/study/cells.py`` and the memory's
identity a tuple in ``apps/run.py``); they must stay bit for bit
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
from mirror_imitation.experiment.config import ExperimentConfig, identity
from mirror_imitation.experiment.presets import PRESETS

ROOT = Path(__file__).resolve().parents[2]
RECORD = ROOT / "tests" / "data" / "identity.json"


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def names(config: ExperimentConfig) -> dict[str, str]:
    """Every name the package gives an artifact of ``config``."""
    return {
        "config_hash": config.config_hash(),
        "phase1": _digest(identity.phase1_json(config)),
        "stream": identity.stream_key(config),
        "twin": identity.twin_key(config),
        "codec_key": _digest(identity.codec_key(config)),
        "test_sets_key": _digest(identity.testsets_key(config)),
        "memory": _digest(repr(identity.memory_identity(config, "", 0)[:4])),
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


def test_the_config_and_the_key_cache_ask_the_identity_module() -> None:
    from mirror_imitation.experiment import keycache

    config = ExperimentConfig.from_preset("best")
    assert config.config_hash() == identity.config_hash(config)
    assert config.phase1_dict() == identity.phase1_dict(config)
    assert keycache.stream_path(config).name == f"stream-{identity.spec_hash(identity.stream_spec(config))}.npz"
    assert keycache.twin_path(config).name == identity.twin_file(config)
