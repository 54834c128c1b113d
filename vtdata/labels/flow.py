"""Optical flow caused by the action, computed from the simulator's kinematics (no image matching).

Lee et al. (2019) train the representation to predict the optical flow that the
next action causes. In simulation that flow is known exactly: every pixel sees a
point on a rigid body, the body's pose at t and t+1 is known, so the point can
be moved with its body and re-projected.

Conventions (MuJoCo / OpenGL camera):

- The camera looks along its own -z axis; x points right and y points up in
  the image. Image row 0 is the TOP row.
- Pixel (row r, col c) has its centre at u = c + 0.5, v = r + 0.5 (pixels).
- Depth d (m) is the distance along the optical axis, so the camera-frame point
  seen at pixel (u, v) is  x = (u - cx) / fx * d,  y = -(v - cy) / fy * d,  z = -d,
  and a camera-frame point (x, y, z) with z < 0 projects to
  u = cx + fx * x / (-z),  v = cy - fy * y / (-z).
- Flow is (du, dv) = (u1 - u0, v1 - v0) in pixels: channel 0 along columns
  (positive to the right), channel 1 along rows (positive downwards).
- Sampling "at" a continuous image position (u, v) means the pixel that
  contains it: column floor(u), row floor(v).
"""

from __future__ import annotations

import numpy as np

__all__ = ["flow_from_kinematics", "warp_backward", "photometric_error"]

# Bodies with index < 0 ("no geometry": the sky) and index 0 (the world) never move.
WORLD_BODY = 0


def _check_intrinsics(intrinsics) -> tuple[float, float, float, float]:
    k = np.asarray(intrinsics, dtype=np.float64)
    if k.shape != (3, 3):
        raise ValueError(f"intrinsics must be a (3, 3) pinhole matrix, got shape {k.shape}")
    if not np.all(np.isfinite(k)):
        raise ValueError(f"intrinsics must be finite, got {k.tolist()}")
    # The back-projection below inverts K in closed form: no skew, last row (0, 0, 1).
    if k[0, 1] != 0 or k[1, 0] != 0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise ValueError(
            f"intrinsics must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {k.tolist()}"
        )
    fx, fy = float(k[0, 0]), float(k[1, 1])
    if not (fx > 0 and fy > 0):
        raise ValueError(f"intrinsics focal lengths must be > 0 pixels, got fx={fx}, fy={fy}")
    return fx, fy, float(k[0, 2]), float(k[1, 2])


