"""The README and the docs/ pages: the Extending example runs as written, every command shown parses, the README is short."""

import argparse
import re
import shlex
import sys
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from mirror_imitation.apps.study.spec import StudySpec
from mirror_imitation.cli import build_parser, join_negative_values
from mirror_imitation.cli.options import add_config_options, config_overrides
from mirror_imitation.core.rules import RULES
from mirror_imitation.experiment.config import SECTIONS, ExperimentConfig, Phase1Config, knob

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
MAX_README_LINES = 300

# Placeholders the pages use in commands, and a real value of the same kind.
PLACEHOLDERS = {"P": "paper", "S": "0", "N": "1", "X": "1", "HOST:PORT": "127.0.0.1:6379", "FILE": "file.png"}


def _example(name: str) -> str:
    text = README.read_text(encoding="utf-8")
    match = re.search(rf"<!-- example: {re.escape(name)} -->\s*```python\n(.*?)```", text, re.S)
    assert match, f"README.md has no example block {name!r}"
    return match.group(1)


def _commands(page: Path) -> list[str]:
    """The `mirror-imitation ...` commands of a page: each line of a bash block, and each inline code span."""
    text = page.read_text(encoding="utf-8")
    found = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        found += [line for line in block.splitlines() if line.startswith("mirror-imitation ")]
    found += [" ".join(span.split()) for span in re.findall(r"`(mirror-imitation [^`]+)`", text)]
    return found


def _argv(command: str) -> list[str]:
    """A shown command as argv: without its comment, optional parts `[...]` kept, placeholders filled in."""
    words = shlex.split(command.split(" # ")[0].split("   #")[0], comments=False)[1:]
    words = [w.strip("[]") if w.startswith("[") or w.endswith("]") else w for w in words]
    return [PLACEHOLDERS.get(w, w) for w in words if w not in ("", "...")]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_command_shown_parses(page: Path) -> None:
    parser = build_parser()
    bad = []
    for command in _commands(page):
        try:
            parser.parse_args(join_negative_values(_argv(command)))
        except SystemExit:
            bad.append(command)
    assert not bad, f"{page.name} shows commands that do not parse (see the usage errors above): {bad}"


def _files_named(text: str) -> set[str]:
    """The study files, scripts and records a page names: by their path, or a study file by its bare name."""
    shown = set(re.findall(r"\b((?:studies|benchmarks)/[\w./-]+\.(?:toml|py|json))\b", text))
    return shown | {f"studies/{name}" for name in re.findall(r"`([\w-]+\.toml)`", text)}


def _unparsable_studies(text: str, root: Path) -> list[str]:
    """Each existing ``studies/*.toml`` the text names that the study loader refuses, with its error."""
    bad = []
    for name in sorted(n for n in _files_named(text) if n.startswith("studies/") and n.endswith(".toml")):
        if (root / name).is_file():
            try:
                StudySpec.from_file(root / name).cells()  # parsed, and every cell's config built
            except ValueError as err:
                bad.append(f"{name}: {err}")
    return bad


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_study_file_and_script_shown_exists(page: Path) -> None:
    missing = sorted(path for path in _files_named(page.read_text(encoding="utf-8")) if not (ROOT / path).is_file())
    assert not missing, f"{page.name} names files that do not exist: {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_study_file_shown_parses(page: Path) -> None:
    bad = _unparsable_studies(page.read_text(encoding="utf-8"), ROOT)
    assert not bad, f"{page.name} names study files the study loader refuses: {bad}"


def test_a_study_file_that_does_not_parse_is_named(tmp_path: Path) -> None:
    (tmp_path / "studies").mkdir()
    (tmp_path / "studies" / "ok.toml").write_text('name = "ok"\npresets = ["paper"]\n')
    (tmp_path / "studies" / "typo.toml").write_text('name = "typo"\npresets = ["paper"]\n[grid]\ntt = [1]\n')
    (tmp_path / "studies" / "cell.toml").write_text(
        'name = "cell"\npresets = ["paper"]\n[pinned.paper]\nt = "two hundred"\n'
    )
    (tmp_path / "studies" / "broken.toml").write_text("name = \n")
    text = "Run `ok.toml`, `studies/typo.toml`, `cell.toml` and `mirror-imitation study studies/broken.toml`."
    bad = _unparsable_studies(text, tmp_path)
    assert [line.split(":")[0] for line in bad] == ["studies/broken.toml", "studies/cell.toml", "studies/typo.toml"]
    assert "unknown knob 'tt'" in bad[2]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_link_to_a_page_or_image_resolves(page: Path) -> None:
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8"))
    broken = [link for link in links if "://" not in link and not (page.parent / link).exists()]
    assert not broken, f"{page.name} links to missing files: {broken}"


def test_the_readme_is_a_front_door() -> None:
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, (
        f"README.md has {len(lines)} lines; move detail into docs/ (at most {MAX_README_LINES})"
    )
    linked = set(re.findall(r"\]\(docs/([\w-]+\.md)", "\n".join(lines)))
    unlinked = sorted(p.name for p in PAGES[1:] if p.name not in linked)
    assert not unlinked, f"README.md does not link these docs/ pages: {unlinked}"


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


def test_the_extending_example_adds_a_knob() -> None:
    source = "@dataclass(frozen=True)\nclass Phase1(Phase1Config):\n" + textwrap.indent(_example("knob"), "    ")
    scope: dict[str, object] = {"dataclass": dataclass, "field": field, "knob": knob, "Phase1Config": Phase1Config}
    exec(compile(source, "README knob", "exec"), scope)
    phase1 = scope["Phase1"]
    sections = {**SECTIONS, "phase1": phase1}
    parser = argparse.ArgumentParser()
    add_config_options(parser, sections)
    assert "seconds to rest at each goal (default: 0)" in " ".join(parser.format_help().split())
    overrides = config_overrides(parser.parse_args(["--pause", "0.5", "--t", "7"]), sections)
    assert overrides == {"pause_s": 0.5, "t": 7}
    base = ExperimentConfig(phase1=phase1())  # type: ignore[operator]
    config = base.override(overrides)
    assert (config.phase1.pause_s, config.memory.t) == (0.5, 7)  # type: ignore[attr-defined]
    assert config.flat()["pause_s"] == 0.5
    assert base.config_hash() == ExperimentConfig().config_hash()  # later=True: at its default it is not hashed
    assert config.config_hash() != ExperimentConfig().override({"t": 7}).config_hash()
    with pytest.raises(ValueError, match=r"phase1.pause_s must be >= 0"):
        base.override({"pause_s": -1.0})
