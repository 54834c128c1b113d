"""Headless offscreen rendering of one fixed camera: RGB and metric depth from a single pass.

MuJoCo picks the GL backend from MUJOCO_GL when it is first imported; vtdata
sets it to "egl" unless the user chose one (see vtdata/__init__.py).
"""

from __future__ import annotations

import os

import mujoco
import numpy as np


# Depth range of the simulated sensor (m): farther pixels (the sky) read MAX_DEPTH.
MAX_DEPTH = 3.0


class CameraRenderer:
    """Renders `camera` at size x size pixels; one render gives both RGB (uint8) and depth (m).

    Depth is the distance along the camera's optical axis, as MuJoCo reports it,
    clipped at MAX_DEPTH.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, size: int):
        self.model = model
        self.size = size
        try:
            self._gl = mujoco.GLContext(size, size)
            self._gl.make_current()
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        except Exception as exc:  # mujoco raises FatalError or a backend's own error
            backend = os.environ.get("MUJOCO_GL", "(unset)")
            raise RuntimeError(
                f"cannot create an offscreen OpenGL context (MUJOCO_GL={backend}): {exc}. Rendering is "
                "headless: set MUJOCO_GL=egl (Debian: libegl1 libopengl0 libgl1-mesa-dri) or "
                "MUJOCO_GL=osmesa (libosmesa6) before mujoco is first imported; importing vtdata "
                "first sets egl. `bash .ci/setup` installs the packages."
            ) from exc
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=500)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = model.camera(camera).id
        self._viewport = mujoco.MjrRect(0, 0, size, size)
        self._rgb = np.zeros((size, size, 3), dtype=np.uint8)
        self._depth = np.zeros((size, size), dtype=np.float32)
        extent = model.stat.extent
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, depth (H, W) float32 metres), rows top to bottom."""
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._rgb, self._depth, self._viewport, self._context)
        # OpenGL's rows run bottom to top; the depth buffer holds z in [0, 1] (non-linear).
        rgb = self._rgb[::-1].copy()
        z = self._depth[::-1]
        depth = self._near / (1.0 - z * (1.0 - self._near / self._far))
        return rgb, np.minimum(depth, MAX_DEPTH).astype(np.float32)

    def render_segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """(H, W) int32: the MuJoCo body id seen at each pixel, -1 where no geometry is (the sky).

        A second pass with MuJoCo's segmentation colouring (each geom drawn in a
        flat colour that encodes its index in the scene), decoded to bodies.
        """
        self._gl.make_current()
        scene = self._scene
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1
        try:
            mujoco.mjr_render(self._viewport, scene, self._context)
            mujoco.mjr_readPixels(self._rgb, None, self._viewport, self._context)
        finally:
            scene.flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 0
            scene.flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 0
        rgb = self._rgb[::-1].astype(np.int32)
        index = rgb[..., 0] + rgb[..., 1] * 256 + rgb[..., 2] * 65536 - 1  # scene geom index, -1: none
        lookup = np.full(scene.ngeom + 1, -1, dtype=np.int32)  # last slot: the background (-1)
        for i in range(scene.ngeom):
            g = scene.geoms[i]
            if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lookup[i] = self.model.geom_bodyid[g.objid]
        index = np.where((index >= 0) & (index < scene.ngeom), index, scene.ngeom)
        return lookup[index]

    def camera_to_world(self, data: mujoco.MjData) -> np.ndarray:
        """4 x 4 world-from-camera transform. The camera looks along its -z, x right, y up."""
        cam = self._camera.fixedcamid
        pose = np.eye(4)
        pose[:3, :3] = data.cam_xmat[cam].reshape(3, 3)
        pose[:3, 3] = data.cam_xpos[cam]
        return pose

    def intrinsics(self) -> np.ndarray:
        """3 x 3 pinhole matrix in pixels: f = (H/2) / tan(fovy/2), principal point at the centre.

        Pixel (row r, col c) has its centre at u = c + 0.5, v = r + 0.5 (row 0 at the top).
        """
        fovy = np.deg2rad(self.model.cam_fovy[self._camera.fixedcamid])
        f = (self.size / 2) / np.tan(fovy / 2)
        c = self.size / 2
        return np.array([[f, 0.0, c], [0.0, f, c], [0.0, 0.0, 1.0]])

    def close(self) -> None:
        """Free the GL objects and the context. MuJoCo frees an MjrContext's objects in whatever GL context
        is current, which is another renderer's after that one was made (or rendered): ours is made current
        for the free, and the previous one restored, so dropping a renderer never blanks another's images."""
        gl, self._gl = getattr(self, "_gl", None), None
        if gl is None:
            return
        context, self._context = getattr(self, "_context", None), None
        try:
            if context is not None:
                with gl.as_current():
                    context.free()
        finally:
            gl.free()

    def __del__(self):  # an env dropped without close(): free in our own context, not in the current one
        try:
            self.close()
        except Exception:  # interpreter shutdown: the GL libraries may already be gone
            pass
