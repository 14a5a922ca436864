import os
from pathlib import Path

import pytest

# Warp compiles kernels into a cache; keep it inside the test session's temp area.
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))

from teleop_drake.scenario import Scenario  # noqa: E402


@pytest.fixture
def scenario() -> Scenario:
    return Scenario()


@pytest.fixture(scope="session")
def settled_blocks_config1():
    from teleop_drake.diagram import make_blocks

    return make_blocks(Scenario(), "1")
