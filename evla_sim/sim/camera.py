"""The wrist camera: lazy MuJoCo rendering of linear radiance, and how often to render.

Rendering never touches the physics: the camera keeps its own `MjData`, sets its `qpos` to a
recorded physics state, computes kinematics and renders. So the trajectory does not depend on
how many renders a step gets (and a headless test can step without a GL context at all).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class RenderSchedule:
    """Renders per control step, adapted to motion: enough renders that the image moves by at
    most ``px_per_render`` pixels between two of them (estimated from the camera's rotation and
    translation and the objects' motion over the step, at a reference depth), clipped to
    [min_renders_per_step, max_renders_per_step]. Fewer renders when camera and objects are
    still; the DVS interpolates log intensity linearly between renders."""

    min_renders_per_step: int = 1
    max_renders_per_step: int = 8
    px_per_render: float = 2.0
    depth_ref_m: float = 0.15

    def __post_init__(self):
        lo, hi = self.min_renders_per_step, self.max_renders_per_step
        if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
            raise ValueError(
                f"renders per step must be integers with 1 <= min <= max; got min={lo!r}, max={hi!r}"
            )
        if not self.px_per_render > 0 or not self.depth_ref_m > 0:
            raise ValueError(
                f"px_per_render and depth_ref_m must be > 0; got {self.px_per_render!r}, {self.depth_ref_m!r}"
            )

    def renders(self, motion_px: float) -> int:
        n = math.ceil(motion_px / self.px_per_render) if motion_px > 0 else 1
        return int(min(max(n, self.min_renders_per_step), self.max_renders_per_step))


def rotation_angle_rad(r0: np.ndarray, r1: np.ndarray) -> float:
    """Angle of the rotation taking orientation r0 to r1 (3x3 or flat 9), radians."""
    c = (np.trace(r0.reshape(3, 3).T @ r1.reshape(3, 3)) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


class WristCamera:
    """Renders the model's named camera at a given physics state, as linear radiance.

    The MuJoCo renderer (an OpenGL context) is created on the first render, never in
    ``__init__``, so the owner stays picklable until then (``AsyncVectorEnv``). MuJoCo applies
    no gamma: its 8-bit output, divided by 255, is used as relative linear radiance.
    """

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int):
        self.model = model
        self.camera = camera
        self.camera_id = int(model.camera(camera).id)
        self.width, self.height = int(width), int(height)
        self._data = mujoco.MjData(model)
        self._renderer: mujoco.Renderer | None = None
        fovy = math.radians(float(model.cam_fovy[self.camera_id]))
        self.focal_px = (self.height / 2.0) / math.tan(fovy / 2.0)
        """Focal length in pixels (from the vertical field of view and the image height)."""
        self._radiance = np.empty((self.height, self.width, 3), np.float32)

    @property
    def horizontal_fov_deg(self) -> float:
        return math.degrees(2.0 * math.atan((self.width / 2.0) / self.focal_px))

    def _set_state(self, qpos: np.ndarray) -> None:
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_camlight(self.model, self._data)

    def pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera position (3,) m and orientation (9,) in the world at ``qpos``."""
        self._set_state(qpos)
        return self._data.cam_xpos[self.camera_id].copy(), self._data.cam_xmat[self.camera_id].copy()

    def render_uint8(self, qpos: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB image at ``qpos`` (a new array)."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._set_state(qpos)
        self._renderer.update_scene(self._data, camera=self.camera_id)
        return self._renderer.render()

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """(H, W, 3) float32 relative radiance in [0, 1] at ``qpos``; an internal buffer,
        overwritten by the next call."""
        return np.multiply(self.render_uint8(qpos), np.float32(1.0 / 255.0), out=self._radiance)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        if self._renderer is not None:
            raise TypeError("a WristCamera with a live renderer cannot be pickled")
        state = self.__dict__.copy()
        state["_data"] = None
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._data = mujoco.MjData(self.model)
