"""Config validation: shipped configs are valid; bad ones name the key."""

import copy
import re

import pytest

from qdlib.config import PROJECT_ROOT, ConfigError, load, resolve_path, validate


@pytest.mark.parametrize("name", ["config.yaml", "test.yaml", "paper.yaml"])
def test_shipped_configs_are_valid(name):
    cfg = load(PROJECT_ROOT / "config" / name)
    assert {"model", "experimental"} <= set(cfg["designs"])


def test_the_arrays_config_holds_the_3x3_array_its_study_and_nothing_else():
    cfg = load(PROJECT_ROOT / "config" / "arrays.yaml")
    assert list(cfg["designs"]) == ["array3x3"]
    assert list(cfg["bo"]["studies"]) == ["array3x3"] and cfg["chains"] == {}
    assert cfg["bo"]["refine"]["basin"] == 1000.0  # no table row within a factor 2
    assert cfg["run"]["name"] == "arrays"


def test_defaults_are_filled_and_not_shared():
    a, b = validate({}), validate({})
    assert a["material"] == {"effective_mass": 0.06, "eps_r": 16.0, "carrier": "electron"}
    assert a["heterostructure"]["two_deg_depth_nm"] == 70.0
    a["heterostructure"]["layers"][0]["eps_r"] = 99.0
    assert b["heterostructure"]["layers"][0]["eps_r"] == 1.0
    model = validate({"designs": {"m": {"kind": "model"}}})["designs"]["m"]
    assert model["pitch_nm"] == 105.0 and "grid" not in model


@pytest.mark.parametrize(
    ("config", "key"),
    [
        ({"grid": {"spacing_nm": "5"}}, "grid.spacing_nm"),
        ({"grid": {"spacing_nm": -5}}, "grid.spacing_nm"),
        ({"designs": {"m": {"kind": "model", "pitch_nm": 0}}}, "designs.m.pitch_nm"),
        ({"designs": {"m": {"kind": "model", "pich_nm": 100}}}, "designs.m"),
        ({"designs": {"m": {"kind": "sketch"}}}, "designs.m.kind"),
        ({"designs": {"e": {"kind": "image", "image": "a.png"}}}, "designs.e"),
        ({"material": {"carrier": "positron"}}, "material.carrier"),
        ({"poison": {}}, "<top level>"),
        (
            {"heterostructure": {"layers": [{"name": "a", "thickness_nm": 1}]}},
            "heterostructure.layers.0",
        ),
    ],
)
def test_bad_configs_name_the_key(config, key):
    with pytest.raises(ConfigError, match=re.escape(f"config error at '{key}'")):
        validate(copy.deepcopy(config))


def test_svm_label_defaults_to_strict_and_each_config_keeps_its_own():
    assert load()["labels"]["label"] == "strict"
    assert load(PROJECT_ROOT / "config" / "test.yaml")["labels"]["label"] == "model"
    assert load(PROJECT_ROOT / "config" / "paper.yaml")["labels"]["label"] == "paper"
    with pytest.raises(ConfigError, match=r"config error at 'labels.label'"):
        validate({"labels": {"label": "loose"}})
    # The boolean it replaced is refused, the message naming its successor.
    with pytest.raises(ConfigError, match=r"'labels'.*'strict'.*allowed keys.*'label'"):
        validate({"labels": {"strict": True}})


def test_resolve_path_prefers_workdir_then_project(tmp_path):
    assert resolve_path("config/designs/experimental.png", workdir=tmp_path).is_file()
    (tmp_path / "mine.png").write_bytes(b"x")
    assert resolve_path("mine.png", workdir=tmp_path) == (tmp_path / "mine.png").resolve()
    with pytest.raises(FileNotFoundError, match=r"'nope\.png'"):
        resolve_path("nope.png", workdir=tmp_path)


@pytest.mark.parametrize(("text", "key", "fix"), [
    ("trainset:\n  n_samples: 1.5e3\n", "trainset.n_samples",
     "write a whole number without a decimal point or exponent (1500, not 1500.0)"),
    ("bo:\n  n_trials: 2.5\n", "bo.n_trials",
     "write a whole number without a decimal point or exponent"),
])
def test_a_whole_number_written_as_a_float_is_named_at_its_own_key(text, key, fix, tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as err:
        load(path)
    (line,) = [ln for ln in str(err.value).splitlines() if ln.startswith("config error")]
    assert line.startswith(f"config error at '{key}': ") and line.endswith(f"fix: {fix}")


def test_a_binary_file_is_named(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_bytes(b"\x7fELF\x02\x01\x01\x00\xd0\xe8\xff" * 20)
    with pytest.raises(ConfigError, match=rf"{path} is not a text file"):
        load(path)


def test_schema_errors_quote_one_sentence_of_the_key_description(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("bo:\n  refine: 3\n  pitch_method: sideways\n  storage: 4\n")
    with pytest.raises(ConfigError) as err:
        load(path)
    lines = [ln for ln in str(err.value).splitlines() if ln.startswith("config error")]
    assert lines and all(len(ln) <= 400 for ln in lines), [len(ln) for ln in lines]
