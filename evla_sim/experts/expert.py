"""The scripted pick-and-place expert for the SO100 (privileged physics state, no camera).

:class:`PickAndPlaceExpert` runs a list of :class:`~evla_sim.experts.jobs.PlaceJob` (pick cube
``cube``, put it into cup ``target`` or stack it on cube ``target``) in order; every task uses
it, with the jobs read from the task spec (:func:`evla_sim.experts.for_env`). It reads the
object poses from `MjData` at every call and returns the next 6 absolute joint targets in
LeRobot SO100 units (degrees about mid-range, gripper 0-100), one call per control step
(`ExpertParams.control_dt_s`, s).

One job: approach above the cube (joint space) with the wrist roll at home, align the jaws with a
cube face by turning the wrist roll alone (the turn happens where the cube is large in the wrist
camera's view, so a policy can read the cube's yaw before it acts on it), descend, close the
gripper, lift, carry above the target, lower, open, retreat up; after the last job return home. Every move is
minimum-jerk (:mod:`evla_sim.experts.motion`) with capped speeds, so a wrist camera sees
smooth motion; Cartesian moves are straight lines of the `tcp` site with the fingers down and
the jaws aligned with a cube face, the open finger clear of the cups and the other cubes
(:mod:`evla_sim.experts.grasp`), solved by warm-started IK at every control step. If the cube
is not held `PlaceJob.min_lift_m` (m) above its rest after the lift, or drops while carried,
the expert opens, backs up and retries, up to `max_attempts` times per job. When stacking, the
carry and lowering targets compensate where the held cube sits in the gripper.

Targets compensate gravity (:class:`~evla_sim.experts.servos.ArmServos`): each arm target is the
IK solution plus `qfrc_bias / kp`, so the position servos settle on the IK pose instead of sagging.
"""

from __future__ import annotations

import mujoco
import numpy as np

from evla_sim.experts import grasp
from evla_sim.experts.jobs import JobScene, PlaceJob
from evla_sim.experts.motion import Segment, min_jerk_duration
from evla_sim.experts.params import ExpertParams
from evla_sim.experts.servos import ArmServos
from evla_sim.sim import ik, so100, stages


