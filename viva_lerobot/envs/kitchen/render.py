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


class KitchenRenderer:
    """Renders `data` of `model` from a fixed camera to (H, W, 3) uint8."""

    def __init__(self, model, height: int, width: int | None = None, camera: KitchenCamera | None = None):
        import mujoco

        self._mujoco = mujoco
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
        self._renderer = mujoco.Renderer(model, height=height, width=width)

    def render(self, data) -> np.ndarray:
        flags = self._mujoco.mjtRndFlag
        r = self._renderer
        r.update_scene(data, camera=self._cam)
        # update_scene resets the scene flags from the model's defaults: turn them off every frame.
        r.scene.flags[flags.mjRND_SHADOW] = 0
        r.scene.flags[flags.mjRND_REFLECTION] = 0
        return r.render()  # a fresh (H, W, 3) uint8 array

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
