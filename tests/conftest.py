import gc
import os
from pathlib import Path

import pytest

# Warp compiles kernels into a cache; keep it in the checkout (git-ignored), not in the home folder.
os.environ.setdefault("WARP_CACHE_PATH", str(Path(__file__).resolve().parent.parent / ".warp_cache"))


def pytest_collection_modifyitems(items):
    """A test that asks for Chromium is a browser test, and a slow one (a browser takes seconds to
    start), whether or not its author marked it."""
    for item in items:
        if "chromium" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.browser)
            item.add_marker(pytest.mark.slow)


@pytest.fixture(autouse=True)
def collect_garbage_on_the_main_thread():
    """Drake's Meshcat must be destroyed on the thread that made it, or it aborts the process. A
    Meshcat in a reference cycle (diagram <-> Python systems) dies whenever the cyclic garbage
    collector runs, which may be in another thread (the two-view page's HTTP server), so each test
    collects its garbage here, on the main thread."""
    yield
    gc.collect()


@pytest.fixture
def chromium() -> str:
    """Path of headless Chromium for the browser tests. Skips where it is absent, but fails under
    CI (CI=true), where the browser test must run."""
    from browser import find_chromium

    path = find_chromium()
    if path is None:
        message = "install Debian's chromium: apt-get install chromium"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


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