class PickAndPlaceExpert:
    """Scripted pick-and-place of a sequence of jobs (see the module docstring).

    Args:
        model, data: the scene (see `evla_sim.sim.scene`); `data` is read, never written.
        jobs: the `PlaceJob`s, done in order.
        params: `ExpertParams`.
        table_height_m: table top height (m); default: top of the `table_top` geom.
        cups: cup bodies the open finger must keep clear of (default: every cup target).
        cubes: cube bodies the open finger must keep clear of when grasping another cube
            (default: every cube named in the jobs).

    Call `reset()` at each episode start (after the env reset), then call the expert once per
    control step: `action = expert()` -> float32 (6,) LeRobot SO100 units.
    `phase` names the current step of the script, `job` the index of the current job, `cube`
    and `target` its bodies; `done` is True once it has retreated home.

    It is an :class:`evla_sim.rollout.Policy`: it reads no event frame (``event_frame`` is
    None) and plans one action per call (``queued_actions`` is 0).
    """

    event_frame = None
    queued_actions = 0

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        jobs: list[PlaceJob] | tuple[PlaceJob, ...],
        params: ExpertParams = ExpertParams(),
        table_height_m: float | None = None,
        cups: tuple[str, ...] | None = None,
        cubes: tuple[str, ...] | None = None,
    ):
        self.model, self.data, self.params = model, data, params
        self._scene = JobScene.of(model, data, jobs, "PickAndPlaceExpert", table_height_m, cups, cubes)
        self.jobs, self.table_height_m = self._scene.jobs, self._scene.table_height_m
        self._arm = ArmServos.of(model)
        self.reset()

    def reset(self) -> None:
        """Forget the plan; the next call plans from the current state."""
        self.phase = "start"
        self.done = False
        self._seg: Segment | None = None
        self._q_des = self.data.qpos[self._arm.qadr].copy()
        self._rot = None
        self._q_align: np.ndarray | None = None  # the pre-grasp pose, wrist rolled
        self._start_job(0)

    def _start_job(self, i: int) -> None:
        self.job = i
        self.attempts = 0
        job = self.jobs[i]
        self.cube, self.target, self.kind = job.cube, job.target, job.kind
        self._half = self._scene.halves[job.cube]

    def __call__(self, obs=None) -> np.ndarray:
        """Next action: float32 (6,) absolute joint targets in LeRobot SO100 units."""
        if self._seg is None or self._seg.done:
            self._next_segment()
        seg = self._seg
        s = seg.advance(self.params.control_dt_s)
        q = self._q_des.copy()
        if seg.kind == "joint":
            q[:5] = seg.q0 + s * (seg.q1 - seg.q0)
        elif seg.kind == "cart":
            target = seg.p0 + s * (seg.p1 - seg.p0)
            q[:5] = ik.solve_ik(self.model, self.data, target, seg.rot, q_init=self._q_des[:5], max_iters=60).q
        q[5] = seg.grip0 + s * (seg.grip1 - seg.grip0)
        self._q_des = q
        return self._arm.action(self.data, q)

    def _tcp(self) -> np.ndarray:
        return self.data.site(so100.TCP_SITE).xpos.copy()

    def _cube_pos(self) -> np.ndarray:
        return self.data.body(self.cube).xpos.copy()

    def _grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """tcp position (m) and rotation for the grasp of the cube where it is now."""
        pos, rot, _ = self._scene.grasp_pose(
            self.model, self.data, self.jobs[self.job], self.params, self._arm.limits[4, 1] - 0.1
        )
        return pos, rot

    def _above_target(self, z: float) -> np.ndarray:
        """tcp target above the job's target at height `z` (m) (see `JobScene.above_target`)."""
        return self._scene.above_target(self.data, self.jobs[self.job], z, self._tcp())

    def _release_height(self) -> float:
        """tcp height at the release (m) (see `JobScene.release_height`)."""
        return self._scene.release_height(self.model, self.data, self.jobs[self.job], self._tcp()[2], self.params)

    def _cart(self, p1: np.ndarray, speed: float, grip: float | None = None) -> Segment:
        p0 = self._cart_start()
        g0 = self._q_des[5]
        dur = min_jerk_duration(float(np.linalg.norm(p1 - p0)), speed, self.params.min_segment_s)
        return Segment("cart", dur, g0, g0 if grip is None else grip, p0=p0, p1=p1, rot=self._rot)

    def _cart_start(self) -> np.ndarray:
        """Where the commanded tcp is now (m; forward kinematics of the last target)."""
        scratch = mujoco.MjData(self.model)
        scratch.qpos[:] = self.data.qpos
        scratch.qpos[self._arm.qadr] = self._q_des
        mujoco.mj_kinematics(self.model, scratch)
        return scratch.site(so100.TCP_SITE).xpos.copy()

    def _hold(self, duration_s: float, grip: float | None = None) -> Segment:
        g0 = self._q_des[5]
        return Segment("hold", duration_s, g0, g0 if grip is None else grip)

    def _joint_to(self, q1: np.ndarray, grip: float) -> Segment:
        q0 = self._q_des[:5].copy()
        dur = min_jerk_duration(
            float(np.max(np.abs(q1 - q0))), self.params.joint_speed_rad_s, self.params.min_segment_s
        )
        return Segment("joint", dur, self._q_des[5], grip, q0=q0, q1=q1)

    def _up(self) -> np.ndarray:
        """The commanded tcp raised to the carry height (m)."""
        up = self._cart_start()
        up[2] = self.table_height_m + self.params.carry_height_m
        return up

    def _next_segment(self) -> None:
        """Advance the script: pick the next phase from the state and plan its segment."""
        p = self.params
        h = self.table_height_m
        held = stages.cube_between_fingers(self.model, self.data, self.cube)
        prev = self.phase

        if prev in ("start", "retry_up"):
            if self.attempts >= p.max_attempts:
                self._next_job_or_home()
                return
            self.attempts += 1
            pos, rot = self._grasp_pose()
            self._rot = rot
            pre = pos + np.array([0.0, 0.0, p.approach_height_m])
            seed = self._arm.home[:5].copy()
            seed[0] = np.arctan2(pre[1], pre[0])
            q1 = ik.solve_ik(self.model, self.data, pre, rot, q_init=seed).q
            self._q_align = q1
            q_approach = q1.copy()
            q_approach[4] = self._arm.home[4]  # wrist roll turns above the cube, in "align"
            self._set("approach", self._joint_to(q_approach, p.gripper_open_rad))
        elif prev == "approach":
            self._set("align", self._joint_to(self._q_align, p.gripper_open_rad))
        elif prev == "align":
            pos, rot = self._grasp_pose()  # re-read: the cube may have been nudged
            self._rot = rot
            self._set("descend", self._cart(pos, p.slow_speed_m_s))
        elif prev == "descend":
            closed = grasp.grip_closed_rad(self._half, p, self._arm.limits[5, 0])
            self._set("close", self._hold(p.gripper_time_s, closed))
        elif prev == "close":
            self._set("settle", self._hold(p.settle_time_s))
        elif prev == "settle":
            self._set("lift", self._cart(self._up(), p.slow_speed_m_s))
        elif prev == "lift":
            lift_m = self.jobs[self.job].min_lift_m
            if not (held and stages.cube_lifted(self.data, self.cube, h, lift_m, self._half)):
                self._retry()
                return
            self._set("carry", self._cart(self._above_target(h + p.carry_height_m), p.cart_speed_m_s))
        elif prev == "carry":
            if not held:
                self._retry()
                return
            self._set("lower", self._cart(self._above_target(self._release_height()), p.slow_speed_m_s))
        elif prev == "lower":
            self._set("release", self._hold(p.gripper_time_s, p.gripper_open_rad))
        elif prev == "release":
            self._set("drop_settle", self._hold(p.settle_time_s))
        elif prev == "drop_settle":
            self._set("retreat", self._cart(self._up(), p.cart_speed_m_s))
        elif prev == "retreat":
            self._next_job_or_home()
        elif prev == "home":
            self.done = True
            self._set("home", self._hold(1.0))
        else:  # pragma: no cover - every phase is handled above
            raise RuntimeError(f"unknown expert phase {prev!r}")

    def _next_job_or_home(self) -> None:
        if self.job + 1 < len(self.jobs):
            self._start_job(self.job + 1)
            self.phase = "start"
            self._next_segment()
        else:
            self._set("home", self._joint_to(self._arm.home[:5].copy(), self._arm.home[5]))

    def _set(self, phase: str, seg: Segment) -> None:
        self.phase, self._seg = phase, seg

    def _retry(self) -> None:
        """Open, back up, and plan a new approach on the next segment."""
        up = self._cart_start()
        up[2] = max(up[2], self.table_height_m + self.params.carry_height_m)
        self._set("retry_up", self._cart(up, self.params.slow_speed_m_s, self.params.gripper_open_rad))