def _check_transforms(name: str, t, shape: tuple) -> np.ndarray:
    a = np.asarray(t, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    if not np.array_equal(a[..., 3, :], np.broadcast_to([0.0, 0.0, 0.0, 1.0], a[..., 3, :].shape)):
        raise ValueError(f"{name} must be homogeneous transforms with last row (0, 0, 0, 1)")
    return a


def flow_from_kinematics(
    depth0: np.ndarray,
    body0: np.ndarray,
    poses0: np.ndarray,
    poses1: np.ndarray,
    intrinsics: np.ndarray,
    cam_to_world: np.ndarray,
    depth1: np.ndarray | None = None,
    occlusion_tol: float = 0.005,
) -> tuple[np.ndarray, np.ndarray]:
    """Flow of every pixel from t to t+1, from the rigid motion of the body it sees.

    Args:
        depth0: (H, W) float, metres along the optical axis at time t.
        body0: (H, W) integer, the body seen at each pixel at t: an index into
            poses0/poses1. 0 is the world and -1 is "no geometry" (sky); both are static.
        poses0, poses1: (B, 4, 4) float, world-from-body transforms (m) of every
            body at t and at t+1 (B >= 1; row 0 is the world).
        intrinsics: (3, 3) pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (pixels).
        cam_to_world: (4, 4) world-from-camera transform (m), the same at t and t+1
            (the camera is fixed).
        depth1: optional (H, W) float, the depth image (m) at t+1, for occlusion.
        occlusion_tol: m, >= 0. A point is occluded at t+1 when its depth then
            exceeds depth1 at the pixel it lands in by more than this.

    Returns:
        flow: (H, W, 2) float32, pixels: (du along columns, dv along rows).
            Exactly 0 on static pixels, and set to 0 where `valid` is False
            (there it carries no information).
        valid: (H, W) bool. False where the moved point leaves the image, lands
            on or behind the camera plane, has a non-finite or non-positive depth
            at t (moving bodies only), or (with depth1) is occluded at t+1.

    Static pixels (sky, world, and bodies whose pose is bit-for-bit unchanged)
    get exactly zero flow without any arithmetic, so round-off cannot make a
    static scene "move". They are valid, except that the occlusion test (when
    depth1 is given) applies to every pixel: a static background pixel that a
    moving body covers at t+1 (depth0 - depth1 > occlusion_tol at that pixel)
    is not visible at t+1, so its zero flow cannot be checked against the
    next image, and it is masked like any other occluded pixel.
    """
    depth0 = np.asarray(depth0)
    if depth0.ndim != 2:
        raise ValueError(f"depth0 must be an (H, W) image, got shape {depth0.shape}")
    h, w = depth0.shape
    body0 = np.asarray(body0)
    if body0.shape != (h, w):
        raise ValueError(f"body0 must have depth0's shape {(h, w)}, got {body0.shape}")
    if not np.issubdtype(body0.dtype, np.integer):
        raise ValueError(f"body0 must hold integer body indices, got dtype {body0.dtype}")
    poses0 = np.asarray(poses0, dtype=np.float64)
    if poses0.ndim != 3 or poses0.shape[0] < 1:
        raise ValueError(f"poses0 must have shape (B, 4, 4) with B >= 1, got {poses0.shape}")
    n_bodies = poses0.shape[0]
    poses0 = _check_transforms("poses0", poses0, (n_bodies, 4, 4))
    poses1 = _check_transforms("poses1", poses1, (n_bodies, 4, 4))
    fx, fy, cx, cy = _check_intrinsics(intrinsics)
    cam_to_world = _check_transforms("cam_to_world", cam_to_world, (4, 4))
    if depth1 is not None:
        depth1 = np.asarray(depth1)
        if depth1.shape != (h, w):
            raise ValueError(f"depth1 must have depth0's shape {(h, w)}, got {depth1.shape}")
    occlusion_tol = float(occlusion_tol)
    if not occlusion_tol >= 0:
        raise ValueError(f"occlusion_tol must be >= 0 metres, got {occlusion_tol}")
    if body0.size:
        lo, hi = int(body0.min()), int(body0.max())
        if lo < -1 or hi >= n_bodies:
            raise ValueError(f"body0 indices must lie in [-1, {n_bodies - 1}] (B = {n_bodies}), got [{lo}, {hi}]")

    flow = np.zeros((h, w, 2), dtype=np.float32)
    valid = np.ones((h, w), dtype=bool)

    # Which bodies moved: exact comparison, so an untouched body gives exactly zero flow.
    moved = ~np.all(poses0 == poses1, axis=(1, 2))
    moved[WORLD_BODY] = False
    # Lookup table shifted by one so that index -1 (sky) maps to a "static" entry.
    moving_px = np.concatenate(([False], moved))[body0.astype(np.intp) + 1]

    if moving_px.any():
        # Each body's motion expressed in the camera frame:
        #   p1_cam = world_to_cam @ poses1[b] @ inv(poses0[b]) @ cam_to_world @ p0_cam.
        world_to_cam = np.linalg.inv(cam_to_world)
        ids = np.flatnonzero(moved)
        motion_cam = world_to_cam @ poses1[ids] @ np.linalg.inv(poses0[ids]) @ cam_to_world
        lut = np.full(n_bodies, -1, dtype=np.intp)
        lut[ids] = np.arange(ids.size)

        rows, cols = np.nonzero(moving_px)
        d0 = depth0[rows, cols].astype(np.float64)
        u0 = cols + 0.5
        v0 = rows + 0.5
        p0 = np.stack(((u0 - cx) / fx * d0, -(v0 - cy) / fy * d0, -d0), axis=1)
        m = motion_cam[lut[body0[rows, cols]]]  # (n, 4, 4), gathered per pixel
        p1 = np.einsum("nij,nj->ni", m[:, :3, :3], p0) + m[:, :3, 3]

        d1 = -p1[:, 2]  # depth at t+1 along the optical axis
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            u1 = cx + fx * p1[:, 0] / d1
            v1 = cy - fy * p1[:, 1] / d1
        ok = np.isfinite(d0) & (d0 > 0) & (d1 > 0) & np.isfinite(u1) & np.isfinite(v1)
        # Half-open bounds: u1 == W would floor to column W, which does not exist.
        ok &= (u1 >= 0) & (u1 < w) & (v1 >= 0) & (v1 < h)

        if depth1 is not None:
            r1 = np.floor(np.where(ok, v1, 0.0)).astype(np.intp)
            c1 = np.floor(np.where(ok, u1, 0.0)).astype(np.intp)
            ok &= ~(d1 - depth1[r1, c1] > occlusion_tol)

        flow[rows[ok], cols[ok], 0] = u1[ok] - u0[ok]
        flow[rows[ok], cols[ok], 1] = v1[ok] - v0[ok]
        valid[rows, cols] = ok

    if depth1 is not None:
        # Static pixels stay where they are: occluded if something nearer covers them at t+1.
        static = ~moving_px
        with np.errstate(invalid="ignore"):
            covered = depth0.astype(np.float64) - depth1 > occlusion_tol
        valid[static & covered] = False

    return flow, valid


def _check_pair(image, flow, valid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    image = np.asarray(image)
    if image.ndim not in (2, 3):
        raise ValueError(f"images must be (H, W) or (H, W, C), got shape {image.shape}")
    h, w = image.shape[:2]
    flow = np.asarray(flow)
    if flow.shape != (h, w, 2):
        raise ValueError(f"flow must have shape {(h, w, 2)}, got {flow.shape}")
    valid = np.asarray(valid)
    if valid.shape != (h, w) or valid.dtype != bool:
        raise ValueError(f"valid must be a bool array of shape {(h, w)}, got {valid.dtype} {valid.shape}")
    return image, flow, valid


def warp_backward(image1: np.ndarray, flow: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """image1 sampled where each pixel of frame t went: out[r, c] = image1 at (u0 + du, v0 + dv).

    Nearest-neighbour: the target pixel is (floor(v0 + dv), floor(u0 + du)) with
    (u0, v0) = (c + 0.5, r + 0.5), the same rule as the occlusion test in
    flow_from_kinematics, so zero flow samples the pixel itself.

    Args:
        image1: (H, W) or (H, W, C), the image at t+1 (any dtype).
        flow: (H, W, 2) pixels (du along columns, dv along rows).
        valid: (H, W) bool; invalid pixels are not sampled.

    Returns:
        warped: image1's shape and dtype; 0 where not sampled.
        sampled: (H, W) bool, valid and landing inside the image.
    """
    image1, flow, valid = _check_pair(image1, flow, valid)
    h, w = image1.shape[:2]
    rows, cols = np.nonzero(valid)
    c1 = np.floor(cols + 0.5 + flow[rows, cols, 0].astype(np.float64))
    r1 = np.floor(rows + 0.5 + flow[rows, cols, 1].astype(np.float64))
    inside = np.isfinite(c1) & np.isfinite(r1) & (c1 >= 0) & (c1 < w) & (r1 >= 0) & (r1 < h)
    rows, cols = rows[inside], cols[inside]
    warped = np.zeros_like(image1)
    warped[rows, cols] = image1[r1[inside].astype(np.intp), c1[inside].astype(np.intp)]
    sampled = np.zeros((h, w), dtype=bool)
    sampled[rows, cols] = True
    return warped, sampled


def photometric_error(image0: np.ndarray, image1: np.ndarray, flow: np.ndarray, valid: np.ndarray) -> float:
    """Mean |I1(x + flow(x)) - I0(x)| over valid pixels (and channels), in image units.

    A validator's check that a flow label explains the next frame: compare
    photometric_error(I0, I1, flow, valid) with photometric_error(I0, I1,
    zeros, valid) (same mask, zero flow); good flow gives the smaller error.
    Sampling is nearest-neighbour (see warp_backward); valid pixels whose
    target falls outside the image are left out. Images are compared as
    float64, so uint8 images do not wrap around.

    Returns nan when no pixel is both valid and inside the image.
    """
    image0 = np.asarray(image0)
    image1, flow, valid = _check_pair(image1, flow, valid)
    if image0.shape != image1.shape:
        raise ValueError(f"image0 and image1 must have the same shape, got {image0.shape} and {image1.shape}")
    warped, sampled = warp_backward(image1, flow, valid)
    if not sampled.any():
        return float("nan")
    diff = np.abs(warped[sampled].astype(np.float64) - image0[sampled].astype(np.float64))
    return float(diff.mean())
