"""L515-like RGB-D camera rendered offscreen by MuJoCo (one render, colour and depth read back).

The caller chooses the OpenGL backend before MuJoCo is imported (``MUJOCO_GL=egl``
for headless machines); this module reads no environment variables.

Conventions
- ``K = (fx, fy, cx, cy)`` in pixels with pixel centres at integer coordinates
  (OpenCV convention): ``u = fx * X/Z + cx``, ``v = fy * Y/Z + cy``.
- Camera axes: x right, y down, z forward (optical axis). ``T_world_camera`` maps
  camera coordinates to world coordinates.
- Depth is planar (distance along the optical axis) in metres; outside
  ``[depth_min_m, depth_max_m]`` it is 0 ("no return").
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import mujoco
import numpy as np

from common.params import POSITIVE, Int, Num, Params, param

# MuJoCo cameras look along -z with y up; ours look along +z with y down.
_MJ_TO_OPTICAL = np.diag([1.0, -1.0, -1.0])
# Grid of a floor drawn as a finite plane (m): MuJoCo lights planes per vertex of this grid
FLOOR_GRID_M = 1.0


@dataclasses.dataclass(frozen=True)
class SimCameraParams(Params):
    """The camera parameters a config file sets; ``services.sim.config.SimConfig`` derives
    from this, so each has one name, one default and one limit."""

    SECTION: ClassVar[str] = "sim"
    width_px: int = param(640, Int(16, 4096))
    height_px: int = param(480, Int(16, 4096))
    fovy_deg: float = param(55.0, Num(10.0, 150.0))  # vertical field of view
    depth_min_m: float = param(0.25, POSITIVE)  # outside [min, max] the depth is 0
    depth_max_m: float = param(9.0, POSITIVE)

    def validate(self) -> None:
        self.require(
            self.depth_min_m < self.depth_max_m, "depth_min_m", "must be below depth_max_m"
        )


@dataclasses.dataclass(frozen=True)
class CameraSpec(SimCameraParams):
    """The rendered camera: the configurable parameters plus the renderer's own."""

    hidden_geom_groups: tuple[int, ...] = (2,)
    msaa_samples: int = 0  # 0: no anti-aliasing (like a real sensor; 2.5x faster on CPU)
    skybox: bool = True

    def intrinsics(self) -> tuple[float, float, float, float]:
        fy = 0.5 * self.height_px / math.tan(math.radians(self.fovy_deg) / 2.0)
        return (fy, fy, (self.width_px - 1) / 2.0, (self.height_px - 1) / 2.0)


def bound_infinite_planes(model: mujoco.MjModel, far_m: float) -> list[int]:
    """Draw each infinite plane (size 0 0) of the world as a finite one reaching ``far_m``
    past the model's extent in every direction; returns the planes changed.

    Only the drawing changes: MuJoCo collides with a plane as an infinite one whatever its
    size (tests/test_sim_core.py). On a CPU (llvmpipe) MuJoCo's infinite plane costs
    about 9 ms a frame whatever the image size, two thirds of a 320x240 render; the
    finite one about 1 ms. Within the far clip the two look the same, except that the
    infinite one fades into a bright band at the horizon, which a real floor does not.
    """
    reach = float(model.stat.extent) + far_m  # the extent is about the model's diagonal
    changed = []
    for g in range(model.ngeom):
        size = model.geom_size[g]
        if (
            model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE
            and model.geom_bodyid[g] == 0
            and size[0] <= 0
            and size[1] <= 0
        ):
            # about its own origin (moving it would move its texture)
            # and whole metres, so that a texture repeated n times a metre keeps its phase
            off = float(np.hypot(*(model.stat.center[:2] - model.geom_pos[g][:2])))
            half = float(math.ceil(off + reach))
            model.geom_size[g] = (half, half, FLOOR_GRID_M)
            changed.append(g)
    return changed


def camera_pose(data: mujoco.MjData, cam_id: int) -> np.ndarray:
    """``T_world_camera`` (4x4, float64) of MuJoCo camera ``cam_id`` in optical axes."""
    t = np.eye(4)
    t[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ _MJ_TO_OPTICAL
    t[:3, 3] = data.cam_xpos[cam_id]
    return t


class RgbdRenderer:
    """Offscreen renderer for one model camera.

    ``capture(data)`` copies what is to be drawn into a scene (fast, needs ``data``);
    ``draw()`` renders that scene and returns ``(rgb, depth)`` (slow, does not touch
    ``data``), so a caller may step physics between the two. Both must run on the
    thread that created the renderer.
    """

    def __init__(
        self, model: mujoco.MjModel, camera_name: str, spec: CameraSpec, max_geoms: int = 4000
    ):
        self.spec = spec
        self.cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.cam_id < 0:
            raise ValueError(f"model has no camera {camera_name!r}")
        model.cam_fovy[self.cam_id] = spec.fovy_deg
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, spec.width_px)
        model.vis.global_.offheight = max(model.vis.global_.offheight, spec.height_px)
        extent = float(model.stat.extent)
        model.vis.map.znear = 0.5 * spec.depth_min_m / extent
        model.vis.map.zfar = 2.0 * spec.depth_max_m / extent
        model.vis.quality.offsamples = spec.msaa_samples
        self._near = model.vis.map.znear * extent
        self._far = model.vis.map.zfar * extent
        bound_infinite_planes(model, self._far)
        self._model = model
        self._gl = mujoco.GLContext(spec.width_px, spec.height_px)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._scene = mujoco.MjvScene(model, maxgeom=max_geoms)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(spec.skybox)
        self._opt = mujoco.MjvOption()
        for g in spec.hidden_geom_groups:
            self._opt.geomgroup[g] = 0
        self._opt.sitegroup[:] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.cam_id
        self._rect = mujoco.MjrRect(0, 0, spec.width_px, spec.height_px)
        self._rgb = np.empty((spec.height_px, spec.width_px, 3), np.uint8)
        self._zbuf = np.empty((spec.height_px, spec.width_px), np.float32)
        self.captured_pose: np.ndarray | None = None

    def capture(self, data: mujoco.MjData) -> np.ndarray:
        """Snapshot the scene as seen now; returns ``T_world_camera`` at this instant."""
        mujoco.mjv_updateScene(
            self._model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        self.captured_pose = camera_pose(data, self.cam_id)
        return self.captured_pose

    def draw(self) -> tuple[np.ndarray, np.ndarray]:
        """Render the captured scene: ``rgb`` uint8 HxWx3, ``depth`` float32 HxW metres."""
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, self._zbuf, self._rect, self._ctx)
        rgb = np.flipud(self._rgb).copy()
        zf = np.flipud(self._zbuf)
        near, far = self._near, self._far
        depth = (near * far / (zf * (far - near) + near)).astype(np.float32)
        depth[(depth < self.spec.depth_min_m) | (depth > self.spec.depth_max_m)] = 0.0
        return rgb, depth

    def close(self) -> None:
        if self._ctx is not None:
            self._ctx.free()
            self._ctx = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None
