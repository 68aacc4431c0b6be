"""Study specs: a field of the wrong type, a negative seed or too many seeds or cells fail at once, named."""

import pytest

from mirror_imitation.apps.study.spec import MAX_CELLS, MAX_SEEDS, StudySpec, parse_seeds


@pytest.mark.parametrize(
    "data, pattern",
    [
        ({"presets": 5}, r"study field 'presets' must be a preset name or a list of them.*got 5"),
        ({"presets": ["paper", 3]}, r"study field 'presets'"),
        ({"fixed": 3}, r"study field 'fixed' must be a table of knob = value.*got a whole number \(3\)"),
        ({"grid": [1, 2]}, r"study field 'grid' must be a table of knob = \[values\].*got a list"),
        ({"conditions": "blue"}, r"study field 'conditions' must be tables of overrides.*got a string"),
        ({"conditions": {"blue": 1}}, r"study field 'conditions' must be tables of overrides"),
        ({"name": 7}, r"study field 'name' must be a string, got 7"),
        ({"seeds": [-1]}, r"study field 'seeds': seeds must be whole numbers >= 0, got -1"),
        ({"seeds": -3}, r"study field 'seeds': seeds must be whole numbers >= 0, got -3"),
        ({"seeds": "0-100000000"}, rf"study field 'seeds'.*100000001 seeds; a study takes at most {MAX_SEEDS}"),
        ({"seeds": 1.5}, r"study field 'seeds': seeds must be 'A-B'"),
        ({"pinned": 3}, r"study field 'pinned' must be tables of one preset's overrides"),
        (
            {"presets": ["best"], "pinned": {"paper": {"t": 5}}},
            r"\[pinned.paper\] pins a preset the study does not run",
        ),
        ({"pinned": {"paper": 5}}, r"\[pinned.paper\] must be a table of knob = value"),
    ],
)
def test_a_bad_field_is_one_error_that_names_it(data: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        StudySpec.from_mapping(data)


def test_a_spec_that_is_no_table_is_refused() -> None:
    with pytest.raises(ValueError, match="a study spec is a table of keys"):
        StudySpec.from_mapping([1, 2])  # type: ignore[arg-type]


def test_too_many_cells_are_refused_before_any_is_made() -> None:
    grid = {"t": list(range(1, 101)), "d": [0.1 * i for i in range(1, 12)]}
    with pytest.raises(ValueError, match=rf"11000 cells .*at most {MAX_CELLS}"):
        StudySpec.from_mapping({"grid": grid, "seeds": "0-9"})
    spec = StudySpec.from_mapping({"presets": ["paper", "best"], "grid": {"t": [3, 5, 7]}, "seeds": "0-1"})
    assert spec.n_cells == 12 == len(spec.cells())


def test_seeds_keep_their_forms() -> None:
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4) and parse_seeds(7) == (7,) and parse_seeds("2, 5") == (2, 5)
    assert len(parse_seeds(f"0-{MAX_SEEDS - 1}")) == MAX_SEEDS


def test_a_pin_overrides_its_own_preset_only_and_the_grid_and_conditions_override_it() -> None:
    spec = StudySpec.from_mapping(
        {
            "presets": ["paper", "best"],
            "fixed": {"t": 7, "d": 0.3},
            "pinned": {"paper": {"t": 9}},
            "conditions": {"a": {}, "b": {"d": 0.4}},
        }
    )
    by = {(c.preset, c.condition): c.config for c in spec.cells()}
    assert by["paper", "a"].memory.t == 9 and by["best", "a"].memory.t == 7  # the pin over [fixed], its preset only
    assert by["paper", "b"].memory.d == 0.4  # a condition over the pin and [fixed]
    assert spec.to_dict()["pinned"] == {"paper": {"t": 9}}
    assert StudySpec.from_mapping(spec.to_dict()) == spec  # study.json round trip
    assert "pinned" not in StudySpec.from_mapping({"presets": ["paper"]}).to_dict()  # old study.json files unchanged
    with pytest.raises(ValueError, match=r"study cell \(preset paper, condition default"):
        StudySpec.from_mapping({"pinned": {"paper": {"t": -1}}}).cells()


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("", r"s\.toml is empty: a study file needs presets = \[\.\.\.\]"),
        ('name = "x"\n[fixed]\nt = 5\n', r"s\.toml says nothing to run: a study file needs presets"),
        ("a = " + "[" * 100_000, r"s\.toml is not a valid TOML study file \(nested too deeply"),
    ],
)
def test_a_study_file_that_says_nothing_to_run_is_refused(text: str, pattern: str, tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=pattern):
        StudySpec.from_file(path)


def test_a_pinned_or_fixed_value_the_grid_overrides_is_checked_too() -> None:
    for table in ({"pinned": {"paper": {"t": "two hundred"}}}, {"fixed": {"t": "two hundred"}}):
        spec = StudySpec.from_mapping({"presets": ["paper"], "grid": {"t": [5, 10]}, **table})
        where = r"\[pinned\.paper\]" if "pinned" in table else r"\[fixed\]"
        with pytest.raises(ValueError, match=rf"study {where} \(preset paper\): .*t.*two hundred"):
            spec.cells()
