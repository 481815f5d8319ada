"""The video's overlays in the 3-D scene, drawn as MuJoCo user geoms.

Per robot, in its role's colour (:func:`jet_mj.record.role_colour`, grey for
a robot without a known role): the field of view (a translucent disc with its
rim, or a wedge), the planned path over what is left of the planning horizon
(a lighter tint) and the NBV goal (a flat diamond). Per track, in
:data:`jet_mj.record.TRACK_COLOUR`: its 3-sigma ellipse (a flat translucent
ellipsoid, outlined above the OIs) and its mean (a sphere above the OIs, so an
OI does not hide its track). A line from each robot to its assigned track;
this step's detections (white spheres, above the OIs).
"""

from __future__ import annotations

import math
from typing import Any

from jet_mj.gl_backend import choose_gl_backend

choose_gl_backend()  # a renderer: before MuJoCo is imported (it reads MUJOCO_GL once)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from jet_mj.record import (  # noqa: E402
    ASSIGNMENT_COLOUR,
    DETECTION_COLOUR,
    TRACK_COLOUR,
    ellipse_polylines,
    planned_paths,
    role_colour,
)
from jet_mj.record.raster import lighter  # noqa: E402
from jet_mj.record.snapshot import StepSnapshot  # noqa: E402
from jet_mj.scenario import Scenario  # noqa: E402
from jet_mj.sensing.detector import DetectionModel  # noqa: E402

_ABOVE_OIS_M = 0.47
"""Height of the track marks drawn over the OIs (their tops are at 0.45 m), m."""


