"""Fast software rendering of FrankaKitchen: no shadows, no reflections, no multisampling.

FrankaKitchen's model asks for 4096-pixel shadow maps, reflections and 8x multisampling. Without
a GPU (Mesa's EGL in software) that costs 1.7 to 2.8 s per frame at any size. With the scene's
shadow and reflection flags off and `offsamples = 0` a frame takes tens of milliseconds
(`benchmarks/kitchen_render.py`), so the toolkit renders that way everywhere: the datasets'
images, the online image observations and the value's goal image, always through this class.

One `KitchenRenderer` per environment (so one per worker process): a renderer holds an OpenGL
context, which must not be shared across processes.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from viva_lerobot.errors import VivaError


@dataclass(frozen=True)
class KitchenCamera:
    """A fixed free camera (MuJoCo's orbit parameters) that shows both cabinets and the gripper.

    Behind the robot, looking into the kitchen (about +y) and down: the two cabinets fill the top
    of the frame (the hinge cabinet left, the slide cabinet right), the arm reaches up into it.
    """

    lookat: tuple[float, float, float] = (-0.2, 0.45, 2.4)
    distance: float = 1.6
    azimuth: float = 100.0
    elevation: float = -30.0

    def as_dict(self) -> dict:
        return asdict(self)


# What the dataset cards say about how their images were made (one place for the words).
RENDER_NOTE = ("rendered with mujoco.Renderer (EGL/software) with the scene's shadow and reflection flags "
               "off (mjRND_SHADOW, mjRND_REFLECTION) and model.vis.quality.offsamples = 0, from a fixed free "
               "camera; FrankaKitchen's own renderer would draw 4096-px shadow maps and reflections")


def no_gl_context_message(error: BaseException) -> str:
    """The one-line error for a MuJoCo renderer that could not make an OpenGL context."""
    import os

    backend = os.environ.get("MUJOCO_GL")
    now = f"MUJOCO_GL={backend}" if backend else "MUJOCO_GL is not set (MuJoCo then tries a window through GLFW)"
    return (f"MuJoCo could not make an OpenGL context to render the kitchen images ({type(error).__name__}: "
            f"{error}); {now}. On a machine without a display set MUJOCO_GL=egl (Debian packages libegl1 "
            "libegl-mesa0) or MUJOCO_GL=osmesa (libosmesa6) before the command")


def _share_llvmpipe_threads() -> None:
    """Give Mesa's software rasteriser (llvmpipe, EGL without a GPU) this process's share of the cores.

    llvmpipe starts one rasteriser thread per core by default; beside other busy processes (a sweep's
    runs, a trainer) those threads wait on each other, and a 64 px kitchen frame took 37 ms with them
    against 19 ms with LP_NUM_THREADS=0 (rasterise in the calling thread) on a 2-core AMD EPYC with the
    other core busy (benchmarks/kitchen_render.py). It must be set before the first GL context of the
    process is made; a value the user set is kept."""
    import os

    import torch

    share = torch.get_num_threads()
    os.environ.setdefault("LP_NUM_THREADS", "0" if share <= 1 else str(share))


HIDDEN_GROUP = 5  # a geom group that mujoco.MjvOption's defaults do not draw


class KitchenRenderer:
    """Renders `data` of `model` from a fixed camera to (H, W, 3) uint8."""

    def __init__(self, model, height: int, width: int | None = None, camera: KitchenCamera | None = None,
                 cull: bool = True):
        import mujoco

        self._mujoco = mujoco
        _share_llvmpipe_threads()
        width = height if width is None else width
        # Multisampling off before the context is made: it sizes the offscreen framebuffer.
        model.vis.quality.offsamples = 0
        self.height, self.width = height, width
        self.camera = camera or KitchenCamera()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._cam.lookat[:] = self.camera.lookat
        self._cam.distance = self.camera.distance
        self._cam.azimuth = self.camera.azimuth
        self._cam.elevation = self.camera.elevation
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        except (mujoco.FatalError, AttributeError, ImportError) as e:
            # MuJoCo's own messages ("gladLoadGL error", "an OpenGL platform library has not been loaded", an
            # AttributeError from a half-made OSMesa context) do not say what to do.
            raise VivaError(no_gl_context_message(e)) from e
        self._model = model
        # cull: leave out geoms wholly outside the view (the same image, less work; `_outside_view`).
        self.cull = cull
        self._frustum = None
        # A margin on each bounding sphere; planes (radius 0: unbounded) and hidden groups are never culled.
        self._radius = np.asarray(model.geom_rbound, np.float64) * 1.05 + 1e-3
        self._cullable = (np.asarray(model.geom_type) != mujoco.mjtGeom.mjGEOM_PLANE) & (np.asarray(model.geom_rbound) > 0)

    def render(self, data) -> np.ndarray:
        flags = self._mujoco.mjtRndFlag
        r = self._renderer
        hidden = self._outside_view(data) if self.cull else None
        if hidden is not None and hidden.size:
            # Geoms in a group the scene option does not draw are left out of the scene; the groups are put
            # back at once (geom_group is a drawing attribute only: contacts use contype / conaffinity).
            model = self._model
            groups = model.geom_group[hidden].copy()
            model.geom_group[hidden] = HIDDEN_GROUP
            try:
                r.update_scene(data, camera=self._cam)
            finally:
                model.geom_group[hidden] = groups
        else:
            r.update_scene(data, camera=self._cam)
        # update_scene resets the scene flags from the model's defaults: turn them off every frame.
        r.scene.flags[flags.mjRND_SHADOW] = 0
        r.scene.flags[flags.mjRND_REFLECTION] = 0
        if self.cull and self._frustum is None:  # the fixed camera's frame, as MuJoCo computed it
            self._set_frustum(r.scene.camera[0])
        return r.render()  # a fresh (H, W, 3) uint8 array

    # --- leaving out what the camera cannot see -------------------------------------------------
    # FrankaKitchen's meshes have ~140k triangles (the arm's links ~100k), and a software renderer
    # transforms every vertex of every drawn geom before it clips, so a frame costs about the same at
    # 64 px as at 128 px. A geom whose bounding sphere lies wholly outside the camera's view frustum
    # draws no pixel (shadows and reflections are off), so leaving it out gives the same image, bit for
    # bit (tests/test_kitchen.py renders both ways over random arm poses), at less cost.
    def _set_frustum(self, cam) -> None:
        pos, fwd, up = (np.asarray(v, np.float64) for v in (cam.pos, cam.forward, cam.up))
        right = np.cross(fwd, up)
        tan_v = cam.frustum_top / cam.frustum_near  # half-height per unit of depth
        tan_h = tan_v * self.width / self.height  # frustum_width 0: MuJoCo takes the viewport's aspect
        a_v, a_h = np.arctan(tan_v), np.arctan(tan_h)
        self._frustum = (pos, np.stack([right, up, fwd]), np.sin(a_v), np.cos(a_v), np.sin(a_h), np.cos(a_h),
                         float(cam.frustum_near))

    def _outside_view(self, data) -> np.ndarray | None:
        if self._frustum is None:
            return None
        pos, basis, sv, cv, sh, ch, near = self._frustum
        x, y, z = basis @ (data.geom_xpos - pos).T  # camera frame: right, up, forward
        r = self._radius
        outside = ((z * sv - y * cv < -r) | (z * sv + y * cv < -r) | (z * sh - x * ch < -r) | (z * sh + x * ch < -r)
                   | (z < near - r))
        return np.flatnonzero(outside & self._cullable)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):
        # Closing here, while the EGL module still exists, avoids the errors MuJoCo prints when the
        # context is freed during interpreter shutdown.
        try:
            self.close()
        except (AttributeError, TypeError, RuntimeError):  # interpreter shutdown: EGL already torn down
            pass
