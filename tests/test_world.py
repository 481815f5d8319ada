"""World composition, id resolution, accessors and the robot's driving physics."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from scipy.stats import qmc

from jet_mj.scenario import (
    ArenaConfig,
    Obstacle,
    PhysicsConfig,
    RobotsConfig,
    Scenario,
    TargetsConfig,
)
from jet_mj.targets import TargetDriver
from jet_mj.world import World

R_WHEEL = 0.05
TRACK = 0.3


def _scenario(n: int = 5, m: int = 3, **robots) -> Scenario:
    return Scenario(
        robots=RobotsConfig(count=n, **robots),
        targets=TargetsConfig(count=m),
        obstacles=(Obstacle(center_m=(2.0, 0.5), half_size_m=(0.5, 0.3)),
                   Obstacle(center_m=(-3.0, 2.0), half_size_m=(0.3, 0.8))),
    )


def _poses(n: int) -> np.ndarray:
    return np.array([[-4.0 + 2.0 * i, -3.0, -2.0 + 0.9 * i] for i in range(n)])


def _states(m: int) -> np.ndarray:
    return np.array([[-2.0 + 2.0 * j, 3.0, 0.3, -0.2 + 0.1 * j] for j in range(m)])


@pytest.fixture(scope="module")
def world() -> World:
    return World.from_scenario(_scenario(), _poses(5), _states(3))


def _single(**robots) -> World:
    sc = Scenario(robots=RobotsConfig(count=1, **robots))
    return World.from_scenario(sc, np.array([[-4.5, -4.5, 0.0]]), np.zeros((0, 4)))


# ---------------------------------------------------------------------------
# Composition and ids
# ---------------------------------------------------------------------------


def test_counts_timestep_and_options(world: World) -> None:
    assert (world.n_robots, world.n_targets) == (5, 3)
    assert world.sim_dt_s == world.model.opt.timestep == 0.002
    assert world.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert world.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert world.time_s == 0.0
    sc = dataclasses.replace(_scenario(1, 0), physics=PhysicsConfig(sim_dt_s=0.001,
                                                                     control_dt_s=0.02))
    assert World.from_scenario(sc, _poses(1), np.zeros((0, 4))).model.opt.timestep == 0.001


def test_name_prefixes_and_ids(world: World) -> None:
    m = world.model
    for i in range(5):
        p = f"robot{i}/"
        assert m.body(int(world.chassis_body_ids[i])).name == p + "chassis"
        assert m.body(int(world.robot_root_body_ids[i])).name == p
        assert m.site(int(world.lens_site_ids[i])).name == p + "lens"
        assert m.camera(int(world.camera_ids[i])).name == p + "camera"
        assert m.site_bodyid[world.lens_site_ids[i]] == world.chassis_body_ids[i]
        assert m.cam_bodyid[world.camera_ids[i]] == world.chassis_body_ids[i]
        assert [m.actuator(int(a)).name for a in world.wheel_actuator_ids[i]] == [
            p + "left_motor", p + "right_motor"]
        names = [m.geom(int(g)).name for g in world.robot_geom_ids[i]]
        assert all(n.startswith(p) for n in names if n)
        assert {p + "left_tyre", p + "right_tyre", p + "chassis_collision"} <= set(names)
    for j in range(3):
        assert m.body(int(world.target_body_ids[j])).name == f"target{j}/body"
        assert m.geom(int(world.target_geom_ids[j, 0])).name == f"target{j}/collision"
        assert np.all(m.geom_bodyid[world.target_geom_ids[j]] == world.target_body_ids[j])
    assert m.camera(world.overhead_camera_id).name == "overhead"
    # Every robot geom is accounted for exactly once.
    all_robot = np.concatenate(world.robot_geom_ids)
    assert len(np.unique(all_robot)) == len(all_robot)
    root = m.body_rootid[m.geom_bodyid]
    assert set(all_robot) == set(np.flatnonzero(np.isin(root, world.robot_root_body_ids)))
    assert m.geom("obstacle1").size[1] == pytest.approx(0.8)


def test_ids_are_read_only(world: World) -> None:
    with pytest.raises(ValueError):
        world.chassis_body_ids[0] = 0


def test_accessor_shapes_and_initial_state(world: World) -> None:
    assert world.robot_poses().shape == (5, 3)
    assert world.robot_body_velocities().shape == (5, 2)
    assert world.wheel_speeds().shape == (5, 2)
    assert world.target_positions().shape == (3, 2)
    assert world.target_velocities().shape == (3, 2)
    assert world.lens_site_ids.shape == world.camera_ids.shape == (5,)
    assert world.chassis_body_ids.shape == (5,)
    assert len(world.robot_geom_ids) == 5
    assert world.target_body_ids.shape == (3,) and world.target_geom_ids.shape[0] == 3
    # The state is what from_scenario was given (yaw within (-pi, pi] already).
    np.testing.assert_allclose(world.robot_poses(), _poses(5), atol=1e-12)
    np.testing.assert_allclose(world.target_positions(), _states(3)[:, :2], atol=1e-12)
    np.testing.assert_allclose(world.target_velocities(), _states(3)[:, 2:], atol=1e-12)
    # mj_forward ran: the lens sites are where the poses put them (0.195 m ahead).
    pose = _poses(5)[2]
    lens = world.data.site_xpos[world.lens_site_ids[2]]
    np.testing.assert_allclose(lens[:2], pose[:2] + 0.195 * np.array([np.cos(pose[2]),
                                                                         np.sin(pose[2])]))


def test_overhead_camera_sees_the_walls(world: World) -> None:
    cam = world.overhead_camera_id
    half = world.model.cam_pos[cam, 2] * np.tan(np.radians(world.model.cam_fovy[cam]) / 2)
    assert half >= 6.0 + 0.1  # free floor plus wall thickness
    sc = Scenario(arena=ArenaConfig(size_m=(20.0, 8.0)))
    big = World.from_scenario(sc, np.array([[0.0, 0.0, 0.0]]), np.zeros((0, 4)))
    half = big.model.cam_pos[cam, 2] * np.tan(np.radians(big.model.cam_fovy[cam]) / 2)
    assert half >= 10.1
    wall = big.model.geom("wall_py")
    assert big.model.geom_pos[wall.id, 1] - wall.size[1] == pytest.approx(4.0)


def test_ctrlrange_follows_scenario_max_speed() -> None:
    w = _single(max_speed_m_s=0.6)
    limit = 0.6 / R_WHEEL
    assert w.max_wheel_speed_rad_s == pytest.approx(limit)
    np.testing.assert_allclose(w.model.actuator_ctrlrange[w.wheel_actuator_ids[0]],
                               [[-limit, limit]] * 2)
    w.set_wheel_commands(np.array([[100.0, -100.0]]))
    np.testing.assert_allclose(w.data.ctrl[w.wheel_actuator_ids[0]], [limit, -limit])


def test_geometry_mismatch_is_rejected() -> None:
    with pytest.raises(ValueError, match="robots.wheel_radius_m"):
        _single(wheel_radius_m=0.06)
    with pytest.raises(ValueError, match="robots.track_width_m"):
        _single(track_width_m=0.35)
    with pytest.raises(ValueError, match="robots.footprint_radius_m"):
        _single(footprint_radius_m=0.15)
    _single(footprint_radius_m=0.25)  # a larger bounding disc is still a bound


def test_bad_inputs_are_rejected() -> None:
    sc = _scenario(2, 1)
    with pytest.raises(ValueError, match="shape"):
        World.from_scenario(sc, _poses(3), _states(1))
    with pytest.raises(ValueError, match="outside the arena"):
        World.from_scenario(sc, np.array([[0.0, 0.0, 0.0], [7.0, 0.0, 0.0]]), _states(1))
    with pytest.raises(ValueError, match="finite"):
        World.from_scenario(sc, _poses(2), np.array([[0.0, np.nan, 0.0, 0.0]]))


def test_warnings_reports_mujoco_counters() -> None:
    w = _single()
    assert w.warnings() == {}
    w.data.qvel[w.robot_qvel_adr[0]] = np.nan  # MuJoCo resets and counts mjWARN_BADQVEL
    w.step()
    assert w.warnings().get("mjWARN_BADQVEL", 0) >= 1


# ---------------------------------------------------------------------------
# Physics smoke test
# ---------------------------------------------------------------------------


def test_one_second_of_random_commands_is_warning_free() -> None:
    sc = _scenario()
    w = World.from_scenario(sc, _poses(5), _states(3))
    driver = TargetDriver.from_scenario(sc, np.random.default_rng(3))
    rng = np.random.default_rng(4)
    # Sobol points cover the command box, 20 % beyond the limit to exercise clipping.
    sobol = qmc.Sobol(d=10, seed=5).random(16)
    w_max = 1.2 * sc.robots.max_wheel_speed_rad_s
    steps = int(round(sc.planner.dt_s / w.sim_dt_s))
    for k in range(10):  # 10 planner steps of 0.1 s = 1 s
        w.set_wheel_commands((2.0 * sobol[k] - 1.0).reshape(5, 2) * w_max)
        if k % 2:
            driver.drive(w)
        else:
            w.set_target_velocity_commands(rng.uniform(-0.6, 0.6, (3, 2)))
        w.step(steps)
        assert w.warnings() == {}
    assert w.time_s == pytest.approx(1.0)
    assert all(int(x.number) == 0 for x in w.data.warning)
    assert np.all(np.isfinite(w.data.qpos)) and np.all(np.isfinite(w.data.qvel))
    # Robots stay upright (chassis z axis within ~8 deg of vertical).
    up = w.data.xmat[w.chassis_body_ids].reshape(-1, 3, 3)[:, 2, 2]
    assert np.all(up > 0.99)


# ---------------------------------------------------------------------------
# Driving physics
# ---------------------------------------------------------------------------


def _drive(w: World, cmd: tuple[float, float], seconds: float) -> None:
    w.set_wheel_commands(np.array([cmd]))
    w.step(int(round(seconds / w.sim_dt_s)))


@pytest.mark.parametrize("wheel_rad_s", [4.0, 20.0])
def test_equal_wheel_commands_drive_straight_at_r_omega(wheel_rad_s: float) -> None:
    w = _single()
    _drive(w, (wheel_rad_s, wheel_rad_s), 1.0)  # accelerate: <= 0.4 s at the torque limit
    start = w.robot_poses()[0]
    t0 = w.time_s
    _drive(w, (wheel_rad_s, wheel_rad_s), 8.0)
    end = w.robot_poses()[0]
    v, yaw_rate = w.robot_body_velocities()[0]
    # Steady speed r w within 0.2 %: measured 0.02 % short, the tyre's 0.02 mm contact
    # sag shortening the rolling radius (models/diff_drive/README.md); the wheels
    # themselves run at the command within 0.1 % (frictionless caster, so no steady
    # load on the motors).
    assert v == pytest.approx(R_WHEEL * wheel_rad_s, rel=2e-3)
    np.testing.assert_allclose(w.wheel_speeds()[0], wheel_rad_s, rtol=1e-3)
    distance = np.hypot(*(end[:2] - start[:2]))
    assert distance == pytest.approx(R_WHEEL * wheel_rad_s * (w.time_s - t0), rel=2e-3)
    # Straight: the model is mirror-symmetric, so drift is round-off (measured < 3e-8 m
    # over 10 m); 1 mm lateral and 1e-4 rad heading are far below anything sensed.
    lateral = -np.sin(start[2]) * (end[0] - start[0]) + np.cos(start[2]) * (end[1] - start[1])
    assert abs(lateral) < 1e-3
    assert abs(end[2] - start[2]) < 1e-4 and abs(yaw_rate) < 1e-4


def test_stationary_robot_does_not_creep() -> None:
    w = _single()
    w.step(500)  # settle 1 s onto the contacts
    start = w.robot_poses()[0]
    _drive(w, (0.0, 0.0), 10.0)
    # Measured creep is ~5e-9 m in 10 s (soft contacts at rest carry no tangential
    # load); 1 um bounds it with room and is 1000x below a camera pixel at 1 m.
    np.testing.assert_allclose(w.robot_poses()[0], start, atol=1e-6)


def test_stopping_after_full_speed_holds_still() -> None:
    w = _single()
    _drive(w, (20.0, 20.0), 2.0)
    _drive(w, (0.0, 0.0), 1.0)  # brake at the torque limit (~0.4 s)
    start = w.robot_poses()[0]
    _drive(w, (0.0, 0.0), 5.0)
    np.testing.assert_allclose(w.robot_poses()[0], start, atol=1e-5)
    assert np.all(np.abs(w.robot_body_velocities()[0]) < 1e-5)


@pytest.mark.parametrize("left, right", [(-20.0, 20.0), (10.0, 20.0), (19.0, 20.0)])
def test_turning_follows_unicycle_kinematics(left: float, right: float) -> None:
    w = _single()
    _drive(w, (left, right), 3.0)
    v, yaw_rate = w.robot_body_velocities()[0]
    # Single-point tyre contacts do not scrub: measured within 1.2 % of the kinematic
    # rates in steady state (a cylinder tyre was 17 % off for 19/20 rad/s). Spinning in
    # place at 6.7 rad/s swings the CoM (0.036 m behind the axle) around, which takes
    # 6 kg * 6.7^2 * 0.036 m = 9.6 N of forward wheel force, 0.24 N m per wheel, hence
    # a 0.24 rad/s wheel-speed error at
    # kv = 1 N m s/rad in the same sense on both wheels: the axle creeps backwards at
    # 0.05 * 0.24 = 0.012 m/s (measured 0.0126). Hence 2.5 % on rates plus 0.02 m/s.
    assert yaw_rate == pytest.approx(R_WHEEL * (right - left) / TRACK, rel=2.5e-2)
    assert v == pytest.approx(R_WHEEL * (right + left) / 2, rel=2.5e-2, abs=2e-2)


def test_body_velocity_signs_follow_heading() -> None:
    sc = Scenario(robots=RobotsConfig(count=1))
    w = World.from_scenario(sc, np.array([[0.0, 0.0, np.pi / 2]]), np.zeros((0, 4)))
    _drive(w, (10.0, 10.0), 1.0)
    x, y, yaw = w.robot_poses()[0]
    assert y > 0.3 and abs(x) < 1e-3 and yaw == pytest.approx(np.pi / 2, abs=1e-4)
    assert w.robot_body_velocities()[0, 0] == pytest.approx(0.5, rel=6e-3)
    _drive(w, (-5.0, 5.0), 1.0)
    assert w.robot_body_velocities()[0, 1] > 1.5  # counter-clockwise, ~1.67 rad/s


def test_forward_updates_kinematics() -> None:
    w = _single()
    _drive(w, (20.0, 20.0), 1.0)
    stale = w.data.site_xpos[w.lens_site_ids[0]].copy()
    w.forward()
    fresh = w.data.site_xpos[w.lens_site_ids[0]]
    x, y, yaw = w.robot_poses()[0]
    np.testing.assert_allclose(fresh[:2], [x + 0.195 * np.cos(yaw), y + 0.195 * np.sin(yaw)],
                               atol=1e-3)  # 1 mm: the chassis pitches slightly on its caster
    assert not np.allclose(stale, fresh)  # mj_step leaves site_xpos one step behind


def test_body_contacts_name_who_touches_whom() -> None:
    # Robots 0 and 1 overlap by 1 cm (radii 0.2 m); robot 2 overlaps OI 0 (0.2 + 0.15 m);
    # robot 3 and OI 1 are far from everything.
    poses = np.array([[-4.0, -4.0, 0.0], [-3.61, -4.0, 0.0], [0.0, 0.0, 0.0], [4.0, 4.0, 0.0]])
    states = np.array([[0.34, 0.0, 0.0, 0.0], [-4.0, 4.0, 0.0, 0.0]])
    w = World.from_scenario(Scenario(robots=RobotsConfig(count=4),
                                     targets=TargetsConfig(count=2)), poses, states)
    w.step(5)
    touch_oi, touch_robot = w.body_contacts()
    assert touch_oi.tolist() == [False, False, True, False]
    assert touch_robot.tolist() == [True, True, False, False]


def test_non_solid_targets_touch_no_robot_but_the_rest_still_collide() -> None:
    # The same layout as above: robot 2 overlaps OI 0, robots 0 and 1 overlap each other.
    poses = np.array([[-4.0, -4.0, 0.0], [-3.61, -4.0, 0.0], [0.0, 0.0, 0.0], [4.0, 4.0, 0.0]])
    states = np.array([[0.34, 0.0, 0.0, 0.0], [-4.0, 4.0, 0.0, 0.0]])
    w = World.from_scenario(Scenario(robots=RobotsConfig(count=4),
                                     targets=TargetsConfig(count=2, solid=False)), poses, states)
    w.step(5)
    touch_oi, touch_robot = w.body_contacts()
    assert touch_oi.tolist() == [False, False, False, False]
    assert touch_robot.tolist() == [True, True, False, False]


@pytest.mark.parametrize("solid", [True, False])
def test_a_robot_drives_through_a_non_solid_oi_and_pushes_a_solid_one(solid: bool) -> None:
    # A robot at 0.5 m/s, 1 m short of a standing OI, for 4 s (it would end 1 m past it).
    sc = Scenario(robots=RobotsConfig(count=1), targets=TargetsConfig(count=1, solid=solid))
    w = World.from_scenario(sc, np.array([[-1.0, 0.0, 0.0]]), np.zeros((1, 4)))
    w.set_target_velocity_commands(np.zeros((1, 2)))
    steps = int(round(0.1 / sc.physics.sim_dt_s))
    for _ in range(40):
        w.set_wheel_commands(np.full((1, 2), 0.5 / R_WHEEL))
        w.step(steps)
    moved = np.linalg.norm(w.target_positions()[0])
    if solid:
        assert moved > 0.3  # pushed ahead of the robot (or pinned against it)
    else:
        assert moved < 1e-3
        assert w.robot_poses()[0, 0] > 0.8


def test_a_non_solid_oi_still_stays_inside_the_walls() -> None:
    sc = Scenario(robots=RobotsConfig(count=1), targets=TargetsConfig(count=1, solid=False))
    w = World.from_scenario(sc, np.array([[-4.0, -4.0, 0.0]]), np.array([[5.0, 0.0, 0.5, 0.0]]))
    steps = int(round(0.1 / sc.physics.sim_dt_s))
    for _ in range(40):  # 4 s at 0.5 m/s towards the wall 1 m away
        w.set_target_velocity_commands(np.array([[0.5, 0.0]]))
        w.step(steps)
    half = sc.arena.size_m[0] / 2
    assert w.target_positions()[0, 0] < half - sc.targets.radius_m + 0.01
