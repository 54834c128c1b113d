import math

import numpy as np
import pytest

from vtdata.cell.shapes import PEG_SHAPES, PegGeometry, hole_wall_strips, point_in_polygon, support_polygon


def test_square_outline_and_offset():
    square = PegGeometry("square", 0.03)
    np.testing.assert_allclose(np.sort(np.abs(square.outline()), axis=0), np.full((4, 2), 0.015), atol=1e-12)
    # 2 mm diametral clearance: every face 1 mm out, so the hole is 32 mm across.
    hole = square.outline(0.001)
    np.testing.assert_allclose(hole.max(axis=0), [0.016, 0.016], atol=1e-12)
    np.testing.assert_allclose(hole.min(axis=0), [-0.016, -0.016], atol=1e-12)


def test_triangle_is_equilateral_with_given_side():
    tri = PegGeometry("triangle", 0.04).outline()
    sides = [np.linalg.norm(tri[i] - tri[(i + 1) % 3]) for i in range(3)]
    np.testing.assert_allclose(sides, [0.04] * 3, atol=1e-12)
    # Incentre at the origin: inscribed radius = side / (2 sqrt 3).
    assert PegGeometry("triangle", 0.04).inscribed_radius == pytest.approx(0.04 / (2 * math.sqrt(3)))


def test_semicircle_bounding_box_and_flat_side():
    semi = PegGeometry("semicircle", 0.04).outline()
    # Diameter 40 mm wide, 20 mm tall, centred: x in [-20, 20] mm, y in [-10, 10] mm.
    np.testing.assert_allclose(semi.min(axis=0), [-0.02, -0.01], atol=1e-12)
    np.testing.assert_allclose(semi.max(axis=0), [0.02, 0.01], atol=1e-12)
    assert np.sum(np.isclose(semi[:, 1], -0.01)) == 2  # exactly one flat edge


def test_hexagon_across_flats():
    hexagon = PegGeometry("hexagon", 0.03).outline()
    np.testing.assert_allclose(hexagon[:, 0].max(), 0.015, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(hexagon, axis=1), 0.015 / math.cos(math.pi / 6), atol=1e-12)


@pytest.mark.parametrize("shape", PEG_SHAPES)
def test_outlines_are_convex_ccw_and_offsets_parallel(shape):
    peg = PegGeometry(shape, 0.03)
    outline = peg.outline()
    n = len(outline)
    for i in range(n):
        a, b, c = outline[i], outline[(i + 1) % n], outline[(i + 2) % n]
        cross = (b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]
        assert cross > 0  # left turn at every vertex
    # The hole (offset 0.5 mm) contains the peg with exactly 0.5 mm to every face.
    hole = peg.outline(0.0005)
    assert all(point_in_polygon(p, hole) for p in outline)
    angles, dists = peg.edges()
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    for k in range(n):
        # vertex k of the hole lies on hole edge lines k and k+1
        assert normals[k] @ hole[k] == pytest.approx(dists[k] + 0.0005, abs=1e-12)


def test_support_polygon_unit_square():
    angles = np.array([0, math.pi / 2, math.pi, 3 * math.pi / 2])
    verts = support_polygon(angles, np.ones(4))
    np.testing.assert_allclose(verts, [[1, 1], [-1, 1], [-1, -1], [1, -1]], atol=1e-12)


def test_wall_strips_lie_outside_the_hole_and_touch_its_edges():
    hole = PegGeometry("square", 0.03).outline(0.001)
    strips = hole_wall_strips(hole, thickness=0.035)
    assert len(strips) == 4
    for s in strips:
        # Inner face 16 mm from the axis, outer face 51 mm; mitred length 32 + 2 * 35 mm.
        assert math.hypot(*s.centre) == pytest.approx(0.016 + 0.0175, abs=1e-12)
        assert s.half_thickness == pytest.approx(0.0175)
        assert 2 * s.half_length == pytest.approx(0.032 + 2 * 0.035, abs=1e-12)
