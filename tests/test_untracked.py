"""The untracked-OI Gaussian-mixture belief (jet_mj.belief.untracked) against a grid oracle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from grid_oracle import ARENA, DT_S, GridBayesFilter, lawnmower_poses, run_accuracy
from hypothesis import given, settings
from hypothesis import strategies as st

from jet_mj.belief import GaussianMixture, UntrackedBelief
from jet_mj.gaussians import gaussian_pdf
from jet_mj.sensing import DetectionModel

PAPER = DetectionModel.preset("paper")


def _single(mean, cov, **kw) -> UntrackedBelief:
    return UntrackedBelief(GaussianMixture(np.ones(1), np.array([mean], float),
                                           np.array([cov], float)), PAPER, ARENA, **kw)


def _grid_like(belief: UntrackedBelief, cell_m: float = 0.05, **kw) -> GridBayesFilter:
    g = GridBayesFilter(ARENA, belief.detector, diffusion_m2_s=belief.params.diffusion_m2_s,
                        cell_m=cell_m, **kw)
    g.set_density(belief.pdf(g.points))
    return g


# ---------------------------------------------------------------------------
# Accuracy against the grid Bayes filter (the acceptance numbers)
# ---------------------------------------------------------------------------


@pytest.mark.slow  # ~10-20 s each: 200 steps of the GM and of a 240 x 240 grid
@pytest.mark.parametrize("prior", ["study", "corner"])
def test_accuracy_against_grid_oracle(prior):
    # Five robots (paper detector) sweep lawnmower lanes at 1 m/s, dt = 0.1 s,
    # default max_components; 5 cm grid. TV between the GM's in-arena density
    # and the grid posterior, both on the grid; |detection_prob error| at 200
    # random poses. Deterministic (the belief draws nothing), so no tolerance
    # for chance; the bounds are the brief's (0.08, 0.02), measured values in
    # docs/belief.md.
    r = run_accuracy(prior=prior, steps=(50, 100, 200), cell_m=0.05, n_poses=200, seed=0)
    assert r.max_components == UntrackedBelief(
        UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA).params.max_components
    assert max(r.tv) <= 0.08, r.tv
    assert max(r.detection_err) <= 0.02, r.detection_err


# ---------------------------------------------------------------------------
# The grid oracle itself
# ---------------------------------------------------------------------------


def test_grid_oracle_predict_conserves_mass_and_matches_images():
    # A Gaussian in a corner diffuses 5 s against the walls: the grid's
    # reflecting filter and the method of images (exact for the reflected walk)
    # agree to the grid's discretisation error (TV < 2e-3 on 5 cm cells).
    b = _single([5.5, -5.6], 0.04 * np.eye(2))
    g = _grid_like(b)
    for _ in range(50):
        b.predict(DT_S)
        g.predict(DT_S)
    assert g.p.sum() == pytest.approx(1.0, abs=1e-12)
    assert g.total_variation(b.pdf(g.points)) < 2e-3


def test_images_matter_at_walls():
    # Without images (image_sigmas tiny) the same diffusion loses the mass the
    # walls reflect, and the in-arena shape is visibly wrong (TV > 0.05).
    b = _single([5.5, -5.6], 0.04 * np.eye(2), image_sigmas=1e-9)
    g = _grid_like(b)
    for _ in range(50):
        b.predict(DT_S)
        g.predict(DT_S)
    assert g.total_variation(b.pdf(g.points)) > 0.05


# ---------------------------------------------------------------------------
# Priors
# ---------------------------------------------------------------------------


def test_uniform_prior_is_flat_up_to_the_walls():
    # The lattice plus its mirror images is flat to 2 exp(-2 pi^2 0.7^2) ~ 1e-4;
    # 1e-3 relative leaves room for the images' truncation at 4 sigma.
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA)
    g = np.linspace(-5.999, 5.999, 121)
    pts = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    p = b.pdf(pts)
    assert p.max() / p.min() - 1 < 1e-3
    assert np.mean(p) == pytest.approx(1 / 144, rel=1e-3)


def test_uniform_prior_exclusion_and_shape():
    starts = np.array([[-4.0, -4.0], [3.0, 2.0]])
    gm = UntrackedBelief.uniform_prior(ARENA, 12, 12, exclude_points=starts,
                                       exclusion_radius_m=2.0)
    assert gm.n_components < 144
    b = UntrackedBelief(gm, PAPER, ARENA)
    far = b.pdf(np.array([[4.5, -4.5]]))[0]
    near = b.pdf(starts)
    assert np.all(near < 0.1 * far)
    with pytest.raises(ValueError, match="exclude_points"):
        UntrackedBelief.uniform_prior(ARENA, 2, 2, exclude_points=np.zeros((1, 2)),
                                      exclusion_radius_m=100.0)
    with pytest.raises(ValueError, match="n_x"):
        UntrackedBelief.uniform_prior(ARENA, 0, 3)
    with pytest.raises(ValueError, match="bounds"):
        UntrackedBelief.uniform_prior((1.0, 0.0, 0.0, 1.0))


def test_prior_outside_the_arena_is_folded_in():
    b = _single([6.5, 0.0], 0.1 * np.eye(2))
    np.testing.assert_allclose(b.primaries.means, [[5.5, 0.0]])
    # ... and its in-arena density is the reflected one.
    x = np.array([[5.9, 0.1]])
    ref = gaussian_pdf(x, [6.5, 0.0], 0.1 * np.eye(2)) + gaussian_pdf(x, [5.5, 0.0],
                                                                        0.1 * np.eye(2))
    assert b.pdf(x)[0] == pytest.approx(ref[0] / b._free_mass(), rel=1e-9)


# ---------------------------------------------------------------------------
# Density, mixture view, detection probability
# ---------------------------------------------------------------------------


def test_pdf_zero_outside_and_in_obstacles_and_normalised():
    obstacles = [(1.0, 1.0, 0.5, 0.3)]
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA, obstacles=obstacles)
    pts = np.array([[7.0, 0.0], [0.0, -6.5], [1.2, 1.1], [0.0, 0.0]])
    p = b.pdf(pts)
    assert p[0] == 0 and p[1] == 0 and p[2] == 0 and p[3] > 0
    g = GridBayesFilter(ARENA, PAPER, diffusion_m2_s=0.1, cell_m=0.05)
    # The midpoint sum of the density over the arena is one (cells cut by the
    # obstacle's edge make the error, ~ perimeter x cell / area = 1e-3).
    assert b.pdf(g.points).sum() * 0.05**2 == pytest.approx(1.0, abs=2e-3)


def test_mixture_view_and_scale():
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA)
    b.predict(DT_S)
    b.update_negative(np.array([[5.5, 5.5, 0.0], [0.0, 0.0, 1.0]]))
    m = b.mixture
    assert isinstance(m, GaussianMixture)
    assert m.n_components >= b.n_components  # mirror images included
    pts = np.random.default_rng(0).uniform(-6, 6, (100, 2))
    np.testing.assert_allclose(b.pdf(pts), b.mixture_scale * m.pdf(pts), rtol=1e-10)


def test_detection_prob_matches_grid_near_walls_and_corners():
    # Exact in-arena integral of the detector against the belief: the grid's
    # midpoint rule (5 cm) agrees to ~1e-4; 1e-3 is the bound.
    b = _single([5.0, -5.0], np.array([[0.8, 0.2], [0.2, 0.5]]))
    g = _grid_like(b)
    for k in range(20):
        poses = np.array([[4.0 + 0.05 * k, -5.5, 0.0], [-2.0, 3.0, 1.0]])
        for f in (b, g):
            f.predict(DT_S)
            f.update_negative(poses)
    test_poses = np.array([[5.9, -5.9, 0.0], [5.9, 0.0, 1.0], [4.0, -4.0, 2.0],
                           [-5.9, 5.9, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(b.detection_prob(test_poses), g.detection_prob(test_poses),
                               atol=1e-3)
    assert isinstance(b.detection_prob(test_poses[0]), float)


def test_forward_camera_detection_prob_is_exact_without_walls():
    # Far from walls the closed form equals expected_prob_mixture over the primaries.
    fwd = DetectionModel.preset("forward-camera")
    gm = GaussianMixture(np.array([0.3, 0.7]), np.array([[0.0, 0.5], [1.0, -0.5]]),
                         np.array([0.2 * np.eye(2), [[0.3, 0.1], [0.1, 0.2]]]))
    b = UntrackedBelief(gm, fwd, ARENA)
    pose = np.array([-1.0, 0.0, 0.2])
    ref = fwd.expected_prob_mixture(pose, np.zeros((2, 2)), gm)
    assert b.detection_prob(pose) == pytest.approx(ref, rel=1e-9)


# ---------------------------------------------------------------------------
# Negative update
# ---------------------------------------------------------------------------


@pytest.mark.slow
def test_wall_update_does_not_count_a_robot_twice():
    # A robot 0.3 m from a wall over a uniform belief. The mass left between the
    # robot and the wall (a 3 m x 0.6 m band) must match the grid's; counting
    # the robot's mirror image as a second detector everywhere leaves only 82 % of
    # it (computed on the grid below).
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA)
    g = _grid_like(b)
    twice = _grid_like(b)
    pose = np.array([[0.0, -5.7, 0.0]])
    b.update_negative(pose)
    g.update_negative(pose)
    twice.update_negative(np.array([[0.0, -5.7, 0.0], [0.0, -6.3, 0.0]]))
    band = (g.points[:, 1] < -5.4) & (np.abs(g.points[:, 0]) < 1.5)
    gm_band = b.pdf(g.points)[band].sum() * 0.05**2
    assert gm_band / g.p[band].sum() == pytest.approx(1.0, abs=0.03)
    assert twice.p[band].sum() / g.p[band].sum() < 0.9
    # One scan's whole-arena error: the pieces (std <= 0.3 m) cannot draw the
    # exact zero under the robot; TV stays below 0.01.
    assert g.total_variation(b.pdf(g.points)) < 0.01


@settings(max_examples=15, deadline=None)
@given(st.lists(st.tuples(st.floats(-6, 6), st.floats(-6, 6), st.floats(-math.pi, math.pi)),
                min_size=1, max_size=5),
       st.integers(1, 4), st.sampled_from(["paper", "forward-camera"]))
def test_update_invariants(poses, steps, preset):
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA, 6, 6), DetectionModel.preset(preset),
                        ARENA, max_components=40)
    p = np.array(poses)
    for _ in range(steps):
        b.predict(DT_S)
        ev = b.update_negative(p)
        assert 0 < ev <= 1
    prim = b.primaries  # constructing it validates weights, shapes and SPD covariances
    assert prim.weights.sum() == pytest.approx(1.0)
    assert 1 <= b.n_components <= 40
    assert np.all(np.linalg.eigvalsh(prim.covs) > 0)
    xmin, xmax, ymin, ymax = ARENA
    assert np.all((prim.means[:, 0] >= xmin) & (prim.means[:, 0] <= xmax))
    assert np.all((prim.means[:, 1] >= ymin) & (prim.means[:, 1] <= ymax))
    pts = np.random.default_rng(1).uniform(-6, 6, (50, 2))
    assert np.all(b.pdf(pts) >= 0)
    dp = b.detection_prob(p)
    assert np.all((dp >= 0) & (dp <= 1))


def test_update_rejects_bad_poses():
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA, 4, 4), PAPER, ARENA)
    with pytest.raises(ValueError, match="robot_poses"):
        b.update_negative(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="robot_poses"):
        b.update_negative(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="robot_pose"):
        b.detection_prob(np.array([np.inf, 0.0, 0.0]))
    with pytest.raises(ValueError, match="dt"):
        b.predict(-0.1)
    with pytest.raises(ValueError, match="points"):
        b.pdf(np.zeros(2))


def test_bad_constructor_arguments():
    gm = UntrackedBelief.uniform_prior(ARENA, 4, 4)
    with pytest.raises(ValueError, match="prior"):
        UntrackedBelief("not a mixture", PAPER, ARENA)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="detector"):
        UntrackedBelief(gm, None, ARENA)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bounds"):
        UntrackedBelief(gm, PAPER, (0.0, 0.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="max_components"):
        UntrackedBelief(gm, PAPER, ARENA, max_components=0)
    with pytest.raises(ValueError, match="diffusion_m2_s"):
        UntrackedBelief(gm, PAPER, ARENA, diffusion_m2_s=-1.0)
    with pytest.raises(ValueError, match="obstacles"):
        UntrackedBelief(gm, PAPER, ARENA, obstacles=[(0.0, 0.0, -1.0, 1.0)])


def test_deterministic():
    def run():
        b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA)
        for k in range(1, 31):
            b.predict(DT_S)
            b.update_negative(lawnmower_poses(k))
        return b.primaries

    a, c = run(), run()
    for x, y in ((a.weights, c.weights), (a.means, c.means), (a.covs, c.covs)):
        assert np.array_equal(x, y)


def test_unreached_components_are_untouched():
    # A robot far from every component changes nothing: evidence one, same arrays.
    b = _single([-5.0, -5.0], 0.1 * np.eye(2))
    before = b.primaries
    assert b.update_negative(np.array([[5.0, 5.0, 0.0]])) == 1.0
    after = b.primaries
    assert np.array_equal(before.means, after.means) and np.array_equal(before.covs, after.covs)


def test_near_zero_mass_reinflates_to_a_valid_belief():
    # Five robots on top of a 1 cm belief: the surviving mass is ~1e-18, below
    # the floor (1e-9). The belief must stay a finite, normalised distribution,
    # now close to uniform over the arena.
    b = _single([1.0, 1.0], 1e-4 * np.eye(2))
    ev = b.update_negative(np.tile([1.0, 1.0, 0.0], (5, 1)))
    assert ev < b.params.mass_floor
    assert b.n_reinflations == 1
    prim = b.primaries
    assert np.all(np.isfinite(prim.means)) and prim.weights.sum() == pytest.approx(1.0)
    g = GridBayesFilter(ARENA, PAPER, diffusion_m2_s=0.1, cell_m=0.1)
    p = b.pdf(g.points)
    assert p.sum() * 0.01 == pytest.approx(1.0, abs=2e-3)
    assert 0.5 * np.abs(p * 0.01 - 1 / p.size).sum() < 0.05  # nearly uniform
    # A belief that keeps being ruled out stays valid.
    for _ in range(5):
        b.update_negative(np.tile([1.0, 1.0, 0.0], (5, 1)))
    assert b.primaries.weights.sum() == pytest.approx(1.0)


def test_predict_adds_the_process_covariance():
    b = _single([0.0, 0.0], 0.2 * np.eye(2), diffusion_m2_s=0.3)
    q = b.process_cov(0.5)
    np.testing.assert_allclose(q, 0.15 * np.eye(2))
    b.predict(0.5)
    np.testing.assert_allclose(b.primaries.covs[0], 0.2 * np.eye(2) + q)


def test_absorb():
    b = UntrackedBelief(UntrackedBelief.uniform_prior(ARENA), PAPER, ARENA)
    u = b.pdf(np.array([[3.0, 3.0]]))[0]
    b.absorb(np.array([-2.0, 1.0]), 0.05 * np.eye(2), 0.5)
    x = np.array([[-2.0, 1.0], [3.0, 3.0]])
    p = b.pdf(x)
    expect = 0.5 * u + 0.5 * gaussian_pdf(x[0], [-2.0, 1.0], 0.05 * np.eye(2))
    assert p[0] == pytest.approx(expect, rel=1e-3)
    assert p[1] == pytest.approx(0.5 * u, rel=1e-3)
    b.absorb(np.array([0.0, 0.0]), 0.1 * np.eye(2), 1.0)
    assert b.n_components == 1
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="weight"):
            b.absorb(np.zeros(2), np.eye(2), bad)
    with pytest.raises(ValueError, match="cov"):
        b.absorb(np.zeros(2), -np.eye(2), 0.5)
    with pytest.raises(ValueError, match="mean"):
        b.absorb(np.array([np.nan, 0.0]), np.eye(2), 0.5)


def test_obstacles_hold_no_mass():
    # A 2 m x 2 m box (2.8 % of the arena) next to a robot's path; the grid's
    # walk reflects off it. The belief (no mass inside, renormalised) agrees to
    # the GM's own approximation error (TV < 0.02 after 10 scans, about what 10
    # scans cost without an obstacle), and its detection probabilities next to
    # the box match the grid's to 5e-4, where ignoring the box errs by > 1e-3.
    obstacles = [(2.0, 2.0, 1.0, 1.0)]
    prior = UntrackedBelief.uniform_prior(ARENA)
    b = UntrackedBelief(prior, PAPER, ARENA, obstacles=obstacles)
    ignore = UntrackedBelief(prior, PAPER, ARENA)
    g = _grid_like(b, obstacles=obstacles)
    for k in range(10):
        pose = np.array([[0.0 + 0.1 * k, 0.3, 0.0]])
        for f in (b, g, ignore):
            f.predict(DT_S)
            f.update_negative(pose)
    assert b.pdf(np.array([[2.0, 2.0], [1.5, 2.9]])).max() == 0.0
    assert g.total_variation(b.pdf(g.points)) < 0.02
    probe = np.array([[2.0, 0.7, 0.0], [3.3, 2.0, 0.0]])
    np.testing.assert_allclose(b.detection_prob(probe), g.detection_prob(probe), atol=5e-4)
    assert np.all(ignore.detection_prob(probe) - g.detection_prob(probe) > 1e-3)
