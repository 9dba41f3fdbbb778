"""A Markovian scripted expert: its action is a function of the simulator's state alone.

:class:`MarkovianExpert` does the jobs of :class:`~evla_sim.experts.expert.PickAndPlaceExpert`
(approach above the cube, turn the wrist to a cube face, descend, close, lift, carry, lower,
open, retreat, home) with the same grasp geometry (:mod:`evla_sim.experts.grasp`), but it keeps
no plan, no timer and no step counter. At every call it reads the state (joint positions and
speeds, the tcp, the cubes and cups, the contacts) and decides:

1. the job: the first whose cube is not yet placed (in its cup, or resting on its bottom cube);
2. the phase, from observable conditions only: the cube held between both pads or not, the tcp
   within a tolerance of the phase's goal, the gripper open or closed, its jaw at rest;
3. the action: a servo target a bounded step from where the arm *is* towards the phase's goal
   (a "carrot"), so the arm moves at a capped speed and settles on the goal. The bound grows
   with the joints' present speed (``start_lead_rad + lead_per_speed_s * speed``, up to the
   phase's lead), so a move starts gently and the target changes smoothly where the phase
   changes. It reads the measured joints, never the last command (``MjData.ctrl``): the label
   of a state does not depend on what was sent before, which a policy cannot observe (under
   DART's noise or a DAgger learner's command, a label anchored to it would carry that noise or
   that error).

So the expert is also an oracle (DAgger, Ross et al., AISTATS 2011): called in any state,
including one a learned policy drove the arm into, it returns the action it would take there,
``expert()`` or :meth:`MarkovianExpert.action`, and following it from that state completes the
task. Its rule for each phase is written in :meth:`MarkovianExpert.decide`.

The carrot: a position servo (MuJoCo ``<position>`` actuator, kp 50 N m/rad, critically damped)
whose target leads the joint by ``d`` moves it at a speed roughly proportional to ``d``; capping
``d`` caps the speed, and as the goal comes within the cap the target is the goal itself.
Targets compensate gravity as the timed expert's do (:class:`~evla_sim.experts.servos.ArmServos`). Units: m, rad, s;
actions in LeRobot SO100 units (degrees about mid-range, gripper 0-100).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import mujoco
import numpy as np

from evla_sim.experts import grasp
from evla_sim.experts.jobs import JobScene, PlaceJob
from evla_sim.experts.motion import wrap_angle
from evla_sim.experts.params import ExpertParams
from evla_sim.experts.servos import ArmServos
from evla_sim.sim import ik, so100, stages
from evla_sim.values import finite_number


@dataclass(frozen=True)
class TrackingParams:
    """How the Markovian expert moves and when it counts a goal reached (m, rad, rad/s)."""

    joint_lead_rad: float = 0.08
    """Largest lead of a servo target over its joint in joint-space moves (rad)."""
    fast_lead_m: float = 0.012
    """Largest lead of the tcp target over the tcp in free-space moves (m)."""
    slow_lead_m: float = 0.005
    """Largest lead near the cube and the target: descend, lift, lower (m)."""
    grip_lead_rad: float = 0.2
    """Largest lead of the gripper target over the gripper joint (rad)."""
    at_goal_xy_m: float = 0.004
    """The tcp counts as at a goal within this distance horizontally (m)."""
    at_goal_z_m: float = 0.005
    """... and this distance vertically (m)."""
    above_xy_m: float = 0.012
    """The tcp counts as above the cube or the target within this distance horizontally (m)."""
    roll_tol_rad: float = 0.06
    """The wrist counts as turned to the grasp within this angle (rad)."""
    open_tol_rad: float = 0.05
    """The gripper counts as open within this angle of the open jaw (rad)."""
    still_rad_s: float = 0.08
    """A closing gripper whose joint moves slower than this has closed (rad/s)."""
    closed_tol_rad: float = 0.03
    """A gripper within this angle of its closed target, with no cube between its pads, missed (rad)."""
    home_tol_rad: float = 0.03
    """The arm counts as home within this angle at every joint (rad)."""
    start_lead_rad: float = 0.03
    """The lead of a joint (or the gripper) at rest (rad): a move starts this gently."""
    lead_per_speed_s: float = 0.15
    """The lead grows by this much per rad/s of the joints' present speed (s): about the lead a
    position servo of kp 50 N m/rad, critically damped, needs to hold that speed, and a margin
    to speed up."""
    travel_clearance_m: float = 0.02
    """Below the pre-grasp height by more than this, away from the cube, the tcp rises
    straight up before it travels (m)."""
    settle_rad_s: float | None = None
    """If set, the jaw closes at the grasp and opens at the release only once every arm joint
    moves slower than this (rad/s): the arm comes to rest first, as a teleoperator pauses
    there (``settle``). None: it closes and opens the moment the tcp is within tolerance."""

    def __post_init__(self):
        for f in fields(self):
            if f.name != "settle_rad_s" or self.settle_rad_s is not None:
                finite_number(f.name, getattr(self, f.name), positive=True)


class MarkovianExpert:
    """Pick-and-place of a sequence of jobs whose every action is a function of the state
    (see the module docstring).

    Args:
        model, data: the scene; ``data`` is read, never written.
        jobs: the :class:`PlaceJob`\\ s, done in order (a placed job is never undone).
        params: the grasp geometry and heights (:class:`ExpertParams`; its timings are unused).
        tracking: :class:`TrackingParams`.
        table_height_m: the table top (m); default: the top of the ``table_top`` geom.
        cups, cubes: bodies the open finger keeps clear of (default: the jobs' cups and cubes).

    ``expert(obs=None)`` -> float32 (6,) absolute joint targets (LeRobot SO100 units).
    ``phase`` names the rule the last call applied, ``job`` the index of its job (the number of
    jobs once all are placed), ``done`` is True once every job is placed and the arm is home.
    It is an :class:`evla_sim.rollout.Policy` (no event frame, one action per call).
    """

    event_frame = None
    queued_actions = 0

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        jobs: list[PlaceJob] | tuple[PlaceJob, ...],
        params: ExpertParams = ExpertParams(),
        tracking: TrackingParams = TrackingParams(),
        table_height_m: float | None = None,
        cups: tuple[str, ...] | None = None,
        cubes: tuple[str, ...] | None = None,
    ):
        self.model, self.data, self.params, self.tracking = model, data, params, tracking
        self._scene = JobScene.of(model, data, jobs, "MarkovianExpert", table_height_m, cups, cubes)
        self.jobs, self.table_height_m = self._scene.jobs, self._scene.table_height_m
        self._arm = ArmServos.of(model)
        self._cup_radius = {c: grasp.cup_outer_radius(model, c) for c in self._scene.cups}
        self.reset()

    def reset(self) -> None:
        """Nothing to forget (the expert keeps no plan); clears ``phase`` and ``done``."""
        self.phase, self.job, self.done = "start", 0, False

    def __call__(self, obs=None) -> np.ndarray:
        """The action in the current state: float32 (6,) LeRobot SO100 units."""
        return self.action()

    def action(self) -> np.ndarray:
        """The oracle: the action the expert takes in the state ``data`` holds now."""
        phase, q = self.decide()
        self.phase = phase
        return self._arm.action(self.data, q)

    # --- the state ---------------------------------------------------------------------------
    def _q(self) -> np.ndarray:
        return self.data.qpos[self._arm.qadr].copy()

    def _tcp(self) -> np.ndarray:
        return self.data.site(so100.TCP_SITE).xpos.copy()

    def _placed(self, job: PlaceJob) -> bool:
        if job.kind == "stack":
            return stages.cube_on_cube(self.model, self.data, job.cube, job.target)
        return stages.cube_in_cup(self.model, self.data, job.cube, job.target)

    def _over_target(self, job: PlaceJob, xy: np.ndarray) -> bool:
        """Whether ``xy`` (m) lies over the job's cup or its bottom cube."""
        centre = self.data.body(job.target).xpos[:2]
        radius = self._cup_radius[job.target] if job.kind == "cup" else self._scene.halves[job.target] * np.sqrt(2)
        return bool(np.hypot(*(xy - centre)) <= radius)

    # --- the rules -----------------------------------------------------------------------------
    def decide(self) -> tuple[str, np.ndarray]:
        """The phase and the joint goal (six angles, rad, before gravity compensation) of the
        current state. The rules, in order of precedence:

        - every job placed: rise clear of the cups, then go home (``done`` once there);
        - the job's cube between both pads: while the jaw still closes, keep closing (``close``);
          below the carry height and not yet over the target, rise (``lift``); not over the
          target, carry at the carry height (``carry``); over it, lower to the release height
          (``lower``) and there, once the arm is at rest (``settle``, only with
          ``TrackingParams.settle_rad_s``), open (``release``);
        - the cube released over its target but not yet placed (still moving, or touched), or
          the tcp low over a cup or the job's target: open the jaw and rise to the carry height,
          then wait there (``retreat``);
        - the jaw not open and no cube between the pads: at the grasp, keep closing until the jaw
          has closed; a jaw that closed and missed, one opening, or one closed away from the
          grasp, opens and rises (``retry``);
        - at the grasp with the jaw open: close (``close``), once the arm is at rest (``settle``
          before that, only with ``TrackingParams.settle_rad_s``);
        - exactly above the grasp with the wrist turned, or already below the pre-grasp height
          and near it: descend (``descend``);
        - near the pre-grasp pose: go to it and turn the wrist (``align``); well below it, rise
          (``rise``); elsewhere, go there in joint space with the wrist at home (``approach``).
        """
        p, t = self.params, self.tracking
        tcp = self._tcp()
        pending = [i for i, j in enumerate(self.jobs) if not self._placed(j)]
        self.done = False
        if not pending:
            self.job = len(self.jobs)
            if tcp[2] < self._carry_z() - t.at_goal_z_m and self._over_a_cup(tcp[:2]):
                return "retreat", self._cartesian(self._above(tcp, self._carry_z()), t.slow_lead_m, p.gripper_open_rad)
            self.done = bool(np.all(np.abs(self._q() - self._arm.home) <= t.home_tol_rad))
            return "home", self._joint_step(self._arm.home[:5], self._arm.home[5])
        self.job = pending[0]
        job = self.jobs[self.job]
        closed = grasp.grip_closed_rad(self._scene.halves[job.cube], p, self._arm.limits[5, 0])
        if stages.cube_between_fingers(self.model, self.data, job.cube):
            return self._held_rules(job, tcp, closed)
        return self._grasp_rules(job, tcp, closed)

    def _carry_z(self) -> float:
        return self.table_height_m + self.params.carry_height_m

    def _grip_velocity(self) -> float:
        """The gripper joint's speed (rad/s; < 0 closing)."""
        return float(self.data.qvel[self._arm.dadr[5]])

    def _held_rules(self, job: PlaceJob, tcp: np.ndarray, closed: float) -> tuple[str, np.ndarray]:
        """The rules while the job's cube is between both pads (see :meth:`decide`)."""
        p, t = self.params, self.tracking
        if self._grip_velocity() < -t.still_rad_s:
            return "close", self._hold(closed)  # the jaw is still closing on the cube
        release_z = self._release_height(job)
        above = self._above_target(job, release_z)
        off_xy = float(np.hypot(*(tcp[:2] - above[:2])))
        if off_xy > t.above_xy_m:
            if tcp[2] < self._carry_z() - t.at_goal_z_m:
                return "lift", self._cartesian(self._above(tcp, self._carry_z()), t.slow_lead_m, closed)
            return "carry", self._cartesian(self._above_target(job, self._carry_z()), t.fast_lead_m, closed)
        if off_xy > t.at_goal_xy_m or abs(tcp[2] - release_z) > t.at_goal_z_m:
            return "lower", self._cartesian(above, t.slow_lead_m, closed)
        if not self._settled():
            return "settle", self._cartesian(above, t.slow_lead_m, closed)
        return "release", self._hold(p.gripper_open_rad)

    def _grasp_rules(self, job: PlaceJob, tcp: np.ndarray, closed: float) -> tuple[str, np.ndarray]:
        """The rules while the job's cube is not held (see :meth:`decide`)."""
        p, t = self.params, self.tracking
        carry_z = self._carry_z()
        low = tcp[2] < carry_z - t.at_goal_z_m
        released = self._over_target(job, self.data.body(job.cube).xpos[:2])
        if released or (low and (self._over_a_cup(tcp[:2]) or self._over_target(job, tcp[:2]))):
            up = self._above(tcp, max(tcp[2], carry_z))
            return "retreat", self._cartesian(up, t.slow_lead_m, p.gripper_open_rad)
        pos, rot, yaw = self._scene.grasp_pose(self.model, self.data, job, self.params, self._arm.limits[4, 1] - 0.1)
        pre = pos + np.array([0.0, 0.0, p.approach_height_m])
        off_xy = float(np.hypot(*(tcp[:2] - pos[:2])))
        in_jaws = off_xy <= 2 * t.at_goal_xy_m and abs(tcp[2] - pos[2]) <= 2 * t.at_goal_z_m
        grip, grip_vel = float(self.data.qpos[self._arm.qadr[5]]), self._grip_velocity()
        if grip < p.gripper_open_rad - t.open_tol_rad:
            if (
                in_jaws
                and grip_vel <= t.still_rad_s
                and (grip > closed + t.closed_tol_rad or grip_vel < -t.still_rad_s)
            ):
                return "close", self._hold(closed)
            return "retry", self._cartesian(self._above(tcp, max(tcp[2], pre[2])), t.slow_lead_m, p.gripper_open_rad)
        if in_jaws:
            if not self._settled():
                return "settle", self._cartesian(pos, t.slow_lead_m, p.gripper_open_rad, rot)
            return "close", self._hold(closed)
        below_pre = tcp[2] < pre[2] - t.at_goal_z_m
        started = off_xy <= t.at_goal_xy_m or (below_pre and off_xy <= t.above_xy_m)
        if started and self._wrist_turned(rot) and tcp[2] <= pre[2] + t.at_goal_z_m:
            return "descend", self._cartesian(pos, t.slow_lead_m, p.gripper_open_rad, rot)
        if off_xy <= t.above_xy_m and abs(tcp[2] - pre[2]) <= 2 * t.at_goal_z_m:
            return "align", self._cartesian(pre, t.slow_lead_m, p.gripper_open_rad, rot)
        if tcp[2] < pre[2] - t.travel_clearance_m:
            return "rise", self._cartesian(self._above(tcp, pre[2]), t.slow_lead_m, p.gripper_open_rad)
        return "approach", self._approach(pre, yaw)

    def _settled(self) -> bool:
        """Whether the arm is at rest (``TrackingParams.settle_rad_s``; always, if None)."""
        limit = self.tracking.settle_rad_s
        return limit is None or float(np.max(np.abs(self.data.qvel[self._arm.dadr[:5]]))) <= limit

    def _over_a_cup(self, xy: np.ndarray) -> bool:
        """Whether ``xy`` (m) lies over any cup of the scene (within its outer radius)."""
        return any(np.hypot(*(xy - self.data.body(c).xpos[:2])) <= r for c, r in self._cup_radius.items())

    def _wrist_turned(self, rot: np.ndarray) -> bool:
        """Whether the jaws open along the grasp's direction (the tcp's y axis within the
        tolerance of the goal's, horizontally)."""
        now = self.data.site(so100.TCP_SITE).xmat.reshape(3, 3)[:, 1]
        goal = rot[:, 1]
        angle = wrap_angle(float(np.arctan2(now[1], now[0]) - np.arctan2(goal[1], goal[0])))
        return abs(angle) <= self.tracking.roll_tol_rad

    def _above(self, tcp: np.ndarray, z: float) -> np.ndarray:
        return np.array([tcp[0], tcp[1], z])

    def _above_target(self, job: PlaceJob, z: float) -> np.ndarray:
        return self._scene.above_target(self.data, job, z, self._tcp())

    def _release_height(self, job: PlaceJob) -> float:
        return self._scene.release_height(self.model, self.data, job, self._tcp()[2], self.params)

    # --- the moves -----------------------------------------------------------------------------
    def _current_rotation(self) -> np.ndarray:
        """The tcp's rotation now, with the fingers straightened down (keeps the jaw's yaw)."""
        y = self.data.site(so100.TCP_SITE).xmat.reshape(3, 3)[:, 1]
        return ik.downward_rotation(float(np.arctan2(y[1], y[0])))

    def _cartesian(
        self, goal_m: np.ndarray, lead_m: float, grip_goal: float, rot: np.ndarray | None = None
    ) -> np.ndarray:
        """Joint goal that moves the tcp at most ``lead_m`` (m) from where it is towards
        ``goal_m``, fingers down at rotation ``rot`` (default: the jaw's yaw now)."""
        tcp = self._tcp()
        step = np.asarray(goal_m, float) - tcp
        dist = float(np.linalg.norm(step))
        target = tcp + (step * (lead_m / dist) if dist > lead_m else step)
        q_now = self._q()
        rot = self._current_rotation() if rot is None else rot
        arm = ik.solve_ik(self.model, self.data, target, rot, q_init=q_now[:5], max_iters=60).q
        return self._bounded(q_now, arm, grip_goal)

    def _approach(self, pre_m: np.ndarray, yaw: float) -> np.ndarray:
        """Joint-space move towards the pre-grasp pose ``pre_m`` with the wrist roll at home."""
        seed = self._arm.home[:5].copy()
        seed[0] = np.arctan2(pre_m[1], pre_m[0])
        goal = ik.solve_ik(self.model, self.data, pre_m, ik.downward_rotation(yaw), q_init=seed).q
        goal[4] = self._arm.home[4]
        return self._joint_step(goal, self.params.gripper_open_rad)

    def _joint_step(self, arm_goal: np.ndarray, grip_goal: float) -> np.ndarray:
        return self._bounded(self._q(), np.asarray(arm_goal, float), grip_goal)

    def _bounded(self, q_now: np.ndarray, arm_goal: np.ndarray, grip_goal: float) -> np.ndarray:
        """Six joint goals: the arm at most its lead from ``q_now`` (the step scaled as a whole,
        so the path's direction is kept), the gripper at most its own; each lead grows with the
        present speed from ``start_lead_rad`` up to ``joint_lead_rad`` / ``grip_lead_rad``."""
        t = self.tracking
        speed = np.abs(self.data.qvel[self._arm.dadr])
        arm_lead = min(t.joint_lead_rad, t.start_lead_rad + t.lead_per_speed_s * float(np.max(speed[:5])))
        grip_lead = min(t.grip_lead_rad, t.start_lead_rad + t.lead_per_speed_s * float(speed[5]))
        step = arm_goal - q_now[:5]
        largest = float(np.max(np.abs(step)))
        if largest > arm_lead:
            step *= arm_lead / largest
        out = q_now.copy()
        out[:5] += step
        out[5] = q_now[5] + float(np.clip(grip_goal - q_now[5], -grip_lead, grip_lead))
        return out

    def _hold(self, grip_goal: float) -> np.ndarray:
        """Keep the tcp where it is and move the jaw towards ``grip_goal`` (rad)."""
        return self._cartesian(self._tcp(), self.tracking.slow_lead_m, grip_goal, None)
