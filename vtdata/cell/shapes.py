"""Peg outlines and the convex pieces that build a tight hole around them.

Everything here is pure geometry in metres, in the hole frame: x and y on the
box's top face, z up. A peg outline is a convex polygon, counter-clockwise,
centred on the peg axis. The hole for a peg is the same outline offset outward
by half the diametral clearance; MuJoCo collides meshes by their convex hull,
so the hole is made of one box per edge of that offset outline (a "wall
strip"), each lying outside its edge, mitred so the strips close the ring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PEG_SHAPES = ("round", "square", "triangle", "semicircle", "hexagon")

# Number of edges used where a shape has a curved side.
ROUND_SEGMENTS = 32
ARC_SEGMENTS = 16


def support_polygon(normal_angles: np.ndarray, distances: np.ndarray) -> np.ndarray:
    """Convex polygon bounded by the lines {p : n_k . p = h_k}, vertices counter-clockwise.

    normal_angles: outward edge normals (radians), strictly increasing over less
    than one turn; distances: h_k, the signed distance of each edge line from
    the origin (m). Vertex k joins edge k and edge k+1. Offsetting every
    distance by the same amount gives the exact parallel offset of the polygon.
    """
    n = np.stack([np.cos(normal_angles), np.sin(normal_angles)], axis=1)
    verts = []
    for k in range(len(n)):
        a = np.stack([n[k], n[(k + 1) % len(n)]])
        b = np.array([distances[k], distances[(k + 1) % len(n)]])
        verts.append(np.linalg.solve(a, b))
    return np.array(verts)


def _regular(n_edges: int, first_normal: float, apothem: float):
    angles = first_normal + 2 * math.pi * np.arange(n_edges) / n_edges
    return angles, np.full(n_edges, apothem)


@dataclass(frozen=True)
class PegGeometry:
    """Cross-section of one peg.

    size: the shape's characteristic width in metres: side of the square and
    the triangle, diameter of the round peg and of the semicircle's disc,
    across-flats of the hexagon. The peg axis (the outline's origin) is the
    centre of the regular shapes and the middle of the semicircle's bounding
    box; every outline is symmetric about x = 0.
    """

    shape: str
    size: float

    def edges(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward edge normals (radians, CCW) and their distances from the peg axis (m)."""
        s = self.size
        if self.shape == "square":
            return _regular(4, 0.0, s / 2)
        if self.shape == "hexagon":
            return _regular(6, 0.0, s / 2)
        if self.shape == "triangle":
            return _regular(3, -math.pi / 2, s / (2 * math.sqrt(3)))
        if self.shape == "round":
            return _regular(ROUND_SEGMENTS, 0.0, s / 2)
        if self.shape == "semicircle":
            # Disc of radius r centred at (0, -r/2), flat side through its centre.
            r = s / 2
            arc = math.pi * np.arange(ARC_SEGMENTS + 1) / ARC_SEGMENTS
            centre_y = -r / 2
            angles = np.concatenate([[-math.pi / 2], arc])
            dists = np.concatenate([[-centre_y], r + np.sin(arc) * centre_y])
            return angles, dists
        raise ValueError(f"unknown peg shape {self.shape!r}; choose one of {', '.join(PEG_SHAPES)}")

    def outline(self, offset: float = 0.0) -> np.ndarray:
        """Counter-clockwise outline (N x 2, metres), every edge pushed outward by `offset`."""
        angles, dists = self.edges()
        return support_polygon(angles, dists + offset)

    @property
    def inscribed_radius(self) -> float:
        """Distance from the peg axis to its nearest side (m)."""
        return float(self.edges()[1].min())


def polygon_inscribed_radius(poly: np.ndarray) -> float:
    """Distance from the origin to the nearest edge line of a convex CCW polygon."""
    dists = [_edge_line_distance(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]
    return float(min(dists))


def _edge_line_distance(p0: np.ndarray, p1: np.ndarray) -> float:
    d = p1 - p0
    normal = np.array([d[1], -d[0]]) / np.linalg.norm(d)  # outward for CCW
    return float(np.dot(p0, normal))


def point_in_polygon(point: np.ndarray, poly: np.ndarray) -> bool:
    """Whether a 2-D point lies inside (or on) a convex CCW polygon."""
    for i in range(len(poly)):
        p0, p1 = poly[i], poly[(i + 1) % len(poly)]
        d = p1 - p0
        if d[0] * (point[1] - p0[1]) - d[1] * (point[0] - p0[0]) < -1e-12:
            return False
    return True


@dataclass(frozen=True)
class WallStrip:
    """One box of the hole's wall, in the hole frame.

    centre (x, y) in metres, yaw in radians, half sizes (along the edge, across
    the edge) in metres.
    """

    centre: tuple[float, float]
    yaw: float
    half_length: float
    half_thickness: float


def hole_wall_strips(hole_outline: np.ndarray, thickness: float) -> list[WallStrip]:
    """Boxes of `thickness` lying outside each edge of a convex CCW outline, mitred at the corners."""
    n = len(hole_outline)
    strips = []
    for i in range(n):
        p0, p1 = hole_outline[i], hole_outline[(i + 1) % n]
        d = p1 - p0
        length = float(np.linalg.norm(d))
        u = d / length
        outward = np.array([u[1], -u[0]])
        # Turning angle at each end: the miter needs thickness * tan(angle / 2).
        u_prev = hole_outline[i] - hole_outline[i - 1]
        u_next = hole_outline[(i + 2) % n] - p1
        ext0 = thickness * math.tan(_turn(u_prev, d) / 2)
        ext1 = thickness * math.tan(_turn(d, u_next) / 2)
        centre_along = (-ext0 + length + ext1) / 2
        centre = p0 + u * centre_along + outward * thickness / 2
        strips.append(
            WallStrip(
                centre=(float(centre[0]), float(centre[1])),
                yaw=math.atan2(u[1], u[0]),
                half_length=(length + ext0 + ext1) / 2,
                half_thickness=thickness / 2,
            )
        )
    return strips


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle from direction a to direction b (radians)."""
    cos = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.acos(max(-1.0, min(1.0, cos)))
