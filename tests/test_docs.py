"""The README and docs/ say what the code does: a short README, every config key they
name is a key of the schema, every file they name exists, every link resolves, and the
README's examples run."""
import re
import subprocess
import sys

import pytest

from pipeline import cli, run
from pipeline.core import config

ROOT = run.Path(__file__).resolve().parent.parent
DOCS = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
SECTIONS = "|".join(config.DEFAULTS)
KEY = re.compile(rf"(?<![\w.])(?:{SECTIONS})\.[a-z_]+\b")
PATH = re.compile(r"(?<![\w/.])(?:pipeline|sql|bench|tests|jobs|configs|docs)/[\w./-]+\.(?:py|sql|toml|md|js)\b")
FILES = ("parquet", "json", "toml", "md", "py", "sql", "step", "glb", "html", "png")


def test_the_readme_is_short():
    assert len((ROOT / "README.md").read_text().splitlines()) <= 150


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_config_key_named_is_a_key(doc):
    text = doc.read_text()
    if doc.name == "config.md":
        text = text.split("## Renamed", 1)[0]        # the old names, refused with the new ones
    named = {m.group(0) for m in KEY.finditer(text)}
    unknown = sorted(k for k in named if k not in config.KEYS and k.split(".")[1] not in FILES)
    assert not unknown, f"{doc.name} names config keys that do not exist: {unknown}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_file_named_exists(doc):
    missing = sorted({m.group(0) for m in PATH.finditer(doc.read_text())
                      if not (ROOT / m.group(0)).exists() and "<" not in m.group(0)})
    assert not missing, f"{doc.name} names files that do not exist: {missing}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_link_resolves(doc):
    links = re.findall(r"\]\(([^)#]+\.md)(?:#[^)]*)?\)", doc.read_text())
    missing = sorted({ln for ln in links if not (doc.parent / ln).exists()})
    assert not missing, f"{doc.name} links to missing files: {missing}"


def test_the_readmes_python_example_runs(plates_run):
    line = next(ln for ln in (ROOT / "README.md").read_text().splitlines() if ln.startswith(".venv/bin/python -c"))
    code = re.search(r'-c "(.*)"', line).group(1).replace("runs/plates", str(plates_run))
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "clamp_load_n" in proc.stdout and "plate_hole" in proc.stdout


def test_the_readmes_run_examples_name_real_options():
    text = (ROOT / "README.md").read_text()
    for line in re.findall(r"^(?:smcog|\.venv/bin/python -m pipeline) run .*$", text, re.M):
        args = line.split(" run ", 1)[1].split()
        parsed = cli.parser().parse_args(["run", *args])
        config.load(None, parsed.overrides)
