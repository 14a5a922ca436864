"""The headless-Chromium screenshot helper really shows a Meshcat scene (not a blank page)."""


import browser
import numpy as np
import pytest
from PIL import Image


@pytest.mark.slow
@pytest.mark.browser
def test_screenshot_shows_red_meshcat_box(tmp_path, chromium):
    from pydrake.geometry import Box, Meshcat, MeshcatParams, Rgba

    meshcat = Meshcat(MeshcatParams(host="localhost"))  # first free port from 7000
    for path in ("/Background", "/Grid", "/Axes"):  # flat white background: see image_stats
        meshcat.SetProperty(path, "visible", False)
    meshcat.SetObject("/box", Box(0.5, 0.5, 0.5), Rgba(1, 0, 0, 1))

    png = browser.screenshot(
        meshcat.web_url(), tmp_path / "box.png", width=640, height=480, wait_s=4.0
    )

    stats = browser.image_stats(png)
    assert (stats["width"], stats["height"]) == (640, 480)
    assert stats["background"] == (255, 255, 255), stats  # Meshcat drew (empty page is white too)
    assert stats["distinct_colours"] > 50, stats  # ...a rendered, shaded scene, not a flat page
    assert browser.region_fraction_differing(png, (0.4, 0.4, 0.6, 0.6)) > 0.1  # box in the middle
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    red = (rgb[..., 0] > 150) & (rgb[..., 1] < 80) & (rgb[..., 2] < 80)
    assert 0.002 < red.mean() < 0.5, red.mean()  # the box is there, and it is red
    ys, xs = np.nonzero(red)
    assert 0.3 < xs.mean() / 640 < 0.7 and 0.3 < ys.mean() / 480 < 0.7  # in the middle
