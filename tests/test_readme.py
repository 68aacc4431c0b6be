"""The README's "Extending" example runs exactly as written."""

import re
import sys
from pathlib import Path

import pytest

from mirror_imitation.core.rules import RULES

README = Path(__file__).resolve().parent.parent / "README.md"


def _example(name: str) -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(rf"<!-- example: {re.escape(name)} -->\s*```python\n(.*?)```", text, re.S)
    assert match, f"README.md has no example block {name!r}"
    return match.group(1)


def test_the_extending_example_adds_a_rule(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "my_rules.py").write_text(_example("my_rules.py"))
    monkeypatch.syspath_prepend(str(tmp_path))
    scope: dict[str, object] = {}
    try:
        exec(compile(_example("usage"), "README usage", "exec"), scope)
        config = scope["config"]
        assert config.memory.rule == "ncosine"  # type: ignore[attr-defined]
        from mirror_imitation.core.memory import AssociativeMemory

        memory = AssociativeMemory(2, 2, rule="ncosine", d=0.05, capacity=3)
        memory.add([1.0, 0.0], [1.0, 0.0])
        memory.add([0.0, 1.0], [0.0, 1.0])
        assert memory.query([5.0, 0.1])[0][0] > 0.99  # direction, not length, decides
    finally:
        RULES.unregister("ncosine")
        sys.modules.pop("my_rules", None)
