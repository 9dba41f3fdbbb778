"""The wrist camera: lazy MuJoCo rendering of linear radiance, and how often to render.

What a rendered value means: MuJoCo applies no gamma, and the scene's lights keep every pixel
below OpenGL's lighting clamp (see :mod:`evla_sim.sim.scene`), so the 8-bit value (DN) is
proportional to radiance: DN x :attr:`WristCamera.radiance_per_dn` (by default
:data:`~evla_sim.sim.scene.RADIANCE_PER_DN`, 1/236.6) is the sensor's relative radiance, 1.0 for a
white surface lying on the table. The env passes it to the sensor with every render.

Rendering never touches the physics: the camera keeps its own `MjData`, sets its `qpos` to a
recorded physics state, computes kinematics and renders. So the trajectory does not depend on
how many renders a step gets (and a headless test can step without a GL context at all).

A process forked from one that has already rendered cannot render: the OpenGL driver's state
does not survive ``fork()`` (with ``MUJOCO_GL=egl`` on Mesa's llvmpipe the child's first render
hangs, waiting for rasteriser threads that exist only in the parent). So
:meth:`WristCamera.render_uint8` raises ``RuntimeError`` there instead, whatever the backend;
start such workers with the "spawn" or "forkserver" method.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np

from evla_sim.sim.scene import RADIANCE_PER_DN
from evla_sim.values import is_finite_real, is_integer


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
        if not (is_integer(lo) and is_integer(hi) and 1 <= lo <= hi):
            raise ValueError(f"renders per step must be integers with 1 <= min <= max; got min={lo!r}, max={hi!r}")
        if not (_is_positive_number(self.px_per_render) and _is_positive_number(self.depth_ref_m)):
            raise ValueError(
                f"px_per_render and depth_ref_m must be finite numbers > 0; got {self.px_per_render!r}, "
                f"{self.depth_ref_m!r}"
            )

    def renders(self, motion_px: float) -> int:
        n = math.ceil(motion_px / self.px_per_render) if motion_px > 0 else 1
        return int(min(max(n, self.min_renders_per_step), self.max_renders_per_step))


def _is_positive_number(value) -> bool:
    return is_finite_real(value) and value > 0


def rotation_angle_rad(r0: np.ndarray, r1: np.ndarray) -> float:
    """Angle of the rotation taking orientation r0 to r1 (3x3 or flat 9), radians."""
    c = (np.trace(r0.reshape(3, 3).T @ r1.reshape(3, 3)) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


_rendered_in_pid: int | None = None
"""The process whose first WristCamera render initialised the OpenGL driver (None: none yet);
inherited by forked children, which then cannot render."""


def _check_can_render() -> None:
    if _rendered_in_pid is not None and _rendered_in_pid != os.getpid():
        raise RuntimeError(
            f"cannot render in process {os.getpid()}: it was forked from process {_rendered_in_pid}, "
            "which had already rendered, and the OpenGL driver's state does not survive fork() (the "
            "render would hang). Start worker processes with the 'spawn' or 'forkserver' method, e.g. "
            "gym.make_vec(..., vectorization_mode='async', vector_kwargs={'context': 'spawn'}), or "
            "create them before anything renders."
        )


class WristCamera:
    """Renders the model's named camera at a given physics state, as linear radiance.

    The MuJoCo renderer (an OpenGL context) is created on the first render, never in
    ``__init__``, so the owner stays picklable until then (``AsyncVectorEnv``). MuJoCo applies
    no gamma: its 8-bit output times :attr:`radiance_per_dn` is relative linear radiance, as
    long as the model's lights keep every pixel below the lighting clamp (the tabletop scenes'
    do, with headroom: see :mod:`evla_sim.sim.scene`).

    Args:
        radiance_per_dn: relative radiance of one step of the 8-bit render; the default,
            :data:`~evla_sim.sim.scene.RADIANCE_PER_DN`, is the tabletop scenes' calibration
            (a white surface on the table is radiance 1).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        width: int,
        height: int,
        radiance_per_dn: float = RADIANCE_PER_DN,
    ):
        if not _is_positive_number(radiance_per_dn):
            raise ValueError(f"radiance_per_dn must be a finite number > 0; got {radiance_per_dn!r}")
        self.model = model
        self.camera = camera
        self.radiance_per_dn = float(radiance_per_dn)
        """Relative radiance of one DN of :meth:`render_uint8`'s output (feed it to the sensor)."""
        self.camera_id = int(model.camera(camera).id)
        self.width, self.height = int(width), int(height)
        self._data = mujoco.MjData(model)
        self._renderer: mujoco.Renderer | None = None
        fovy = math.radians(float(model.cam_fovy[self.camera_id]))
        self.focal_px = (self.height / 2.0) / math.tan(fovy / 2.0)
        """Focal length in pixels (from the vertical field of view and the image height)."""

    def _set_state(self, qpos: np.ndarray) -> None:
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self._data)
        mujoco.mj_camlight(self.model, self._data)

    def pose(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera position (3,) m and orientation (9,) in the world at ``qpos``."""
        self._set_state(qpos)
        return self._data.cam_xpos[self.camera_id].copy(), self._data.cam_xmat[self.camera_id].copy()

    def render_uint8(self, qpos: np.ndarray) -> np.ndarray:
        """(H, W, 3) uint8 RGB image at ``qpos`` (a new array), linear: value x
        :attr:`radiance_per_dn` is relative radiance.

        Raises:
            RuntimeError: in a process forked from one that had already rendered (see the module
                docstring), instead of hanging.
        """
        global _rendered_in_pid
        if self._renderer is None:
            _check_can_render()
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
            if _rendered_in_pid is None:
                _rendered_in_pid = os.getpid()
        self._set_state(qpos)
        self._renderer.update_scene(self._data, camera=self.camera_id)
        return self._renderer.render()

    def gl_renderer(self) -> str | None:
        """The OpenGL renderer that draws this camera's images (``GL_RENDERER``): e.g.
        "llvmpipe (LLVM 15.0.6, 256 bits)" for Mesa's CPU rasteriser, or the GPU's name when
        EGL renders on one; None before the first render (no context yet)."""
        if self._renderer is None:
            return None
        from OpenGL import GL  # PyOpenGL, a MuJoCo dependency; binds to MUJOCO_GL's platform

        self._renderer._gl_context.make_current()
        name = GL.glGetString(GL.GL_RENDERER)
        return name.decode() if isinstance(name, bytes) else str(name)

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
