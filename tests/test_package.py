"""The conventions a Python user expects: `pip install .` gives the package with its SQL,
its viewer and the `smcog` command, which lists its subcommands and says its version,
also from outside the checkout."""
import subprocess
import sys

import pytest

from pipeline import __version__, cli, run

ROOT = run.Path(__file__).resolve().parent.parent
COMMANDS = {"run": "design a common gripper", "sql": "read-only SQL", "nightly": "every family folder",
            "example": "example family"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """`pip install .` (no dependencies: the venv has them; no build isolation: offline) into a folder."""
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                           "--target", str(target), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return target


def _smcog(installed, *args, cwd):
    return subprocess.run([sys.executable, str(installed / "bin" / "smcog"), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(installed), "PATH": "/usr/bin:/bin"})


def test_pip_install_gives_the_package_its_sql_and_its_viewer(installed):
    package = installed / "pipeline"
    assert sorted(p.name for p in (package / "sql" / "match").glob("*.sql")) == \
        sorted(p.name for p in (ROOT / "sql" / "match").glob("*.sql"))
    assert (package / "sql" / "cover" / "02_cover.sql").exists()
    assert (package / "output" / "viewer.js").exists() and (package / "output" / "vendor" / "three-LICENSE").exists()


def test_the_installed_smcog_command_runs_outside_the_checkout(installed, tmp_path):
    proc = _smcog(installed, "--version", cwd=tmp_path)
    assert proc.returncode == 0 and proc.stdout.strip() == f"smcog {__version__}", proc.stderr
    code = "from pipeline.core import sql; print(sql.SQL_DIR); print(len(sql.text('match/00_macros')))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(installed)})
    where, size = proc.stdout.split()
    assert run.Path(where) == installed / "pipeline" / "sql" and int(size) > 1000


def test_help_lists_every_subcommand_with_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0
    for name, words in COMMANDS.items():
        line = next(ln for ln in out.splitlines() if ln.strip().startswith(name + " "))
        assert words in line, line
    assert "exit status:" in out and "  3  the run completed but no one grasp serves every part" in out


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"smcog {__version__}"


def test_python_m_pipeline_is_the_same_command():
    proc = subprocess.run([sys.executable, "-m", "pipeline", "--version"], cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == f"smcog {__version__}"


def test_the_readme_exit_codes_are_the_clis():
    assert cli.exit_table(cli.EXIT) in (ROOT / "README.md").read_text()
