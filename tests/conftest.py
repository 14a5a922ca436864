import os
from pathlib import Path

import pytest

# Warp compiles kernels into a cache; keep it in the checkout (git-ignored), not in the home folder.
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))


# Drake is imported inside the fixtures, so the Warp kernel tests also run where Drake is absent
# (the GPU machine).
@pytest.fixture
def scenario():
    from teleop_drake.scenario import Scenario

    return Scenario()


@pytest.fixture(scope="session")
def settled_blocks_config1():
    from teleop_drake.diagram import make_blocks
    from teleop_drake.scenario import Scenario

    return make_blocks(Scenario(), "1")
