"""Simulated cameras: who sees which OI, and the noisy detections they return.

Every ``dt`` each robot's camera, from its *true* pose:

1. looks at each true OI and decides whether it is *visible*: within
   ``DetectionModel.range_m`` of the robot, inside the field of view
   ``DetectionModel.fov_rad`` about its heading, and with a clear line of
   sight from the lens;
2. *detects* a visible OI with probability ``DetectionModel.prob`` (the very
   object the planner uses, so the planner's belief about the sensor is what
   the sensor draws from, apart from what physics adds: occlusion, the hard
   range and field-of-view edges);
3. returns a noisy position relative to the robot, in the robot frame, from
   range-bearing noise whose range standard deviation grows with range.

Two visibility backends:

- ``ray`` (default): ``mj_ray`` from the lens site to the OI's centre after
  ``mj_kinematics``, excluding the robot's own chassis; visible if the first
  geom hit belongs to that OI.
- ``rendered``: a low-resolution segmentation render of the robot's own MJCF
  camera; visible if any pixel of the OI is seen (and the OI is in range).
  Only a forward camera can be rendered (a ring sensor has no single image).

Poisson false alarms (``clutter_rate`` per scan) are spread uniformly over the
field of view. Each detection carries its true source (``-1`` for clutter) for
the metrics only: estimation never reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from jet_mj.scenario import SensorConfig
from jet_mj.sensing.detector import DetectionModel
from jet_mj.sensing.field_of_view import in_field_of_view
from jet_mj.world import World

CLUTTER = -1


@dataclass(frozen=True, kw_only=True)
class NoiseModel:
    """Range-bearing measurement noise.

    The range standard deviation is ``range_std_m + range_std_per_m * r`` and the
    bearing standard deviation ``bearing_std_rad``.
    """

    range_std_m: float = 0.05
    range_std_per_m: float = 0.02
    bearing_std_rad: float = 0.02

    def __post_init__(self) -> None:
        for name in ("range_std_m", "range_std_per_m", "bearing_std_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} = {value!r}: must be a finite number >= 0")

    @classmethod
    def from_config(cls, sensor: SensorConfig) -> NoiseModel:
        """The noise of the scenario's ``[sensor]`` section."""
        return cls(range_std_m=sensor.noise_range_m, range_std_per_m=sensor.noise_range_per_m,
                   bearing_std_rad=sensor.noise_bearing_rad)

    def covariance(self, z_rel: np.ndarray) -> np.ndarray:
        """Robot-frame covariance (2, 2), m^2, of a measurement at ``z_rel`` (2,).

        Linearised range-bearing noise: ``R = J diag(s_r^2, s_b^2) J'`` with
        ``J = d(x, y) / d(r, b) = [[cos b, -r sin b], [sin b, r cos b]]``.
        """
        r = float(np.hypot(*z_rel))
        b = math.atan2(z_rel[1], z_rel[0])
        s_r = self.range_std_m + self.range_std_per_m * r
        # A floor keeps R positive definite for a measurement at the lens itself.
        r_eff = max(r, 1e-3)
        jac = np.array([[math.cos(b), -r_eff * math.sin(b)], [math.sin(b), r_eff * math.cos(b)]])
        cov = jac @ np.diag([s_r**2, self.bearing_std_rad**2]) @ jac.T
        return 0.5 * (cov + cov.T) + 1e-12 * np.eye(2)

    def sample(self, z_true: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of the robot-frame position ``z_true`` (2,)."""
        r = float(np.hypot(*z_true))
        b = math.atan2(z_true[1], z_true[0])
        r_noisy = r + (self.range_std_m + self.range_std_per_m * r) * rng.standard_normal()
        b_noisy = b + self.bearing_std_rad * rng.standard_normal()
        r_noisy = abs(r_noisy)
        return np.array([r_noisy * math.cos(b_noisy), r_noisy * math.sin(b_noisy)])


@dataclass(frozen=True, kw_only=True)
class Detection:
    """One detection by one robot.

    Attributes
    ----------
    robot : index of the robot that saw it.
    z_rel_m : (2,) measured position in the robot frame (x forward, y left), m.
    cov_rel_m2 : (2, 2) measurement covariance in the robot frame, m^2.
    source : index of the true OI, or ``CLUTTER``; for metrics only.
    """

    robot: int
    z_rel_m: np.ndarray
    cov_rel_m2: np.ndarray
    source: int


class Camera:
    """The simulated cameras of every robot in a :class:`World`.

    Parameters
    ----------
    world : the compiled world (true poses come from its physics).
    detector : the detection model shared with the planner.
    noise : measurement noise.
    clutter_rate : expected false alarms per robot per scan.
    backend : ``ray`` or ``rendered``.
    render_size : (width, height) of the segmentation render, pixels.
    """

    def __init__(self, world: World, detector: DetectionModel, noise: NoiseModel, *,
                 clutter_rate: float = 0.0, backend: str = "ray",
                 render_size: tuple[int, int] = (96, 48)) -> None:
        if backend not in ("ray", "rendered"):
            raise ValueError(f"backend = {backend!r}: must be 'ray' or 'rendered'")
        if not (math.isfinite(clutter_rate) and clutter_rate >= 0):
            raise ValueError(f"clutter_rate = {clutter_rate!r}: must be >= 0")
        self.world = world
        self.detector = detector
        self.noise = noise
        self.clutter_rate = float(clutter_rate)
        self.backend = backend
        self._geom_owner = np.full(world.model.ngeom, -1, dtype=int)
        # (m, k); with no OIs (m = 0) there is nothing to own (reshape(0, -1) would fail).
        for j, geoms in enumerate(np.asarray(world.target_geom_ids, dtype=int)
                                  .reshape(world.n_targets, -1) if world.n_targets else ()):
            self._geom_owner[geoms] = j
        self._renderer: mujoco.Renderer | None = None
        if backend == "rendered":
            if detector.fov_rad >= math.pi:
                raise ValueError(f"backend = 'rendered' needs a forward camera; fov_rad = "
                                 f"{detector.fov_rad:.3f} cannot be one image")
            width, height = render_size
            # Match the MJCF camera's horizontal field of view to the detector's.
            fovy = 2 * math.degrees(math.atan(math.tan(detector.fov_rad / 2) * height / width))
            world.model.cam_fovy[np.asarray(world.camera_ids)] = fovy
            self._renderer = mujoco.Renderer(world.model, height=height, width=width)
            self._renderer.enable_segmentation_rendering()
        self._geomid = np.zeros(1, dtype=np.int32)

    @classmethod
    def from_config(cls, world: World, sensor: SensorConfig,
                    backend: str = "ray") -> Camera:
        """Cameras with the scenario's ``[sensor]`` settings."""
        return cls(world, DetectionModel.from_config(sensor), NoiseModel.from_config(sensor),
                   clutter_rate=sensor.clutter_rate, backend=backend)

    def close(self) -> None:
        """Release the renderer, if any."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- visibility ---------------------------------------------------------

    def visible(self) -> np.ndarray:
        """(n, m) True where robot ``i`` can see OI ``j`` now (range, view, line of sight)."""
        w = self.world
        mujoco.mj_kinematics(w.model, w.data)
        poses = w.robot_poses()
        targets = w.target_positions()
        candidate = in_field_of_view(poses, targets, self.detector)
        if self.backend == "ray":
            return candidate & self._line_of_sight(candidate)
        return candidate & self._rendered_visibility()

    def _line_of_sight(self, candidate: np.ndarray) -> np.ndarray:
        w = self.world
        out = np.zeros_like(candidate)
        lens = w.data.site_xpos[np.asarray(w.lens_site_ids)]
        centres = w.data.xpos[np.asarray(w.target_body_ids)]
        for i, j in zip(*np.nonzero(candidate), strict=True):
            vec = centres[j] - lens[i]
            mujoco.mj_ray(w.model, w.data, lens[i], vec, None, 1,
                          int(w.chassis_body_ids[i]), self._geomid)
            hit = int(self._geomid[0])
            out[i, j] = hit >= 0 and self._geom_owner[hit] == j
        return out

    def _rendered_visibility(self) -> np.ndarray:
        w, r = self.world, self._renderer
        assert r is not None
        out = np.zeros((w.n_robots, w.n_targets), dtype=bool)
        for i in range(w.n_robots):
            r.update_scene(w.data, camera=int(w.camera_ids[i]))
            seg = r.render()
            ids = seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM]
            owners = self._geom_owner[ids[ids >= 0]]
            seen = np.unique(owners[owners >= 0])
            out[i, seen] = True
        return out

    # -- detections -----------------------------------------------------------

    def sense(self, rng: np.random.Generator) -> tuple[list[Detection], np.ndarray]:
        """Detections of this scan, and the (n, m) visibility they were drawn from.

        Each visible OI is detected with probability ``detector.prob`` at the
        true relative position; clutter is added per robot.
        """
        w = self.world
        visible = self.visible()
        poses = w.robot_poses()
        targets = w.target_positions()
        detections: list[Detection] = []
        for i in range(w.n_robots):
            c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
            rot_t = np.array([[c, s], [-s, c]])  # world -> robot frame
            p_detect = self.detector.prob(poses[i], targets) if w.n_targets else np.zeros(0)
            draws = rng.random(w.n_targets)
            for j in np.nonzero(visible[i] & (draws < p_detect))[0]:
                z_true = rot_t @ (targets[j] - poses[i, :2])
                z = self.noise.sample(z_true, rng)
                detections.append(Detection(robot=i, z_rel_m=z,
                                            cov_rel_m2=self.noise.covariance(z),
                                            source=int(j)))
            for z in self._clutter(rng):
                detections.append(Detection(robot=i, z_rel_m=z,
                                            cov_rel_m2=self.noise.covariance(z),
                                            source=CLUTTER))
        return detections, visible

    def _clutter(self, rng: np.random.Generator) -> list[np.ndarray]:
        if self.clutter_rate == 0.0:
            return []
        k = rng.poisson(self.clutter_rate)
        rng_m = self.detector.range_m if math.isfinite(self.detector.range_m) else 5.0
        r = rng_m * np.sqrt(rng.random(k))  # uniform over the sector's area
        b = (rng.random(k) - 0.5) * min(self.detector.fov_rad, 2 * math.pi)
        return [np.array([ri * math.cos(bi), ri * math.sin(bi)]) for ri, bi in
                zip(r, b, strict=True)]
