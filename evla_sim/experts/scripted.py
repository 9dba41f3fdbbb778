"""Scripted pick-and-place experts for the SO100 (privileged physics state, no camera).

One machine serves every task: :class:`PickAndPlaceExpert` runs a list of :class:`PlaceJob`
(pick cube ``cube``, put it into cup ``target`` or stack it on cube ``target``) in order. The
tasks configure it: Pick-Place (one cube into one cup), Sorting (each cube into its own cup),
Stacking (one cube onto another). See :func:`evla_sim.experts.for_env`.

The expert reads the object poses from `MjData` at every call and returns the next 6 absolute
joint targets in LeRobot SO100 units (degrees about mid-range, gripper 0-100), one call per
30 Hz control step.

Motion of one job: approach above the cube (joint-space, minimum-jerk), descend, close the
gripper, lift, carry above the target, lower, open, retreat up; after the last job return home.
Cartesian segments follow minimum-jerk straight lines of the `tcp` site with the fingers
pointing down and the jaws aligned with a cube face (the open moving finger kept clear of the
cups and the other cubes); each control step solves IK (warm-started) for the interpolated pose.
Speeds are capped (`ExpertParams`), so a wrist camera sees smooth, continuous motion.
If the cube is not held after the lift (or drops while carried), the expert opens, backs up
and tries again, up to `max_attempts` times per job; then it moves on to the next job.
When stacking, the carry and lowering targets compensate where the held cube sits in the
gripper, so its centre (not the tcp) ends above the bottom cube.

Targets compensate gravity: each arm target is the IK solution plus `qfrc_bias / kp`, so the
position servos settle on the IK pose instead of sagging (a privileged feed-forward, like a
well-tuned real servo's integral term).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from evla_sim.sim import ik, so100, stages


@dataclass(frozen=True)
class ExpertParams:
    """Tunable expert settings. Lengths in m, speeds in m/s or rad/s, times in s."""

    control_dt_s: float = 1.0 / 30.0
    approach_height_m: float = 0.045
    """tcp height above the grasp height for the pre-grasp pose."""
    carry_height_m: float = 0.075
    """tcp height above the table while carrying."""
    release_clearance_m: float = 0.006
    """Gap between the cube bottom and the cup rim at release."""
    fingertip_clearance_m: float = 0.003
    """Minimum gap between the finger tips and the table at the grasp."""
    fingertip_beyond_tcp_m: float = 0.013
    """How far the finger tips reach beyond the `tcp` site along the fingers."""
    fixed_pad_offset_m: float = 0.0115
    """Distance from the `tcp` site to the fixed pad face (site -y)."""
    pad_clearance_m: float = 0.004
    """Gap left between the cube and the fixed pad when descending."""
    gripper_open_rad: float = 0.3
    open_finger_reach_m: float = 0.055
    """How far the open moving finger reaches from the cube centre along the jaw opening."""
    finger_cup_clearance_m: float = 0.008
    """Keep the open moving finger this far outside the cup's outer radius."""
    grip_squeeze_rad: float = 0.04
    """Close the gripper this far past the angle where the pads meet the cube (about
    kp * 0.04 = 2 N m of squeeze); never past the closed end of the range."""
    pad_gap_at_zero_m: float = 0.0225
    """Distance between the pad faces at gripper = 0 (see the MJCF)."""
    pad_lever_m: float = 0.085
    """Distance from the moving jaw's hinge to its pad centre."""
    cart_speed_m_s: float = 0.15
    """Peak tcp speed of free-space Cartesian moves."""
    slow_speed_m_s: float = 0.07
    """Peak tcp speed near the cube and the cup."""
    joint_speed_rad_s: float = 1.5
    """Peak joint speed of joint-space moves."""
    gripper_time_s: float = 0.5
    settle_time_s: float = 0.3
    min_segment_s: float = 0.6
    max_attempts: int = 4
    """Grasp attempts per job."""
    stack_clearance_m: float = 0.003
    """Gap between the held cube's bottom and the bottom cube's top at a stacking release."""
    cube_clearance_m: float = 0.008
    """Keep the open moving finger this far outside the other cubes' half-diagonal."""

    def __post_init__(self):
        if self.control_dt_s <= 0:
            raise ValueError(f"control_dt_s={self.control_dt_s} must be positive")
        for name in ("cart_speed_m_s", "slow_speed_m_s", "joint_speed_rad_s", "gripper_time_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name}={getattr(self, name)} must be positive")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts={self.max_attempts} must be >= 1")


