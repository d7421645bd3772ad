"""Mask registration, the mass belief's geometry and the support-reading rule, against values
worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from vtdata.registration import Registration, mask_centroids, register, to_query_frame
from vtmodels.evaluation.support_rule import voted_centres
from vtmodels.nets.mass_belief import (
    MassBelief,
    face_normal_pairs,
    face_normals,
    moment_arms,
    rule_votes,
)


def _rectangle(cx: float, cy: float, half_w: float, half_h: float, theta: float) -> np.ndarray:
    ys, xs = np.mgrid[0:88, 0:88].astype(float)
    c, s = math.cos(theta), math.sin(theta)
    u = (xs - cx) * c + (ys - cy) * s  # the image point in the rectangle's frame
    v = -(xs - cx) * s + (ys - cy) * c
    return (np.abs(u) <= half_w) & (np.abs(v) <= half_h)


def _l_shape(cx: float, cy: float, theta: float) -> np.ndarray:
    arm = _rectangle(cx, cy, 16, 4, theta)
    c, s = math.cos(theta), math.sin(theta)
    foot = _rectangle(cx - 12 * c - 8 * s, cy - 12 * s + 8 * c, 4, 4, theta)
    return arm | foot


def test_centroids_of_a_rectangle_and_of_an_empty_mask() -> None:
    masks = torch.from_numpy(np.stack([_rectangle(30, 50, 5, 3, 0.0), np.zeros((88, 88))]))
    c = mask_centroids(masks).numpy()
    np.testing.assert_allclose(c[0], [30, 50], atol=1e-4)
    np.testing.assert_allclose(c[1], [43.5, 43.5])


def test_an_l_turned_by_a_known_angle_is_registered_to_it() -> None:
    for turn in (0.4, -1.3, 2.9):
        query = _l_shape(44, 44, turn)
        support = _l_shape(40, 47, 0.0)
        phi, weight, _, _ = register(
            torch.from_numpy(query[None]).float(), torch.from_numpy(support[None, None]).float()
        )
        error = math.remainder(float(phi[0, 0, 0]) - turn, 2 * math.pi)
        assert abs(error) < math.radians(5)
        assert float(weight[0, 0, 0]) == 1.0 and float(weight[0, 0, 1:].sum()) == 0.0


def test_a_square_keeps_four_rotations_and_a_stick_two() -> None:
    square = torch.from_numpy(_rectangle(44, 44, 10, 10, 0.3)[None]).float()
    stick = torch.from_numpy(_rectangle(44, 44, 20, 4, 0.3)[None]).float()
    w_square = register(square, square[:, None]).weight
    w_stick = register(stick, stick[:, None]).weight
    np.testing.assert_allclose(w_square[0, 0].numpy(), [0.25] * 4)
    np.testing.assert_allclose(np.sort(w_stick[0, 0].numpy()), [0, 0, 0.5, 0.5])


def test_points_and_angles_go_into_the_query_frame() -> None:
    # A quarter turn about the support's centroid (10, 10), then onto the query's (50, 40):
    # (13, 10) is 3 px along +x from the centroid and lands 3 px along +y from (50, 40).
    turn = Registration(
        phi=torch.tensor([[[math.pi / 2]]]),
        weight=torch.ones(1, 1, 1),
        query_centre=torch.tensor([[50.0, 40.0]]),
        support_centre=torch.tensor([[[10.0, 10.0]]]),
    )
    points, angles = to_query_frame(torch.tensor([[[13.0, 10.0]]]), torch.tensor([[0.5]]), turn)
    np.testing.assert_allclose(points[0, 0, 0].numpy(), [50, 43], atol=1e-5)
    assert abs(float(angles[0, 0, 0]) - (0.5 + math.pi / 2)) < 1e-6


def test_moment_arm_and_votes_by_hand() -> None:
    xs = torch.arange(5, dtype=torch.float32)
    # A push at (2, 0) straight down (+y): tau(x) = (2 - x) * 1 - (0 - y) * 0 = 2 - x.
    tau = moment_arms(torch.tensor([2.0, 0.0]), torch.tensor(math.pi / 2), xs)
    np.testing.assert_allclose(tau[0].numpy(), [2, 1, 0, -1, -2], atol=1e-6)
    np.testing.assert_allclose(tau[:, 0].numpy(), [2] * 5, atol=1e-6)  # the same on every row
    cw = rule_votes(torch.tensor([-1.0, 0.0, 1.0, 0.0]), tau)  # a push that turned cw
    np.testing.assert_array_equal(cw[0].numpy(), [1, 1, 0, 0, 0])
    translated = rule_votes(torch.tensor([-1.0, 1.0, 0.0, 0.0]), tau)
    np.testing.assert_array_equal(translated[0].numpy(), [1, 1, 1, 1, 1])  # |tau| <= 2.5


def test_face_normals_of_an_upright_rectangle_point_inwards() -> None:
    mask = torch.from_numpy(_rectangle(44, 44, 12, 8, 0.0)[None]).float()
    normals = face_normals(mask)[0]
    left, top = float(normals[44, 31]), float(normals[35, 44])  # just outside two faces
    assert abs(math.remainder(left - 0.0, 2 * math.pi)) < 1e-4  # pushes +x
    assert abs(math.remainder(top - math.pi / 2, 2 * math.pi)) < 1e-4  # pushes +y (down)


def _same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) < 1e-4


def test_face_normal_pairs_split_a_corner_and_not_a_face() -> None:
    # The rectangle covers x 32..56, y 36..52. Just outside the middle of the left face the
    # push goes +x alone; diagonally off the top-left corner the gradient lies halfway between
    # +x and +y, and each gets half.
    mask = torch.from_numpy(_rectangle(44, 44, 12, 8, 0.0)[None]).float()
    pairs = face_normal_pairs(mask)
    assert _same_angle(float(pairs.nearest[0, 44, 31]), 0.0)
    assert float(pairs.weight[0, 44, 31]) == pytest.approx(1.0)
    corner = {float(pairs.nearest[0, 35, 31]), float(pairs.other[0, 35, 31])}
    assert any(_same_angle(a, 0.0) for a in corner)
    assert any(_same_angle(a, math.pi / 2) for a in corner)
    assert float(pairs.weight[0, 35, 31]) == pytest.approx(0.5, abs=0.02)


@pytest.mark.parametrize("grasp_rule", ["distance", "axis"])
def test_the_grasp_rule_reads_the_lever_arm_about_the_closing_axis(grasp_rule: str) -> None:
    # No supports: the estimate is the centroid (40, 48). The closing axis is along x (angle
    # 0), so the lever arm of a grasp at (56, 52) is |52 - 48| = 4 px; its distance 16.5 px.
    mask = _rectangle(40, 48, 12, 6, 0.0).astype(np.float32)
    batch = {
        "query_object": torch.from_numpy(mask[None]),
        "query_angle": torch.zeros(1),
        "support_object": torch.zeros(1, 0, 88, 88),
        "support_labels": torch.zeros(1, 0, 4),
        "support_point": torch.zeros(1, 0, 2),
        "support_angle": torch.zeros(1, 0),
    }
    module = MassBelief(0, 8, grasp_rule)
    with torch.no_grad():
        module.rule_weight.fill_(1.0)
    with torch.no_grad():
        _, rule, _, _ = module(batch, None, 44)
    want = 4.0 if grasp_rule == "axis" else math.hypot(16.0, 4.0)
    assert float(rule[0, 0, 52, 56]) == pytest.approx(-want / 10, abs=0.06)
    assert float(rule[0, 0, 52, 80]) == 0.0  # farther than NEAR_PX from the object


def test_mass_belief_without_supports_is_the_centroid() -> None:
    mask = _rectangle(40, 48, 12, 6, 0.0).astype(np.float32)
    batch = {
        "query_object": torch.from_numpy(mask[None]),
        "support_object": torch.zeros(1, 0, 88, 88),
        "support_labels": torch.zeros(1, 0, 4),
        "support_point": torch.zeros(1, 0, 2),
        "support_angle": torch.zeros(1, 0),
    }
    module = MassBelief(0, 8)
    module.reset_last()
    _, _, mass, consistency = module(batch, None, 44)
    assert consistency is None
    np.testing.assert_allclose(mass[0].detach().numpy(), [40, 48], atol=0.6)


def test_the_rule_puts_the_mass_where_two_pushes_agree() -> None:
    # An L (no symmetry: registered to itself by the identity alone). A push straight down
    # (+y) at (50, 39) that turned cw: tau(x) = 50 - x > 0, the mass at x < 50. A push to the
    # right (+x) at (27, 44) that turned ccw: tau(x) = -(44 - y) < 0, the mass at y < 44.
    shape = _l_shape(44, 44, 0.0)
    points = np.array([[[50.0, 39.0], [27.0, 44.0]]])
    angles = np.array([[math.pi / 2, 0.0]])
    labels = np.array([[[-1, 0, 1, 0], [-1, 0, 0, 1]]], np.float32)
    centre = voted_centres(shape[None], np.stack([shape, shape])[None], points, angles, labels)[0]
    both = shape & (np.arange(88)[None, :] < 50) & (np.arange(88)[:, None] < 44)
    ys, xs = np.nonzero(both)
    # within a px: the registration's 4 degree steps may turn the L by one step onto itself
    np.testing.assert_allclose(centre, [xs.mean(), ys.mean()], atol=1.0)
    no_votes = voted_centres(shape[None], np.zeros((1, 0, 88, 88)), points[:, :0], angles[:, :0],
                             labels[:, :0])[0]  # fmt: skip
    ys, xs = np.nonzero(shape)
    np.testing.assert_allclose(no_votes, [xs.mean(), ys.mean()], atol=1e-6)


def test_each_support_checks_the_others_by_hand() -> None:
    # One episode, two pushes straight down (+y), one rotation each. Support 0 at x = 40
    # turned cw, support 1 at x = 50 turned ccw; the others' estimates are (30, 44) for
    # support 0 and (60, 44) for support 1. t = tau / 10 px about them: tau = (p - m)_x * 1, so
    # t0 = (40 - 30) / 10 = 1 and t1 = (50 - 60) / 10 = -1. With scales 1 and biases 0 the
    # logits are (-|t|, -|t|, t, -t) for (grasp, translate, cw, ccw); grasp is not the pushes'
    # action (-1) and is left out.
    module = MassBelief(0, 8)
    points = torch.tensor([[[[40.0, 30.0]], [[50.0, 30.0]]]])  # (B, K, R, 2)
    angles = torch.full((1, 2, 1), math.pi / 2)
    weight = torch.ones(1, 2, 1)
    others = torch.tensor([[[30.0, 44.0], [60.0, 44.0]]])
    labels = torch.tensor([[[-1.0, 0.0, 1.0, 0.0], [-1.0, 0.0, 0.0, 1.0]]])
    got = module._consistency(points, angles, weight, others, labels, torch.ones(1, 2))

    def bce(logit: float, y: float) -> float:
        p = 1 / (1 + math.exp(-logit))
        return -(y * math.log(p) + (1 - y) * math.log(1 - p))

    # support 0: translate -1 (no), cw 1 (yes), ccw -1 (no); support 1: translate -1 (no),
    # cw -1 (no), ccw 1 (yes)
    terms = [bce(-1, 0), bce(1, 1), bce(-1, 0), bce(-1, 0), bce(-1, 0), bce(1, 1)]
    assert float(got.detach()) == pytest.approx(sum(terms) / 6, rel=1e-5)
