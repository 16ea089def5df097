import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared"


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