def _min_jerk(tau: float) -> float:
    tau = min(max(tau, 0.0), 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _yaw_of(xmat: np.ndarray) -> float:
    r = xmat.reshape(3, 3)
    return float(np.arctan2(r[1, 0], r[0, 0]))


@dataclass
class _Segment:
    """One timed motion: joint-space (q0 -> q1) or Cartesian (p0 -> p1 at fixed rotation)."""

    kind: str  # "joint", "cart" or "hold"
    duration_s: float
    grip0: float
    grip1: float
    q0: np.ndarray | None = None
    q1: np.ndarray | None = None
    p0: np.ndarray | None = None
    p1: np.ndarray | None = None
    rot: np.ndarray | None = None
    elapsed_s: float = 0.0

    @property
    def done(self) -> bool:
        return self.elapsed_s >= self.duration_s - 1e-9


@dataclass(frozen=True)
class PlaceJob:
    """One pick-and-place: pick the cube body ``cube``, then put it into the cup body ``target``
    (``kind="cup"``) or stack it on the cube body ``target`` (``kind="stack"``)."""

    cube: str
    target: str
    kind: str = "cup"

    def __post_init__(self):
        if self.kind not in ("cup", "stack"):
            raise ValueError(f"PlaceJob kind must be 'cup' or 'stack'; got {self.kind!r}")
        if self.cube == self.target:
            raise ValueError(f"PlaceJob cube and target must differ; got {self.cube!r} twice")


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
    """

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
        if not jobs:
            raise ValueError("PickAndPlaceExpert needs at least one PlaceJob; got none")
        self.model, self.data, self.params = model, data, params
        self.jobs = tuple(jobs)
        for j in self.jobs:
            model.body(j.cube), model.body(j.target)  # raise KeyError early on bad names
        self._cups = tuple(cups if cups is not None else dict.fromkeys(j.target for j in self.jobs if j.kind == "cup"))
        if cubes is None:
            cubes = dict.fromkeys([j.cube for j in self.jobs] + [j.target for j in self.jobs if j.kind == "stack"])
        self._cubes = tuple(cubes)
        if table_height_m is None:
            g = model.geom("table_top")
            table_height_m = float(data.geom("table_top").xpos[2] + g.size[2])
        self.table_height_m = table_height_m
        self._qadr = so100.joint_qpos_addresses(model)
        self._dadr = so100.joint_dof_addresses(model)
        self._act = so100.actuator_ids(model)
        self._kp = model.actuator_gainprm[self._act, 0].copy()
        self._limits = so100.joint_limits(model)
        self._home = so100.home_qpos(model)
        self._halves = {c: stages.cube_half_size_m(model, c) for c in self._cubes}
        self.reset()

    # ----------------------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the plan; the next call plans from the current state."""
        self.phase = "start"
        self.attempts = 0
        self.done = False
        self._seg: _Segment | None = None
        self._q_des = self.data.qpos[self._qadr].copy()
        self._rot = None
        self._start_job(0)

    def _start_job(self, i: int) -> None:
        self.job = i
        self.attempts = 0
        job = self.jobs[i]
        self.cube, self.target, self.kind = job.cube, job.target, job.kind
        self._half = self._halves[job.cube]

    @property
    def cup(self) -> str:
        """The current job's target body (a cup, or the bottom cube when stacking)."""
        return self.target

    def __call__(self, obs=None) -> np.ndarray:
        """Next action: float32 (6,) absolute joint targets in LeRobot SO100 units."""
        dt = self.params.control_dt_s
        if self._seg is None or self._seg.done:
            self._next_segment()
        seg = self._seg
        seg.elapsed_s = min(seg.elapsed_s + dt, seg.duration_s)
        s = _min_jerk(seg.elapsed_s / seg.duration_s) if seg.duration_s > 0 else 1.0
        q = self._q_des.copy()
        if seg.kind == "joint":
            q[:5] = seg.q0 + s * (seg.q1 - seg.q0)
        elif seg.kind == "cart":
            target = seg.p0 + s * (seg.p1 - seg.p0)
            q[:5] = self._ik(target, seg.rot, self._q_des[:5])
        q[5] = seg.grip0 + s * (seg.grip1 - seg.grip0)
        self._q_des = q
        return so100.radians_to_lerobot(self._servo_targets(q), self._limits).astype(np.float32)

    # ----------------------------------------------------------------------------------------
    def _servo_targets(self, q: np.ndarray) -> np.ndarray:
        """Position targets that make the servos settle at `q` despite gravity."""
        target = q.copy()
        target[:5] += self.data.qfrc_bias[self._dadr[:5]] / self._kp[:5]
        return np.clip(target, self._limits[:, 0], self._limits[:, 1])

    def _ik(self, pos: np.ndarray, rot: np.ndarray, q_init: np.ndarray) -> np.ndarray:
        res = ik.solve_ik(self.model, self.data, pos, rot, q_init=q_init, max_iters=60)
        return res.q

    def _tcp(self) -> np.ndarray:
        return self.data.site(so100.TCP_SITE).xpos.copy()

    def _cube_pos(self) -> np.ndarray:
        return self.data.body(self.cube).xpos.copy()

    def _target_pos(self) -> np.ndarray:
        return self.data.body(self.target).xpos.copy()

    def _keep_outs(self) -> list[tuple[np.ndarray, float]]:
        """(centre xy, radius) discs the open moving finger's tip must stay out of (m)."""
        p = self.params
        discs = [(self.data.body(c).xpos[:2].copy(), self._cup_outer_radius(c) + p.finger_cup_clearance_m)
                 for c in self._cups]
        discs += [(self.data.body(c).xpos[:2].copy(), self._halves[c] * np.sqrt(2) + p.cube_clearance_m)
                  for c in self._cubes if c != self.cube]
        return discs

    def _grasp_yaw(self, cube_pos: np.ndarray) -> float:
        """Jaw-opening direction (world yaw) aligned with a cube face.

        Of the four face-aligned choices, the one needing the least wrist roll whose open moving
        finger stays clear of the cups and the other cubes; wrist roll is then within 45 deg (or
        135 deg near an obstacle). With no clear choice, the one with the most clearance.
        """
        cube_yaw = _yaw_of(self.data.body(self.cube).xmat)
        pan = np.arctan2(cube_pos[1], cube_pos[0])
        candidates = [_wrap(cube_yaw + k * np.pi / 2) for k in range(4)]
        rolls = [abs(_wrap(pan + np.pi / 2 - psi)) for psi in candidates]
        order = np.argsort(rolls)
        discs = self._keep_outs()
        best, best_margin = None, -np.inf
        for i in order:
            psi = candidates[i]
            if rolls[i] > self._limits[4, 1] - 0.1:
                continue
            tip = cube_pos[:2] + self.params.open_finger_reach_m * np.array([np.cos(psi), np.sin(psi)])
            margin = min((np.hypot(*(tip - c)) - r for c, r in discs), default=np.inf)
            if margin >= 0:
                return float(psi)
            if margin > best_margin:
                best, best_margin = psi, margin
        return float(candidates[order[0]] if best is None else best)

    def _cup_outer_radius(self, cup: str) -> float:
        """Largest horizontal extent of the cup's geoms from its centre (m)."""
        body = self.model.body(cup)
        adr, num = body.geomadr[0], body.geomnum[0]
        r = 0.0
        for g in range(adr, adr + num):
            pos = self.model.geom_pos[g]
            r = max(r, float(np.hypot(pos[0], pos[1]) + np.max(self.model.geom_size[g][:2])))
        return r

    def _grasp_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """tcp position and rotation for the grasp of the cube where it is now."""
        p = self.params
        cube = self._cube_pos()
        yaw = self._grasp_yaw(cube)
        rot = ik.downward_rotation(yaw)
        jaw_y = rot[:, 1]
        delta = self._half - p.fixed_pad_offset_m + p.pad_clearance_m
        pos = cube - delta * jaw_y
        z_min = self.table_height_m + p.fingertip_beyond_tcp_m + p.fingertip_clearance_m
        pos[2] = max(cube[2], z_min)
        return pos, rot

    def _duration(self, dist: float, peak_speed: float) -> float:
        """Duration of a minimum-jerk move whose peak speed is `peak_speed` (peak = 1.875 x mean)."""
        return max(self.params.min_segment_s, 1.875 * dist / peak_speed)

    def _cart(self, p1: np.ndarray, speed: float, grip: float | None = None) -> _Segment:
        p0 = self._cart_start()
        g0 = self._q_des[5]
        return _Segment(
            "cart",
            self._duration(float(np.linalg.norm(p1 - p0)), speed),
            g0,
            g0 if grip is None else grip,
            p0=p0,
            p1=p1,
            rot=self._rot,
        )

    def _cart_start(self) -> np.ndarray:
        """Where the commanded tcp is now (forward kinematics of the last target)."""
        scratch = mujoco.MjData(self.model)
        scratch.qpos[:] = self.data.qpos
        scratch.qpos[self._qadr] = self._q_des
        mujoco.mj_kinematics(self.model, scratch)
        return scratch.site(so100.TCP_SITE).xpos.copy()

    def _hold(self, duration_s: float, grip: float | None = None) -> _Segment:
        g0 = self._q_des[5]
        return _Segment("hold", duration_s, g0, g0 if grip is None else grip)

    def _joint_to(self, q1: np.ndarray, grip: float) -> _Segment:
        q0 = self._q_des[:5].copy()
        dur = self._duration(float(np.max(np.abs(q1 - q0))), self.params.joint_speed_rad_s)
        return _Segment("joint", dur, self._q_des[5], grip, q0=q0, q1=q1)

    # ----------------------------------------------------------------------------------------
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
            seed = self._home[:5].copy()
            seed[0] = np.arctan2(pre[1], pre[0])
            q1 = ik.solve_ik(self.model, self.data, pre, rot, q_init=seed).q
            self._set("approach", self._joint_to(q1, p.gripper_open_rad))
        elif prev == "approach":
            pos, rot = self._grasp_pose()  # re-read: the cube may have been nudged
            self._rot = rot
            self._set("descend", self._cart(pos, p.slow_speed_m_s))
        elif prev == "descend":
            self._set("close", self._hold(p.gripper_time_s, self._grip_closed_rad()))
        elif prev == "close":
            self._set("settle", self._hold(p.settle_time_s))
        elif prev == "settle":
            up = self._cart_start()
            up[2] = h + p.carry_height_m
            self._set("lift", self._cart(up, p.slow_speed_m_s))
        elif prev == "lift":
            if not (held and stages.cube_lifted(self.data, self.cube, h, 0.02, self._half)):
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
            up = self._cart_start()
            up[2] = h + p.carry_height_m
            self._set("retreat", self._cart(up, p.cart_speed_m_s))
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
            self._go_home()

    def _grip_closed_rad(self) -> float:
        """Gripper target for the grasp: pad contact angle for this cube minus the squeeze."""
        p = self.params
        s = np.clip((2 * self._half - p.pad_gap_at_zero_m) / p.pad_lever_m, -1.0, 1.0)
        return float(max(np.arcsin(s) - p.grip_squeeze_rad, self._limits[5, 0]))

    def _set(self, phase: str, seg: _Segment) -> None:
        self.phase, self._seg = phase, seg

    def _retry(self) -> None:
        """Open, back up, and plan a new approach on the next segment."""
        up = self._cart_start()
        up[2] = max(up[2], self.table_height_m + self.params.carry_height_m)
        self._set("retry_up", self._cart(up, self.params.slow_speed_m_s, self.params.gripper_open_rad))

    def _go_home(self) -> None:
        self._set("home", self._joint_to(self._home[:5].copy(), self._home[5]))

    def _above_target(self, z: float) -> np.ndarray:
        """tcp target above the job's target at height `z` (m).

        Into a cup: the tcp above the cup's centre. Onto a cube: shifted by the held cube's
        horizontal offset from the tcp, so the held cube's centre is above the bottom cube's.
        """
        t = self._target_pos()
        xy = t[:2]
        if self.kind == "stack":
            xy = xy - (self._cube_pos()[:2] - self._tcp()[:2])
        return np.array([xy[0], xy[1], z])

    def _release_height(self) -> float:
        """tcp height at the release (m): the held cube's bottom just above the cup rim or the
        bottom cube's top."""
        p = self.params
        below = self._cube_offset_below_tcp()
        if self.kind == "stack":
            top = self._target_pos()[2] + self._halves[self.target]
            return top + p.stack_clearance_m + self._half + below
        z = self._cup_rim_height() + p.release_clearance_m + self._half + below
        return max(z, self.table_height_m + 0.05)

    def _cup_rim_height(self) -> float:
        site = self.model.site(f"{self.target}_inner")
        return float(self.data.site(f"{self.target}_inner").xpos[2] + site.size[1])

    def _cube_offset_below_tcp(self) -> float:
        """How far the held cube's centre hangs below the tcp (m), from the current state."""
        return float(max(0.0, self._tcp()[2] - self._cube_pos()[2]))