def rot2(theta: float) -> np.ndarray:
    """Row-major 3x3 rotation about z by ``theta`` rad (a user geom's ``mat``)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])


def _rgba(rgb: tuple[int, int, int], alpha: float = 1.0) -> np.ndarray:
    return np.array([*(c / 255 for c in rgb), alpha], dtype=np.float32)


class SceneOverlays:
    """Adds a step's plans, beliefs and detections to a scene as user geoms.

    Parameters
    ----------
    scenario : the resolved scenario (sensor, planning horizon).
    height_px : frame height, pixels (sets the line width).
    plan_samples : points per drawn planned path.
    """

    def __init__(self, scenario: Scenario, height_px: int, plan_samples: int) -> None:
        self._detector = DetectionModel.from_config(scenario.sensor)
        self._horizon_s = scenario.planner.horizon_s
        self._line_px = max(1.5, height_px / 360)
        self._plan_samples = plan_samples
        phi = np.linspace(0.0, 2 * math.pi, 25)
        self._ring = np.column_stack([np.cos(phi), np.sin(phi)])  # FOV rim, unit radius

    def add(self, scene: mujoco.MjvScene, snap: StepSnapshot | None, poses: np.ndarray,
            t_s: float) -> None:
        """Append the overlays of ``snap`` at time ``t_s`` (robots at ``poses``) to ``scene``."""
        if snap is None:
            return
        eye = np.eye(3).ravel()
        zero = np.zeros(3)
        line_px = self._line_px

        def geom() -> Any:
            if scene.ngeom >= scene.maxgeom:
                return None
            g = scene.geoms[scene.ngeom]
            scene.ngeom += 1
            # mjv_initGeom leaves these as the buffer held them (uninitialised memory
            # at first); an objtype of mjOBJ_GEOM would change how mjr_render orders
            # the see-through geoms (by camera distance less the bounding radius).
            g.category = mujoco.mjtCatBit.mjCAT_DECOR.value
            g.objtype = mujoco.mjtObj.mjOBJ_UNKNOWN.value
            g.objid = g.segid = -1
            return g

        def line(a: np.ndarray, b: np.ndarray, rgba: np.ndarray, width: float = line_px) -> None:
            g = geom()
            if g is not None:
                mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, zero, zero, eye, rgba)
                mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width, a, b)

        def solid(kind: int, size: Any, pos: Any, mat: np.ndarray, rgba: np.ndarray) -> None:
            g = geom()
            if g is not None:
                mujoco.mjv_initGeom(g, kind, np.asarray(size, float), np.asarray(pos, float),
                                    mat, rgba)

        roles = tuple(snap.roles)
        # Fill by role only: a robot's identity is its label (rK), not a colour.
        colours = [_rgba(role_colour(roles[i] if i < len(roles) else ""))
                   for i in range(len(poses))]
        det = self._detector
        rng = det.range_m if math.isfinite(det.range_m) else 2.0
        z = 0.004
        # Fields of view, from the live (true) poses: the camera sees from there.
        for i, pose in enumerate(poses):
            rgba = colours[i].copy()
            if det.fov_rad >= 2 * math.pi - 1e-9:
                rgba[3] = 0.10
                solid(mujoco.mjtGeom.mjGEOM_CYLINDER, (rng, 0.001, 0.0), (*pose[:2], z), eye,
                      rgba)
                rim = colours[i].copy()
                rim[3] = 0.6
                pts = np.column_stack([pose[0] + rng * self._ring[:, 0],
                                       pose[1] + rng * self._ring[:, 1],
                                       np.full(len(self._ring), z)])
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    line(a, b, rim)
            else:
                rgba[3] = 0.8
                phi = pose[2] + np.linspace(-det.fov_rad / 2, det.fov_rad / 2, 13)
                pts = np.column_stack([pose[0] + rng * np.cos(phi), pose[1] + rng * np.sin(phi),
                                       np.full(13, z)])
                origin = np.array([pose[0], pose[1], z])
                line(origin, pts[0], rgba)
                line(origin, pts[-1], rgba)
                for a, b in zip(pts[:-1], pts[1:], strict=True):
                    line(a, b, rgba)
        # Planned paths over what is left of the horizon (sampled over [t, t + T]).
        # Lighter than the field of view they cross, and wider than its rim.
        paths = planned_paths(snap.references, t_s, self._horizon_s, self._plan_samples)
        for i, path in enumerate(paths[:len(colours)]):
            pts = np.column_stack([path, np.full(len(path), 2 * z)])
            rgba = _rgba(lighter(role_colour(roles[i] if i < len(roles) else ""), 0.45))
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                line(a, b, rgba, 2.0 * line_px)
        # NBV goals: flat diamonds.
        if snap.nbv_goals is not None and colours:
            for i, goal in enumerate(np.asarray(snap.nbv_goals, dtype=float).reshape(-1, 2)):
                solid(mujoco.mjtGeom.mjGEOM_BOX, (0.12, 0.12, 0.01), (*goal, 0.01),
                      rot2(math.pi / 4), colours[min(i, len(colours) - 1)])
        # Tracks: 3-sigma ellipses (flat ellipsoids on the floor, outlined above the OIs'
        # tops, which would hide them from overhead), their means (above the OIs too),
        # the assignment.
        yellow = _rgba(TRACK_COLOUR)
        ell = _rgba(TRACK_COLOUR, 0.35)
        means = {}
        if snap.tracks:
            tr_means = np.array([np.asarray(tr.mean, dtype=float)[:2] for tr in snap.tracks])
            tr_covs = np.array([np.asarray(tr.cov, dtype=float)[:2, :2] for tr in snap.tracks])
            outlines = ellipse_polylines(tr_means, tr_covs, n_sigma=3.0, n_points=25)
        for k, tr in enumerate(snap.tracks):
            lam, vec = np.linalg.eigh(tr_covs[k])
            half = 3.0 * np.sqrt(np.maximum(lam, 1e-8))
            ang = math.atan2(vec[1, 1], vec[0, 1])
            mean = tr_means[k]
            means[tr.id] = mean
            solid(mujoco.mjtGeom.mjGEOM_ELLIPSOID, (half[1], half[0], 0.005), (*mean, 0.006),
                  rot2(ang), ell)
            rim = np.column_stack([outlines[k], np.full(len(outlines[k]), _ABOVE_OIS_M)])
            for a, b in zip(rim[:-1], rim[1:], strict=True):
                line(a, b, yellow)
            solid(mujoco.mjtGeom.mjGEOM_SPHERE, (0.05, 0.05, 0.05), (*mean, _ABOVE_OIS_M), eye,
                  yellow)
        link = _rgba(ASSIGNMENT_COLOUR, 0.7)
        for r_i, tid in snap.assignment.items():
            if tid in means and r_i < len(poses):
                line(np.array([*poses[r_i, :2], 0.05]), np.array([*means[tid], 0.05]), link)
        det_rgba = _rgba(DETECTION_COLOUR)
        for d in snap.detections:
            solid(mujoco.mjtGeom.mjGEOM_SPHERE, (0.06, 0.06, 0.06),
                  (*d.xy_m, _ABOVE_OIS_M + 0.02), eye, det_rgba)


__all__ = ["SceneOverlays", "rot2"]
