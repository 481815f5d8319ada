"""The video's top-down orthographic camera and the projection its overlays use.

MuJoCo versions read ``model.vis.global_.fovy`` differently for an orthographic
camera: as the vertical extent in metres, or as an angle in degrees that, with
the camera's distance, sets that extent. Neither reading is assumed here. The
camera's ``fovy`` is fitted to the wanted extent by asking MuJoCo for the
frustum it builds (``mjv_updateCamera``), and the overlays (robot labels, the
framing test's expected pixels) project through that same frustum, so labels
land where the camera draws the bodies on every MuJoCo version.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

# The fitted frustum must give the wanted extent to this relative accuracy.
_FIT_RTOL = 1e-6


@dataclass(frozen=True)
class OrthoProjection:
    """World floor (x, y) to image pixels for a top-down orthographic camera.

    Attributes
    ----------
    eye_xy : (2,) the camera's position projected on the floor, m.
    right, up : (2,) the image's right and up directions on the floor (unit).
    px_per_m : image pixels per metre.
    width_px, height_px : the image size, pixels.
    centre_shift_px : horizontal shift of the frustum centre, pixels.
    """

    eye_xy: np.ndarray
    right: np.ndarray
    up: np.ndarray
    px_per_m: float
    width_px: int
    height_px: int
    centre_shift_px: float = 0.0

    def to_px(self, xy: np.ndarray) -> np.ndarray:
        """World (x, y), m, shape (..., 2) -> pixel (u, v), shape (k, 2); v grows downwards."""
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - self.eye_xy
        u = self.width_px / 2 + self.centre_shift_px + (d @ self.right) * self.px_per_m
        v = self.height_px / 2 - (d @ self.up) * self.px_per_m
        return np.column_stack([u, v])


def _frustum(model: mujoco.MjModel, data: mujoco.MjData, cam: mujoco.MjvCamera,
             scene: mujoco.MjvScene) -> mujoco.MjvGLCamera:
    mujoco.mjv_updateCamera(model, data, cam, scene)
    return scene.camera[0]


def _height_m(gl: mujoco.MjvGLCamera) -> float:
    return float(gl.frustum_top - gl.frustum_bottom)


def fit_overhead_camera(model: mujoco.MjModel, bounds: tuple[float, float, float, float],
                        margin_m: float, width_px: int, height_px: int,
                        ) -> tuple[mujoco.MjvCamera, OrthoProjection]:
    """A top-down orthographic free camera that shows the arena and a margin.

    Sets ``model.vis.global_.fovy`` (a visual-only setting) so that the frustum
    MuJoCo builds spans the arena plus ``margin_m`` on every side, the wider
    axis filling the image.

    Parameters
    ----------
    model : the model the camera renders (its ``vis.global_`` is changed).
    bounds : (xmin, xmax, ymin, ymax) of the arena's free floor, m.
    margin_m : extra floor shown outside the bounds on every side, m.
    width_px, height_px : the image the camera renders into, pixels.

    Returns
    -------
    The camera and the projection of floor points into its image.

    Raises
    ------
    RuntimeError
        When no ``fovy`` gives the wanted extent (a MuJoCo whose orthographic
        frustum does not grow with ``fovy``).
    """
    xmin, xmax, ymin, ymax = bounds
    aspect = width_px / height_px
    extent = max(ymax - ymin + 2 * margin_m, (xmax - xmin + 2 * margin_m) / aspect)
    model.vis.global_.ipd = 0.0  # no stereo eye offset in the image centre
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.orthographic = 1
    cam.lookat[:] = (0.5 * (xmin + xmax), 0.5 * (ymin + ymax), 0.0)
    cam.distance = 3.0 * extent
    cam.azimuth, cam.elevation = 90.0, -90.0  # image up = world +y
    data = mujoco.MjData(model)
    scene = mujoco.MjvScene(model, maxgeom=1)

    def height_at(fovy: float) -> float:
        model.vis.global_.fovy = fovy
        return _height_m(_frustum(model, data, cam, scene))

    # fovy as the extent itself first: the exact setting where MuJoCo reads it so.
    if abs(height_at(extent) - extent) > _FIT_RTOL * extent:
        # Otherwise bisect: the frustum grows with fovy on (0, 180) in either reading.
        lo, hi = 0.0, max(extent, 179.0)
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if height_at(mid) < extent:
                lo = mid
            else:
                hi = mid
            if hi - lo <= 1e-12 * hi:
                break
        if abs(height_at(hi) - extent) > _FIT_RTOL * extent:
            raise RuntimeError(f"cannot fit the overhead camera to {extent:.3f} m: MuJoCo "
                               f"{mujoco.__version__} gives a frustum of "
                               f"{height_at(hi):.3f} m at fovy {hi:.6g}")
    gl = _frustum(model, data, cam, scene)
    forward = np.asarray(gl.forward, dtype=float)
    up3 = np.asarray(gl.up, dtype=float)
    right3 = np.cross(forward, up3)
    px_per_m = height_px / _height_m(gl)
    projection = OrthoProjection(
        eye_xy=np.asarray(gl.pos, dtype=float)[:2].copy(),
        right=right3[:2] / np.linalg.norm(right3[:2]),
        up=up3[:2] / np.linalg.norm(up3[:2]),
        px_per_m=px_per_m, width_px=width_px, height_px=height_px,
        centre_shift_px=float(gl.frustum_center) * px_per_m)
    return cam, projection
