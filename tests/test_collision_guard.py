"""The collision guard only slows robots down, and only towards bodies near and ahead."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.collision_guard import CollisionGuard, GuardParams

GUARD = CollisionGuard(GuardParams(clearance_m=0.05, braking_distance_m=0.2),
                       robot_radius_m=0.2, max_speed_m_s=1.0)


def test_obstacle_dead_ahead_caps_speed_by_the_gap() -> None:
    poses = np.array([[0.0, 0.0, 0.0]])
    cmd = np.array([[1.0, 0.3]])
    for centre_m, expected in ((1.0, 1.0), (0.5, 0.5), (0.45, 0.25), (0.40, 0.0), (0.3, 0.0)):
        # gap = centre - 0.2 - 0.15; cap = clip((gap - 0.05) / 0.2, 0, 1) m/s
        vw, slowed = GUARD.command(poses, cmd, np.array([[centre_m, 0.0]]), np.array([0.15]))
        assert vw[0, 0] == pytest.approx(min(1.0, expected), abs=1e-12), centre_m
        assert vw[0, 1] == 0.3  # the turn rate is never touched
        assert bool(slowed[0]) == (expected < 1.0)


def test_bodies_beside_or_behind_never_slow_a_robot() -> None:
    poses = np.array([[0.0, 0.0, 0.0]])
    cmd = np.array([[1.0, 0.0]])
    for bearing in (math.pi / 2, -math.pi / 2, math.pi, 0.75 * math.pi):
        xy = 0.4 * np.array([[math.cos(bearing), math.sin(bearing)]])
        vw, slowed = GUARD.command(poses, cmd, xy, np.array([0.15]))
        assert vw[0, 0] == 1.0 and not slowed[0], bearing


def test_oblique_bodies_cap_only_the_approach_component() -> None:
    poses = np.array([[0.0, 0.0, 0.0]])
    bearing = math.pi / 3  # cos = 0.5
    xy = 0.45 * np.array([[math.cos(bearing), math.sin(bearing)]])
    vw, _ = GUARD.command(poses, np.array([[1.0, 0.0]]), xy, np.array([0.15]))
    assert vw[0, 0] == pytest.approx(0.25 / 0.5)


def test_teammates_are_obstacles_and_a_robot_is_not_its_own() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [0.45, 0.0, math.pi], [5.0, 5.0, 0.0]])
    cmd = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    vw, slowed = GUARD.command(poses, cmd, np.zeros((0, 2)), np.zeros(0))
    # Facing each other, gap 0.05 m = the clearance: both stop; the far robot is free.
    assert vw[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert vw[1, 0] == pytest.approx(0.0, abs=1e-12)
    assert vw[2, 0] == 1.0 and slowed.tolist() == [True, True, False]


def test_disabled_guard_and_reverse_commands_pass_through() -> None:
    off = CollisionGuard(GuardParams(enabled=False), robot_radius_m=0.2, max_speed_m_s=1.0)
    poses = np.array([[0.0, 0.0, 0.0]])
    xy = np.array([[0.3, 0.0]])
    vw, slowed = off.command(poses, np.array([[1.0, 0.2]]), xy, np.array([0.15]))
    assert vw.tolist() == [[1.0, 0.2]] and not slowed[0]
    # Backing away from a body ahead is never limited.
    vw, slowed = GUARD.command(poses, np.array([[-0.5, 0.0]]), xy, np.array([0.15]))
    assert vw[0, 0] == -0.5 and not slowed[0]


def test_bad_parameters_name_the_field() -> None:
    with pytest.raises(ValueError, match="clearance_m"):
        GuardParams(clearance_m=-1.0)
    with pytest.raises(ValueError, match="braking_distance_m"):
        GuardParams(braking_distance_m=0.0)
    with pytest.raises(ValueError, match="braking_decel_m_s2"):
        GuardParams(braking_decel_m_s2=0.0)


def test_faster_robots_brake_from_farther_away() -> None:
    """D >= v_max^2 / (2 a_b): 0.2 m at 1 m/s (unchanged), 1.25 m at 2.5 m/s."""
    assert GUARD.braking_distance_m == 0.2
    fast = CollisionGuard(GuardParams(clearance_m=0.05, braking_distance_m=0.2),
                          robot_radius_m=0.2, max_speed_m_s=2.5)
    assert fast.braking_distance_m == pytest.approx(2.5**2 / (2 * 2.5))
    poses, cmd = np.array([[0.0, 0.0, 0.0]]), np.array([[2.5, 0.0]])
    # A body 1 m ahead (gap 0.65 m): 2.5 m/s needs 1.25 m to stop at 2.5 m/s^2.
    vw, slowed = fast.command(poses, cmd, np.array([[1.0, 0.0]]), np.array([0.15]))
    assert slowed[0] and vw[0, 0] == pytest.approx(2.5 * (0.65 - 0.05) / 1.25)
    # Every speed the cap allows can stop before the clearance at a_b.
    for centre_m in np.linspace(0.45, 2.0, 32):
        vw, _ = fast.command(poses, cmd, np.array([[centre_m, 0.0]]), np.array([0.15]))
        gap = centre_m - 0.35 - 0.05
        assert vw[0, 0] ** 2 / (2 * 2.5) <= max(gap, 0.0) + 1e-12
