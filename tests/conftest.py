import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared"


# the longest test files first, seconds in the suite at 1b23c9d (both workers busy, `--durations=0`
# summed per file): pytest-xdist's loadfile hands whole files out in collection order (`make test`
# passes --no-loadscope-reorder, else it orders them by their number of tests), so a long file
# collected late would run alone at the end while the other core idles
LONGEST_FIRST = (
    ("test_rerun_keys.py", 199), ("test_real.py", 181), ("test_generations.py", 164), ("test_descent.py", 126),
    ("test_clamps.py", 116), ("test_clamps_search.py", 114), ("test_faults.py", 113), ("test_matches.py", 110),
    ("test_pipeline.py", 66), ("test_remesh.py", 48), ("test_fuzz.py", 48), ("test_physics.py", 41),
    ("test_viewer.py", 39),
)


def pytest_collection_modifyitems(config, items):
    """The files of :data:`LONGEST_FIRST` first, in its order; the others after them, in
    their own order, and the tests of a file in theirs (the sort is stable)."""
    rank = {name: i for i, (name, _) in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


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
