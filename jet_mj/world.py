"""The physical world: MJCF composition, name and id resolution, state accessors.

:meth:`World.from_scenario` composes ``models/arena/arena.xml`` with the
scenario's box obstacles, ``n`` copies of ``models/diff_drive/robot.xml`` and
``m`` copies of ``models/target/robot.xml`` with :mod:`dm_control.mjcf`, compiles
the result once into a :class:`mujoco.MjModel` and resolves every id and
address once. Everything after that is array indexing into ``data``.

Names in the compiled model carry the copy's prefix: ``robot0/chassis``,
``robot1/left_motor``, ``target0/body`` and so on. Each robot hangs under its
attachment frame ``robot<i>/``, a massless body whose freejoint (also named
``robot<i>/``) is the robot's pose: its origin lies on the ground under the
axle centre, its x axis points forward.

Conventions
-----------
* Planar poses are (x m, y m, yaw rad), yaw counter-clockwise from world +x,
  wrapped to (-pi, pi].
* Wheel commands and speeds are (left, right) in rad/s, positive driving the
  robot forward.
* OI positions and velocities are world (x, y) in m and m/s.
* Geom groups: 2 visual, 3 collision (the floor is one group-0 geom). For
  ``mj_ray`` against the physical shapes pass ``geomgroup`` with only group 3
  set, or exclude nothing: visual and collision shapes coincide.

Only this module, :mod:`jet_mj.sensing.camera` and :mod:`jet_mj.record.video`
import MuJoCo.
"""

from __future__ import annotations

import math
from pathlib import Path

from jet_mj.gl_backend import choose_gl_backend

# Headless, dm_control's import would try GLFW first and warn on every process
# (a sweep's workers too); a backend that works here is picked before it is imported.
choose_gl_backend(strict=False)

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

from jet_mj.paths import models_dir  # noqa: E402
from jet_mj.scenario import ArenaConfig, Obstacle, Scenario, ScenarioError  # noqa: E402

# Chassis shell colour of every robot: one neutral grey, so that on video no
# robot's colour reads as a role (the video and Rerun fill a robot's field of
# view and plan with its role's colour, jet_mj.record.ROLE_COLOURS, and label
# it rK); no reds or yellows either, the colours of OIs and tracks.
_CHASSIS_COLOUR = (0.55, 0.55, 0.58)

# Geometry tolerance when checking the scenario against the robot model, m.
_GEOMETRY_TOL_M = 1e-9
# Room the overhead camera leaves around the walls, m.
_OVERHEAD_MARGIN_M = 0.25


def _model_paths() -> tuple[Path, Path, Path]:
    root = models_dir()
    return (root / "arena" / "arena.xml", root / "diff_drive" / "robot.xml",
            root / "target" / "robot.xml")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


