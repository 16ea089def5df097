import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared"


# the files of the longest whole runs, started first: pytest-xdist hands out files in
# collection order, and a long file started last leaves the other core idle at the end
FIRST = ("test_real.py", "test_descent.py", "test_ray.py", "test_rerun_keys.py")


def pytest_collection_modifyitems(items):
    """The files of :data:`FIRST` first, in that order; the rest as collected."""
    def rank(item):
        name = item.path.name
        return FIRST.index(name) if name in FIRST else len(FIRST)

    items.sort(key=rank)          # stable: each file's tests keep their order


def pytest_configure(config):
    config.addinivalue_line("markers", "ray: runs on a real local Ray cluster (tests/test_ray.py); CI sets "
                                       "SMCOG_REQUIRE_RAY so that a cluster that cannot start fails, not skips")


@pytest.fixture(scope="session")
def shared():
    """../shared, or a skip (a failure when SMCOG_REQUIRE_SHARED is set, as in CI)."""
    if not (SHARED / "parts").is_dir():
        msg = f"{SHARED} is absent: tests on the shared parts need it beside the project"
        if os.environ.get("SMCOG_REQUIRE_SHARED"):
            pytest.fail(msg)
        pytest.skip(msg)
    return SHARED


@pytest.fixture(scope="session")
def example_family(tmp_path_factory):
    from pipeline.mesh import examples

    folder = tmp_path_factory.mktemp("plates")
    examples.write_family(folder)
    return folder


@pytest.fixture(scope="session")
def plates_run(example_family, tmp_path_factory):
    """A complete run of the example family (default config, beta 2e4), shared by the
    tests that read a run folder (the SQL session, the report)."""
    from pipeline import run
    from pipeline.core import config

    out = tmp_path_factory.mktemp("plates_run")
    cfg = config.load(ROOT / "configs" / "default.toml", ["quality.beta=20000"])
    run.run(example_family, out, cfg, log=lambda m: None)
    return out
