import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
SHARED = ROOT.parent / "shared"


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
    from pipeline import examples

    folder = tmp_path_factory.mktemp("plates")
    examples.write_family(folder)
    return folder