def _yaw_quat(yaw_rad: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions of rotations by ``yaw_rad`` about world z, shape (k, 4)."""
    half = 0.5 * np.asarray(yaw_rad, dtype=float)
    z = np.zeros_like(half)
    return np.stack([np.cos(half), z, z, np.sin(half)], axis=-1)


def _quat_yaw(quat: np.ndarray) -> np.ndarray:
    """Yaw (rad) of (w, x, y, z) quaternions, shape (k, 4) -> (k,): heading of the body x axis."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# ---------------------------------------------------------------------------
# Composition
# ---------------------------------------------------------------------------


FLOOR_GRID_SPACING_M = 1.0  # rendering only (see _shape_arena)


def _shape_arena(arena: mjcf.RootElement, cfg: ArenaConfig) -> None:
    """Move and resize the four walls, the floor and the overhead camera to ``cfg``."""
    hx, hy = cfg.size_m[0] / 2.0, cfg.size_m[1] / 2.0
    t, h = cfg.wall_thickness_m, cfg.wall_height_m
    # The x walls span the corners, the y walls fit between them.
    walls = {
        "wall_px": ((hx + t / 2, 0.0, h / 2), (t / 2, hy + t, h / 2)),
        "wall_nx": ((-hx - t / 2, 0.0, h / 2), (t / 2, hy + t, h / 2)),
        "wall_py": ((0.0, hy + t / 2, h / 2), (hx, t / 2, h / 2)),
        "wall_ny": ((0.0, -hy - t / 2, h / 2), (hx, t / 2, h / 2)),
    }
    for name, (pos, size) in walls.items():
        for geom_name in (name, f"{name}_visual"):
            geom = arena.find("geom", geom_name)
            geom.pos, geom.size = pos, size
    # Plane size only sets the rendered extent; its collision is infinite. The
    # third entry is the rendered grid spacing: at 0.05 m the floor was 80,000 quads,
    # half of every video frame's time on llvmpipe; at 1 m (one checker square) the
    # frames are the same pixels under the arena's directional light and headlight.
    arena.find("geom", "floor").size = (hx + t + 1.0, hy + t + 1.0, FLOOR_GRID_SPACING_M)
    cam = arena.find("camera", "overhead")
    half_fov = math.radians(float(cam.fovy)) / 2.0
    # Vertical fov bounds both axes for any image aspect >= 1.
    cam.pos = (0.0, 0.0, (max(hx, hy) + t + _OVERHEAD_MARGIN_M) / math.tan(half_fov))


def _add_obstacles(arena: mjcf.RootElement, obstacles: tuple[Obstacle, ...],
                   height_m: float) -> None:
    """Add one collision and one visual box per obstacle, as tall as the walls."""
    collision = arena.find("default", "collision")
    visual = arena.find("default", "visual")
    for k, obs in enumerate(obstacles):
        pos = (obs.center_m[0], obs.center_m[1], height_m / 2)
        size = (obs.half_size_m[0], obs.half_size_m[1], height_m / 2)
        arena.worldbody.add("geom", name=f"obstacle{k}", dclass=collision, type="box",
                            pos=pos, size=size)
        arena.worldbody.add("geom", name=f"obstacle{k}_visual", dclass=visual, type="box",
                            pos=pos, size=size, material="obstacle")


def compose(scenario: Scenario) -> mjcf.RootElement:
    """Build the world's MJCF: arena, obstacles, robots ``robot<i>/``, OIs ``target<j>/``.

    Parameters
    ----------
    scenario : the episode's configuration; uses ``arena``, ``obstacles``,
        ``robots`` (count, ``max_wheel_speed_rad_s``), ``targets`` (count,
        ``radius_m``, ``max_speed_m_s``, ``solid``) and ``physics.sim_dt_s``.

    Returns
    -------
    The composed dm_control root element (not yet compiled).
    """
    arena_xml, robot_xml, target_xml = _model_paths()
    arena = mjcf.from_path(str(arena_xml))
    arena.option.timestep = scenario.physics.sim_dt_s
    _shape_arena(arena, scenario.arena)
    _add_obstacles(arena, scenario.obstacles, scenario.arena.wall_height_m)

    w_max = scenario.robots.max_wheel_speed_rad_s
    robot_bodies, target_bodies = [], []
    for i in range(scenario.robots.count):
        robot = mjcf.from_path(str(robot_xml))
        robot_bodies += robot.find_all("body")
        robot.model = f"robot{i}"
        for act in robot.find_all("actuator"):
            act.ctrlrange = (-w_max, w_max)
        robot.find("material", "shell").rgba = (*_CHASSIS_COLOUR, 1.0)
        frame = arena.attach(robot)
        frame.add("freejoint")

    radius = scenario.targets.radius_m
    v_max = scenario.targets.max_speed_m_s
    for j in range(scenario.targets.count):
        target = mjcf.from_path(str(target_xml))
        target.model = f"target{j}"
        for name in ("collision", "visual"):
            geom = target.find("geom", name)
            geom.size = (radius, geom.size[1])
        cap = target.find("geom", "cap_visual")
        cap.size = (2.0 * radius / 3.0, cap.size[1])
        for act in target.find_all("actuator"):
            act.ctrlrange = (-v_max, v_max)
        target_bodies += target.find_all("body")
        arena.attach(target)
    if not scenario.targets.solid:
        # Excluded pairs rather than new contact bits: OIs must still meet the walls,
        # obstacles and each other, and robots everything but the OIs.
        for rb in robot_bodies:
            for tb in target_bodies:
                arena.contact.add("exclude", body1=rb, body2=tb)
    return arena


# ---------------------------------------------------------------------------
# World
# ---------------------------------------------------------------------------


class World:
    """A compiled MuJoCo world with every id resolved once.

    Build it with :meth:`from_scenario`. Arrays of ids are read-only.

    Attributes
    ----------
    model, data : the MuJoCo model and data.
    mjcf_model : the composed dm_control root element the model was compiled from.
    scenario : the scenario it was built from.
    n_robots, n_targets : team size ``n`` and number of OIs ``m``.
    sim_dt_s : MuJoCo time step, s (``scenario.physics.sim_dt_s``).
    max_wheel_speed_rad_s : wheel command limit (the actuators' ctrlrange), rad/s.
    max_target_speed_m_s : per-axis OI command limit (their ctrlrange), m/s.
    lens_site_ids : (n,) site ``robot<i>/lens`` at each camera's optical centre.
    camera_ids : (n,) camera ``robot<i>/camera``, looking along the chassis +x.
    chassis_body_ids : (n,) body ``robot<i>/chassis``, the body holding the camera
        (pass as ``bodyexclude`` to ``mj_ray`` from the lens).
    robot_root_body_ids : (n,) attachment frames ``robot<i>/`` carrying the freejoints.
    robot_geom_ids : per robot, the ids of all its geoms (visual and collision).
    robot_qpos_adr, robot_qvel_adr : (n,) first qpos / dof address of each freejoint.
    wheel_actuator_ids : (n, 2) left, right motor actuator ids.
    wheel_actuator_ctrlrange : (n, 2, 2) their (low, high) wheel-speed limits, rad/s.
    wheel_sensor_adr : (n, 2) sensordata addresses of ``left_wheel_vel``, ``right_wheel_vel``.
    target_body_ids : (m,) body ``target<j>/body``.
    target_geom_ids : (m, k) all geoms of each OI (collision first, then visual).
    target_qpos_adr, target_qvel_adr : (m, 2) addresses of the x and y slide joints.
    target_actuator_ids : (m, 2) the x and y velocity actuators.
    target_actuator_ctrlrange : (m, 2, 2) their (low, high) velocity limits, m/s.
    overhead_camera_id : the arena camera ``overhead``.
    """

    def __init__(self, *, scenario: Scenario, mjcf_model: mjcf.RootElement,
                 model: mujoco.MjModel) -> None:
        self.scenario = scenario
        self.mjcf_model = mjcf_model
        self.model = model
        self.data = mujoco.MjData(model)
        self.n_robots = scenario.robots.count
        self.n_targets = scenario.targets.count
        self.sim_dt_s = float(model.opt.timestep)
        self._resolve()
        self._check_robot_geometry()
        # OI joint positions are displacements from the body's world position at qpos0.
        mujoco.mj_kinematics(model, self.data)
        self._target_origin_xy = _readonly(
            self.data.xpos[self.target_body_ids, :2].reshape(self.n_targets, 2).copy())

    # -- construction -----------------------------------------------------

    @classmethod
    def from_scenario(cls, scenario: Scenario, robot_poses: np.ndarray,
                      target_states: np.ndarray) -> World:
        """Compose, compile and place everything, then run ``mj_forward``.

        Parameters
        ----------
        scenario : the episode's configuration.
        robot_poses : (n, 3) start poses (x m, y m, yaw rad), ``n = robots.count``.
        target_states : (m, 4) OI start states (px m, py m, vx m/s, vy m/s),
            ``m = targets.count``; the start velocity is also the first command.

        Returns
        -------
        The world at time 0 with kinematics computed.

        Raises
        ------
        ValueError
            If an array has the wrong shape, is not finite or puts something outside
            the arena, or if the scenario's wheel radius, track width or footprint
            disagree with ``models/diff_drive/robot.xml``.
        """
        root = compose(scenario)
        model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
        world = cls(scenario=scenario, mjcf_model=root, model=model)
        world.reset(robot_poses, target_states)
        return world

    def _resolve(self) -> None:
        m = self.model

        def ids(kind: mujoco.mjtObj, names: list[str]) -> np.ndarray:
            out = np.array([mujoco.mj_name2id(m, kind, name) for name in names], dtype=int)
            missing = [name for name, i in zip(names, out, strict=True) if i < 0]
            if missing:
                raise RuntimeError(f"composed model lacks {kind.name} {missing}")
            return out

        body, act, site, cam, sensor = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                        mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_CAMERA,
                                        mujoco.mjtObj.mjOBJ_SENSOR)
        joint = mujoco.mjtObj.mjOBJ_JOINT
        robots = [f"robot{i}/" for i in range(self.n_robots)]
        targets = [f"target{j}/" for j in range(self.n_targets)]

        self.robot_root_body_ids = _readonly(ids(body, robots))
        free = m.body_jntadr[self.robot_root_body_ids]
        if np.any(m.jnt_type[free] != mujoco.mjtJoint.mjJNT_FREE):
            raise RuntimeError("robot attachment frames must carry a freejoint")
        self.robot_qpos_adr = _readonly(m.jnt_qposadr[free])
        self.robot_qvel_adr = _readonly(m.jnt_dofadr[free])
        self.chassis_body_ids = _readonly(ids(body, [p + "chassis" for p in robots]))
        self.lens_site_ids = _readonly(ids(site, [p + "lens" for p in robots]))
        self.camera_ids = _readonly(ids(cam, [p + "camera" for p in robots]))
        self.wheel_actuator_ids = _readonly(np.stack(
            [ids(act, [p + "left_motor" for p in robots]),
             ids(act, [p + "right_motor" for p in robots])], axis=-1).reshape(-1, 2))
        sensors = np.stack([ids(sensor, [p + "left_wheel_vel" for p in robots]),
                            ids(sensor, [p + "right_wheel_vel" for p in robots])],
                           axis=-1).reshape(-1, 2)
        self.wheel_sensor_adr = _readonly(m.sensor_adr[sensors])
        geom_root = m.body_rootid[m.geom_bodyid]
        self.robot_geom_ids = [_readonly(np.flatnonzero(geom_root == r))
                               for r in self.robot_root_body_ids]
        self.wheel_actuator_ctrlrange = _readonly(
            m.actuator_ctrlrange[self.wheel_actuator_ids].copy())
        self.max_wheel_speed_rad_s = self.scenario.robots.max_wheel_speed_rad_s

        self.target_body_ids = _readonly(ids(body, [p + "body" for p in targets]))
        tj = np.stack([ids(joint, [p + "x" for p in targets]),
                       ids(joint, [p + "y" for p in targets])], axis=-1).reshape(-1, 2)
        self.target_qpos_adr = _readonly(m.jnt_qposadr[tj])
        self.target_qvel_adr = _readonly(m.jnt_dofadr[tj])
        self.target_actuator_ids = _readonly(np.stack(
            [ids(act, [p + "vx" for p in targets]), ids(act, [p + "vy" for p in targets])],
            axis=-1).reshape(-1, 2))
        # Collision geom first: it is the one that takes part in contacts.
        per_target = []
        for b in self.target_body_ids:
            g = np.flatnonzero(m.geom_bodyid == b)
            per_target.append(g[np.argsort(m.geom_group[g] != 3, kind="stable")])
        self.target_geom_ids = _readonly(
            np.array(per_target, dtype=int) if per_target else np.zeros((0, 0), dtype=int))
        self.target_actuator_ctrlrange = _readonly(
            m.actuator_ctrlrange[self.target_actuator_ids].copy())
        self.max_target_speed_m_s = self.scenario.targets.max_speed_m_s

        self.overhead_camera_id = int(ids(cam, ["overhead"])[0])

        # Who owns each geom: robot i -> i, OI j -> n + j, anything else -> -1.
        owner = np.full(m.ngeom, -1, dtype=int)
        for i, g in enumerate(self.robot_geom_ids):
            owner[g] = i
        for j, g in enumerate(self.target_geom_ids):
            owner[g] = len(self.robot_geom_ids) + j
        self._geom_owner = _readonly(owner)

    def _check_robot_geometry(self) -> None:
        """The planner's kinematics (scenario) must be the physics' (robot.xml).

        A mismatch is a scenario error (exit code 2 on the command line).
        """
        if self.n_robots == 0:
            return
        m, cfg = self.model, self.scenario.robots
        name = mujoco.mjtObj.mjOBJ_GEOM
        left = mujoco.mj_name2id(m, name, "robot0/left_tyre")
        chassis = mujoco.mj_name2id(m, name, "robot0/chassis_collision")
        wheel_radius = float(m.geom_size[left, 0])
        wheel_bodies = m.geom_bodyid[[left, mujoco.mj_name2id(m, name, "robot0/right_tyre")]]
        track = float(m.body_pos[wheel_bodies[0], 1] - m.body_pos[wheel_bodies[1], 1])
        # The footprint disc is what the scenario calls the bounding radius.
        footprint = max(float(m.geom_size[chassis, 0]),
                        float(np.max(np.abs(m.body_pos[wheel_bodies, 1]))) + wheel_radius)
        if abs(wheel_radius - cfg.wheel_radius_m) > _GEOMETRY_TOL_M:
            raise ScenarioError(f"robots.wheel_radius_m = {cfg.wheel_radius_m!r}: the diff_drive "
                             f"model's wheel radius is {wheel_radius} m")
        if abs(track - cfg.track_width_m) > _GEOMETRY_TOL_M:
            raise ScenarioError(f"robots.track_width_m = {cfg.track_width_m!r}: the diff_drive "
                             f"model's track width is {track} m")
        if footprint > cfg.footprint_radius_m + _GEOMETRY_TOL_M:
            raise ScenarioError(f"robots.footprint_radius_m = {cfg.footprint_radius_m!r}: the "
                             f"diff_drive model needs at least {footprint} m")

    def reset(self, robot_poses: np.ndarray, target_states: np.ndarray) -> None:
        """Reset time and state, place robots and OIs, zero the wheel commands, ``mj_forward``.

        Parameters
        ----------
        robot_poses : (n, 3) poses (x m, y m, yaw rad).
        target_states : (m, 4) states (px m, py m, vx m/s, vy m/s); the velocity
            is also written as the OI's first velocity command.
        """
        poses = self._checked(robot_poses, (self.n_robots, 3), "robot_poses")
        states = self._checked(target_states, (self.n_targets, 4), "target_states")
        arena = self.scenario.arena
        for what, xy in (("robot_poses", poses[:, :2]), ("target_states", states[:, :2])):
            outside = ~arena.contains(xy)
            if np.any(outside):
                k = int(np.flatnonzero(outside)[0])
                raise ValueError(f"{what}[{k}] = {xy[k].tolist()}: outside the arena "
                                 f"bounds {arena.bounds}")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        adr = self.robot_qpos_adr[:, None]
        # Frame origin on the ground (z = 0): wheels and caster just touch the floor.
        d.qpos[adr + np.arange(3)] = np.column_stack([poses[:, :2], np.zeros(self.n_robots)])
        d.qpos[adr + np.arange(3, 7)] = _yaw_quat(poses[:, 2])
        d.qpos[self.target_qpos_adr] = states[:, :2] - self._target_origin_xy
        d.qvel[self.target_qvel_adr] = states[:, 2:]
        self.set_target_velocity_commands(states[:, 2:])
        mujoco.mj_forward(m, d)

    @staticmethod
    def _checked(a: np.ndarray, shape: tuple[int, int], what: str) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        if a.shape != shape:
            raise ValueError(f"{what} has shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{what} must be finite")
        return a

    # -- state ------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    def robot_poses(self) -> np.ndarray:
        """Planar robot poses from the freejoints.

        Returns
        -------
        (n, 3) array of (x m, y m, yaw rad), yaw in (-pi, pi].
        """
        q = self.data.qpos
        adr = self.robot_qpos_adr[:, None]
        xy = q[adr + np.arange(2)]
        yaw = _quat_yaw(q[adr + np.arange(3, 7)])
        return np.column_stack([xy, yaw])

    def robot_body_velocities(self) -> np.ndarray:
        """Forward speed and yaw rate of each robot.

        Returns
        -------
        (n, 2) array of (forward speed m/s along the heading, yaw rate rad/s
        about world z).
        """
        q, v = self.data.qpos, self.data.qvel
        quat = q[self.robot_qpos_adr[:, None] + np.arange(3, 7)]
        dof = self.robot_qvel_adr[:, None]
        lin = v[dof + np.arange(3)]  # freejoint: linear velocity in the world frame
        ang = v[dof + np.arange(3, 6)]  # angular velocity in the body frame
        yaw = _quat_yaw(quat)
        forward = lin[:, 0] * np.cos(yaw) + lin[:, 1] * np.sin(yaw)
        w, x, y, z = quat.T
        # Third row of the body-to-world rotation: world-z part of the body-frame rate.
        r_z = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
                       axis=-1)
        yaw_rate = np.sum(r_z * ang, axis=-1)
        return np.column_stack([forward, yaw_rate])

    def wheel_speeds(self) -> np.ndarray:
        """Wheel rates from the ``jointvel`` sensors (odometry).

        Returns
        -------
        (n, 2) array of (left, right) wheel speeds, rad/s.
        """
        return self.data.sensordata[self.wheel_sensor_adr].copy()

    def target_positions(self) -> np.ndarray:
        """OI positions, (m, 2) world (x, y) in m."""
        return self.data.qpos[self.target_qpos_adr] + self._target_origin_xy

    def target_velocities(self) -> np.ndarray:
        """OI velocities, (m, 2) world (vx, vy) in m/s."""
        return self.data.qvel[self.target_qvel_adr].copy()

    # -- commands ---------------------------------------------------------

    def set_wheel_commands(self, wheel_speeds_rad_s: np.ndarray) -> None:
        """Set the wheel speed set-points, clipped to the actuators' ctrlrange.

        Parameters
        ----------
        wheel_speeds_rad_s : (n, 2) (left, right) wheel speeds, rad/s.
        """
        cmd = self._checked(wheel_speeds_rad_s, (self.n_robots, 2), "wheel_speeds_rad_s")
        lo, hi = self.wheel_actuator_ctrlrange[..., 0], self.wheel_actuator_ctrlrange[..., 1]
        self.data.ctrl[self.wheel_actuator_ids] = np.clip(cmd, lo, hi)

    def set_target_velocity_commands(self, velocities_m_s: np.ndarray) -> None:
        """Set the OI velocity set-points, each axis clipped to ``max_target_speed_m_s``.

        Parameters
        ----------
        velocities_m_s : (m, 2) world (vx, vy), m/s. The speed (norm) cap is the
            driver's job (:class:`jet_mj.targets.TargetDriver`).
        """
        cmd = self._checked(velocities_m_s, (self.n_targets, 2), "velocities_m_s")
        lo, hi = self.target_actuator_ctrlrange[..., 0], self.target_actuator_ctrlrange[..., 1]
        self.data.ctrl[self.target_actuator_ids] = np.clip(cmd, lo, hi)

    def place_target(self, j: int, state: np.ndarray) -> None:
        """Move OI ``j`` to ``state`` (px m, py m, vx m/s, vy m/s) at once (fault injection).

        The position may lie outside the arena (where extra OIs wait); the
        velocity is also written as its command. Runs ``mj_forward``.
        """
        st = np.asarray(state, dtype=float).reshape(4)
        if not np.all(np.isfinite(st)):
            raise ValueError(f"state {st.tolist()} must be finite")
        d = self.data
        d.qpos[self.target_qpos_adr[j]] = st[:2] - self._target_origin_xy[j]
        d.qvel[self.target_qvel_adr[j]] = st[2:]
        lo, hi = self.target_actuator_ctrlrange[j, :, 0], self.target_actuator_ctrlrange[j, :, 1]
        d.ctrl[self.target_actuator_ids[j]] = np.clip(st[2:], lo, hi)
        mujoco.mj_forward(self.model, d)

    def set_target_speed_limit(self, j: int, max_speed_m_s: float) -> None:
        """Set OI ``j``'s per-axis velocity command limit, m/s (a ``target_burst``)."""
        if not (math.isfinite(max_speed_m_s) and max_speed_m_s > 0):
            raise ValueError(f"max_speed_m_s = {max_speed_m_s!r}: must be positive and finite")
        ids = self.target_actuator_ids[j]
        self.model.actuator_ctrlrange[ids] = (-max_speed_m_s, max_speed_m_s)
        ranges = self.target_actuator_ctrlrange.copy()
        ranges[j] = self.model.actuator_ctrlrange[ids]
        self.target_actuator_ctrlrange = _readonly(ranges)

    # -- stepping ---------------------------------------------------------

    def step(self, n_steps: int = 1) -> None:
        """Advance the physics by ``n_steps`` MuJoCo steps of ``sim_dt_s`` each."""
        if n_steps < 0:
            raise ValueError(f"n_steps = {n_steps}: must be >= 0")
        if n_steps:
            mujoco.mj_step(self.model, self.data, nstep=int(n_steps))

    def forward(self) -> None:
        """Run ``mj_forward`` so kinematics (``xpos``, ``site_xpos``...) match ``qpos``.

        ``mj_step`` leaves them one step behind; call this before ``mj_ray``.
        """
        mujoco.mj_forward(self.model, self.data)

    def body_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Which robots touch an OI, and which touch another robot, right now.

        Returns
        -------
        (n,) bool robot-OI and (n,) bool robot-robot, from the active contacts.
        """
        n = self.n_robots
        touch_oi = np.zeros(n, dtype=bool)
        touch_robot = np.zeros(n, dtype=bool)
        ncon = int(self.data.ncon)
        if ncon:
            a = self._geom_owner[self.data.contact.geom1[:ncon]]
            b = self._geom_owner[self.data.contact.geom2[:ncon]]
            for x, y in ((a, b), (b, a)):
                robot = (x >= 0) & (x < n)
                touch_oi[x[robot & (y >= n)]] = True
                touch_robot[x[robot & (y >= 0) & (y < n) & (y != x)]] = True
        return touch_oi, touch_robot

    def warnings(self) -> dict[str, int]:
        """Nonzero MuJoCo warning counters since the last reset.

        Returns
        -------
        ``{mjtWarning name: count}``, e.g. ``{"mjWARN_BADQACC": 3}``; empty when clean.
        """
        n = int(mujoco.mjtWarning.mjNWARNING)
        return {mujoco.mjtWarning(i).name: int(self.data.warning[i].number)
                for i in range(n) if self.data.warning[i].number}
