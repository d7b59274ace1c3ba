"""Beam divergence against the documented Gaussian beam model.

`noise.divergence_rad` is the full angle at 1/e^2 intensity, so the profile is
I(theta) = exp(-2 theta^2 / w^2) with w = divergence / 2, the 1/e^2 half-angle.
The footprint is a centre ray plus a ring where I has fallen to 1/e, each weighted
by I; a beam's sub-returns within `mix_distance_m` merge into their
power-weighted mean range. Everything expected below is derived here from that
description alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from simulate import load_sensor, scan_mesh
from simulate import noise as nz
from tests.simulate.test_noise import QUIET


def _profile(theta, divergence: float):
    """Relative intensity of the Gaussian beam at angle theta off its axis."""
    w = divergence / 2.0
    return np.exp(-2.0 * np.asarray(theta) ** 2 / w ** 2)


def _ring_angle(divergence: float) -> float:
    """Where the profile has fallen to 1/e: exp(-2 t^2 / w^2) = e^-1."""
    return (divergence / 2.0) / math.sqrt(2.0)


@pytest.mark.parametrize("divergence, subrays", [(0.0034, 7), (0.03, 9), (0.0007, 3)])
def test_sub_rays_sit_on_the_gaussian_profile(divergence, subrays):
    offsets, weights = nz.footprint_offsets(nz.NoiseConfig(divergence_rad=divergence, subrays=subrays))
    assert offsets.shape == (subrays, 2) and weights.shape == (subrays,)
    theta = np.linalg.norm(offsets, axis=1)
    assert theta[0] == 0.0
    np.testing.assert_allclose(theta[1:], _ring_angle(divergence), rtol=1e-12)
    # Inside the 1/e^2 cone (half-angle divergence / 2): the beam's stated width.
    assert theta.max() < divergence / 2
    # Weighted by the profile, normalised; the ring is balanced about the axis.
    np.testing.assert_allclose(weights, _profile(theta, divergence) / _profile(theta, divergence).sum(),
                               rtol=1e-12)
    np.testing.assert_allclose(weights @ offsets, 0.0, atol=1e-15)


def test_no_divergence_is_one_thin_ray():
    offsets, weights = nz.footprint_offsets(nz.NoiseConfig(divergence_rad=0.0))
    assert offsets.tolist() == [[0.0, 0.0]] and weights.tolist() == [1.0]


def _expected_x(alpha: np.ndarray, ring: float, divergence: float, near: float, far: float,
                subrays: int) -> np.ndarray:
    """x of the mixed return of beams whose axis is `alpha` (rad) off a vertical edge
    (alpha < 0 on the near board's side), with the board at x = near and the wall
    behind at x = far, both facing the sensor, same reflectivity.

    A sub-ray at angle (r cos phi, r sin phi) from the axis lands on the board iff
    alpha + r cos phi < 0 (the sin phi part runs along the edge). A sub-return
    at x = X along direction s has range X / s_x and power ~ w |cos| / range^2 =
    w s_x^3 / X^2, with s_x the same for all sub-rays of a beam to O(r^2): the mean range
    weighted by power gives x = sum(w / X) / sum(w / X^2)."""
    k = subrays - 1
    phi = 2 * np.pi * np.arange(k) / k
    # The ring's orientation about the axis does not matter: cos phi is symmetric.
    along = np.r_[0.0, ring * np.cos(phi)]
    w = _profile(np.r_[0.0, np.full(k, ring)], divergence)
    X = np.where(alpha[:, None] + along[None, :] < 0, near, far)
    return (w / X).sum(axis=1) / (w / X ** 2).sum(axis=1)


@pytest.mark.parametrize("near", [6.0, 18.0])
def test_returns_mix_only_within_the_half_angle_footprint_of_an_edge(near):
    """A board ending at a vertical edge in front of a wall 10 cm behind it: beams
    closer to the edge than the 1/e ring angle report the power-weighted mix of both
    surfaces, the others one surface only; the band is angular, the same at any range."""
    s = load_sensor("velodyne-vlp-16")          # beams start at the lidar origin
    divergence, subrays = 0.03, 7
    ring = _ring_angle(divergence)
    far, y_edge, top = near + 0.1, 0.3, 0.5 * near
    board = (np.array([[near, y_edge, -top], [near, 3 * near, -top], [near, 3 * near, top], [near, y_edge, top]]),
             np.array([[0, 1, 2], [0, 2, 3]]))
    wall = (np.array([[far, -near, -top], [far, near, -top], [far, near, top], [far, -near, top]]),
            np.array([[0, 1, 2], [0, 2, 3]]), 0.5)
    cfg = {**QUIET, "divergence_rad": divergence, "subrays": subrays, "mix_distance_m": 0.3}
    scan = scan_mesh(s, *board, noise=cfg, extra_meshes=[wall], reflectivity=0.5)
    # A point lies on its beam's axis at the reported range.
    axis = scan.points / np.linalg.norm(scan.points, axis=1, keepdims=True)
    normal = np.array([y_edge, -near, 0.0]) / math.hypot(y_edge, near)     # of the plane through the edge
    alpha = np.arcsin(axis @ normal)
    # Beams near this edge (far from the board's other edges and from grazing incidence),
    # but none with a sub-ray within 3 % of the ring angle of the edge plane.
    clear = (np.abs(alpha) < 4 * ring) & np.all(
        np.abs(np.abs(alpha)[:, None] - [0.0, ring / 2, ring]) > 0.03 * ring, axis=1)
    mixed = np.abs(alpha) < ring
    assert (clear & mixed).sum() > 50 and (clear & ~mixed).sum() > 50
    # To 2 % of the gap (the model above is first order in the sub-ray angles); one ring
    # sub-ray more or less on a surface moves x by 11 % of it.
    np.testing.assert_allclose(scan.points[clear, 0],
                               _expected_x(alpha[clear], ring, divergence, near, far, subrays), atol=2e-3)
    between = (scan.points[:, 0] > near + 1e-3) & (scan.points[:, 0] < far - 1e-3)
    assert np.array_equal(between[clear], mixed[clear])
