"""The Rerun recording in the real viewer: a headless screenshot of a short episode.

``rerun --headless`` renders with wgpu on Vulkan; without a GPU that is Mesa's
lavapipe (``mesa-vulkan-drivers``, installed by ``scripts/bootstrap``). The test
skips only where no Vulkan driver is installed. It records 1 s of paper-multi,
opens it in the viewer at t = 0.5 s and checks that the screenshot is not blank,
that the arena view holds the belief heat map (its colours, from ``HEAT_LUT``)
and that every time-series panel names its unit.
"""

from __future__ import annotations

import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from jet_mj.cli import main
from jet_mj.record import HEAT_LUT
from jet_mj.record.rerun_screenshot import (
    WINDOW_SIZE,
    rerun_executable,
    screenshot,
    vulkan_available,
)

ARENA_VIEW = "arena, top-down (m)"
HEAT_ALPHA = 190 / 255  # the heat map's opacity in the recording

pytestmark = [
    pytest.mark.skipif(rerun_executable() is None,
                       reason="no `rerun` executable (part of rerun-sdk)"),
    pytest.mark.skipif(not vulkan_available(),
                       reason="no Vulkan driver for the Rerun viewer (Debian: "
                              "mesa-vulkan-drivers; scripts/bootstrap installs it)"),
]


@pytest.fixture(scope="module")
def shot(tmp_path_factory: pytest.TempPathFactory) -> tuple[object, Path]:
    out = tmp_path_factory.mktemp("rerun-view")
    assert main(["run", "paper-multi", "--duration", "1", "--out", str(out / "run"),
                 "--quiet"]) == 0
    result = screenshot(out / "run" / "recording.rrd", out / "viewer.png", time_s=0.5,
                        views={ARENA_VIEW: out / "arena.png"}, settle_s=2.0)
    return result, out


def _rgb(path: Path) -> np.ndarray:
    return np.asarray(iio.imread(path))[..., :3].astype(float)


def test_the_screenshot_is_not_blank(shot: tuple) -> None:
    result, _ = shot
    img = _rgb(result.path)
    assert img.shape[:2] == (WINDOW_SIZE[1], WINDOW_SIZE[0])
    assert img.std() > 20.0, "the viewer drew (nearly) one colour"


def _linear(srgb: np.ndarray) -> np.ndarray:
    c = np.asarray(srgb, dtype=float) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _srgb(linear: np.ndarray) -> np.ndarray:
    return 255.0 * np.where(linear <= 0.0031308, 12.92 * linear,
                            1.055 * linear ** (1 / 2.4) - 0.055)


def test_the_arena_view_holds_the_heat_map(shot: tuple) -> None:
    result, _ = shot
    img = _rgb(result.view_paths[ARENA_VIEW])
    assert min(img.shape[:2]) > 400
    # The view's background: a corner, outside the arena's padding.
    background = np.median(img[:8, :8].reshape(-1, 3), axis=0)
    # The warmer half of the colour scale as the viewer draws it: blended over the
    # background in linear light (then sRGB), which matches its pixels to about 2/255.
    lut = _srgb(HEAT_ALPHA * _linear(HEAT_LUT[128:]) + (1 - HEAT_ALPHA) * _linear(background))
    pixels = img.reshape(-1, 3)[::7]
    dist = np.min(np.linalg.norm(pixels[:, None, :] - lut[None], axis=-1), axis=1)
    share = float(np.mean(dist < 8.0))
    # paper-multi's prior is broad: at t = 0.5 s most of the arena is warm (about 55 %
    # of the view, the rest being the padding, the cold region around the robots and
    # the glyphs).
    assert share > 0.3, f"{share:.1%} of the arena view has heat-map colours"


def test_every_plot_panel_names_its_unit(shot: tuple) -> None:
    result, _ = shot
    views = set(result.views)
    assert {ARENA_VIEW, "legend and robot roles", "expected untracked OIs (count)",
            "belief GM components (count)", "planner compute time (ms)"} <= views
    plots = views - {ARENA_VIEW, "legend and robot roles"}
    assert all(re.search(r"\(.+\)$", v) or v.endswith("dimensionless values")
               for v in plots), sorted(plots)
