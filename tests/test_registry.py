"""The registry type: names, lazy "module:attr" targets, declared accepts, and package entry points."""

import sys
import textwrap
from pathlib import Path

import pytest

from mirror_imitation.core.rules import RULES, Rule
from mirror_imitation.registry import Accepts, Registry, load_target


def test_register_get_and_list() -> None:
    reg: Registry[int] = Registry("widget", "mirror_imitation.test-widgets")
    reg.register("one", 1, accepts=Accepts(arg="N"), doc="the first")
    assert reg.load("one") == 1 and reg.get("one").accepts.arg == "N" and "one" in reg
    assert reg.names() == ["one"] and len(reg) == 1 and list(reg) == ["one"]
    with pytest.raises(ValueError, match="widget 'one' is already registered"):
        reg.register("one", 2)
    reg.register("one", 2, replace=True)
    assert reg.load("one") == 2
    with pytest.raises(ValueError, match="unknown widget 'two'; known: one"):
        reg.get("two")
    for bad in ("", "a:b", "a b", 3):
        with pytest.raises(ValueError, match="non-empty string"):
            reg.register(bad, 0)  # type: ignore[arg-type]


def test_lazy_targets_are_imported_on_first_use() -> None:
    reg: Registry[object] = Registry("thing", "mirror_imitation.test-things")
    entry = reg.register("decoder", "json:JSONDecoder")
    assert entry._loaded is None
    import json

    assert reg.load("decoder") is json.JSONDecoder
    assert load_target("os.path:join") is __import__("os").path.join
    with pytest.raises(ValueError, match="module:attr"):
        load_target("json.JSONDecoder")
    reg.register("missing", "no_such_module_here:x")
    with pytest.raises(ModuleNotFoundError):
        reg.load("missing")


def test_a_third_party_package_adds_a_rule_through_an_entry_point(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A real installed-distribution layout (dist-info with entry_points.txt) on sys.path."""
    pkg = tmp_path / "softrules"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(
        textwrap.dedent(
            """
            from mirror_imitation.core.rules import Rule

            def _score(q, keys, scale):
                return -abs(q @ keys.T) / scale

            ABSDOT = Rule(lambda k: k, _score, "minus |q.k| / d")
            """
        )
    )
    info = tmp_path / "softrules-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: softrules\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[mirror_imitation.rules]\nabsdot = softrules:ABSDOT\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(RULES, "_entry_points_read", False)
    try:
        assert "absdot" in RULES.names()
        assert isinstance(RULES.load("absdot"), Rule) and RULES.get("absdot").source.startswith("entry point")
        from mirror_imitation.core.memory import AssociativeMemory

        memory = AssociativeMemory(3, 2, rule="absdot", d=1.0, capacity=4)
        memory.add([1.0, 0.0, 0.0], [0.5, 0.5])
        assert memory.query([1.0, 0.0, 0.0])[0].tolist() == [0.5, 0.5]
    finally:
        RULES.unregister("absdot")
        sys.modules.pop("softrules", None)


def test_accepts_is_typed_and_checked() -> None:
    reg: Registry[int] = Registry("gadget", "mirror_imitation.test-gadgets")
    reg.register("plain", 1)
    reg.register("sized", 2, accepts=Accepts(arg="S", check_arg=lambda a: int(a or "1")))
    reg.register("path", 3, accepts={"arg": "PATH", "needs_arg": True})  # a mapping, as older plugins give
    assert reg.get("path").accepts == Accepts(arg="PATH", needs_arg=True)
    assert reg.resolve("sized:4", example="sized:4")[1] == "4" and reg.resolve("plain", example="plain")[1] is None
    with pytest.raises(ValueError, match="gadget 'plain' takes no ':arg'"):
        reg.resolve("plain:3", example="plain")
    with pytest.raises(ValueError, match="gadget 'path' needs path:PATH"):
        reg.resolve("path", example="path:x")
    with pytest.raises(ValueError, match="invalid literal"):
        reg.resolve("sized:big", example="sized:4")
    with pytest.raises(ValueError, match=r"unknown accepts field\(s\) \['size'\]"):
        reg.register("bad", 4, accepts={"size": (1, 2)})
    with pytest.raises(ValueError, match="needs arg"):
        Accepts(needs_arg=True)
    with pytest.raises(ValueError, match="'tokens' or a tuple"):
        Accepts(poolings="cls")
    with pytest.raises(AttributeError):
        Accepts().arg = "x"  # type: ignore[misc]
