"""The config: one schema, the reference generated from it, the defaults that
configs/default.toml writes out, renamed keys refused with their new names, and a range
error for every key that names the key, the value and the limit."""
import pytest

from pipeline import run
from pipeline.core import config
from pipeline.core.errors import InputError

ROOT = run.Path(__file__).resolve().parent.parent


def test_docs_config_md_is_generated_from_the_schema():
    doc = (ROOT / "docs" / "config.md").read_text()
    assert doc == config.markdown(), "docs/config.md is stale: run `make docs` (python -m pipeline.core.config)"


def test_every_key_is_in_the_reference():
    doc = config.markdown()
    for key in config.SCHEMA:
        assert f"| `{key.name}` |" in doc, key.name


def test_default_toml_is_the_built_in_defaults():
    assert config.load(ROOT / "configs" / "default.toml") == config.load(None)


@pytest.mark.parametrize("old", sorted(config.RENAMED))
def test_a_renamed_key_is_refused_with_its_new_name(old, tmp_path):
    new = config.RENAMED[old]
    section, key = old.split(".")
    value = "true" if config.KEYS[new].kind == "bool" else "1"
    with pytest.raises(InputError, match=rf"--set {old}={value}: {old} is now {new}"):
        config.load(None, [f"{old}={value}"])
    path = tmp_path / "old.toml"
    path.write_text(f"[{section}]\n{key} = {value}\n")
    with pytest.raises(InputError, match=rf"{path}: {old} is now {new}"):
        config.load(path)


def test_the_old_join_mode_is_refused_with_its_new_name():
    with pytest.raises(InputError, match="matches.mode = 'cover': renamed 'bounded'"):
        config.load(None, ["matches.mode=cover"])
    assert config.load(None, ["matches.mode=bounded"])["matches"]["mode"] == "bounded"


NUMBERS = [k for k in config.SCHEMA if k.kind in ("int", "float") and (k.lo is not None or k.hi is not None)]


@pytest.mark.parametrize("key", NUMBERS, ids=lambda k: k.name)
def test_a_value_out_of_range_names_the_key_the_value_and_the_limit(key):
    if key.hi is not None:
        bad, limit = key.hi + 1, f"<= {key.hi}"
    else:
        bad, limit = key.lo - 1, f"{'>' if key.lo_open else '>='} {key.lo}"
    if key.name == "candidates.clamps":
        limit = f"from {key.lo} to {key.hi}"
    with pytest.raises(InputError) as e:
        config.load(None, [f"{key.name}={bad}"])
    assert key.name in str(e.value) and str(bad) in str(e.value) and limit in str(e.value), str(e.value)


@pytest.mark.parametrize("key", [k for k in config.SCHEMA if k.kind == "choice"], ids=lambda k: k.name)
def test_a_choice_names_every_allowed_value(key):
    with pytest.raises(InputError) as e:
        config.load(None, [f"{key.name}=nonsense"])
    assert all(repr(v) in str(e.value) for v in key.choices), str(e.value)


def test_every_stage_key_is_a_schema_key():
    for stage in run.STAGES:
        assert all(k in config.KEYS for k in stage.keys), stage.name
