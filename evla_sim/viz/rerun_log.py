"""Log EVLA/* rollouts to Rerun (rerun-sdk 0.41), step by step.

    import gymnasium as gym, evla_sim
    from evla_sim.experts import for_env
    from evla_sim.viz import RolloutLogger

    env = gym.make("EVLA/PickPlace-v0", lux=20)
    expert = for_env(env)
    with RolloutLogger.to_file("episode.rrd", env, spec={"env_id": "EVLA/PickPlace-v0"}) as log:
        obs, info = env.reset(seed=0, options={"config": 3})
        expert.reset()
        log.log_reset(obs, info)
        done = False
        while not done:
            action = expert(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            log.log_step(action, obs, reward, info)
            done = terminated or truncated

or, for one whole episode, :func:`log_episode_to_rrd`.

What one recording holds (entity paths; ``step`` and ``sim_time`` timelines):

- ``wrist/aps``: the APS frame the policy saw (JPEG, ``jpeg_quality``);
- ``wrist/event_frame``: the paper's count frame (Eq. 3, polarity-agnostic count, min-max
  normalised; greyscale, before any Bayer demosaic) of the recent-count window
  (``event_window_n`` = 2000 events ending at the step's time), uint8 (exact, uncompressed in
  the archetype; the .rrd's chunk compression keeps it small);
- ``wrist/events``: the step's raw events as 2D points at pixel centres, class id 1 = ON
  (p = +1, cyan), 0 = OFF (p = -1, red), from an annotation context;
- ``robot/state`` and ``robot/action``: the six joints in LeRobot SO100 units, one series each;
  the action is logged at the step of the observation it was computed from (LeRobot's
  convention: frame t holds obs_t and the action taken from it);
- ``task/score`` (partial credit), ``task/reward``, ``task/success`` (0/1), ``task/stages/<name>``
  (0/1, from ``info["stages"]``, whatever stages the task has), ``task/log`` (a line when a
  stage is reached), ``task/instruction`` (static text);
- ``sensor/n_events``, ``sensor/renders``, ``sensor/aps_mean``;
- ``scene/{robot,objects,fixed}/{boxes,capsules,cylinders,ellipsoids}``: every visible MuJoCo
  geom as a primitive (see :mod:`evla_sim.viz.scene`), sizes and colours static, poses per step
  (``fixed`` ones once); ``scene/wrist_camera``: the camera's pose and frustum;
- recording properties ``episode`` (env id, kwargs, seed, options as JSON) and a recording name.

Per-step values are buffered and sent every ``LoggerConfig.columns_every`` steps (and by
``close()``), which keeps the logging cost near 10 % of a full-resolution step
(``benchmarks/rerun_overhead.py``). Rerun is imported when a logger is made, never when
:mod:`evla_sim` is imported.
"""

from __future__ import annotations

import json
import math
import uuid
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from evla_sim.events import EventBuffer, RecentCount, min_max_normalise, to_uint8
from evla_sim.sim import so100
from evla_sim.viz.scene import ShapeBatch, batch_poses, scene_batches

APP_ID = "evla-sim"
FILE_FLUSH_NUM_BYTES = 32 << 20
"""Batcher threshold for .rrd files. Rerun's default (2 MiB) makes its batcher flush every few
control steps at full resolution, and each flush stalls the logging thread for ~5 ms; with
32 MiB only the 0.2 s tick flushes, which halved the per-step logging time
(``benchmarks/rerun_overhead.py``)."""
ON_COLOR = (0, 200, 255)
OFF_COLOR = (255, 60, 60)


def import_rerun():
    """``rerun``, or an ImportError saying how to install it."""
    try:
        import rerun
    except ImportError as err:  # pragma: no cover - rerun is installed in the dev venv
        raise ImportError("evla_sim.viz needs rerun-sdk: pip install 'evla-sim[viz]'") from err
    return rerun


@dataclass(frozen=True)
class LoggerConfig:
    """What a :class:`RolloutLogger` logs.

    ``event_window_n``: events in the recent-count window of ``wrist/event_frame`` (paper: 2000).
    ``jpeg_quality``: 1-100 for ``wrist/aps``. ``max_event_points``: cap on ``wrist/events``
    points per step (None = all; a capped step logs an evenly strided subset, so its point count
    no longer equals the step's event count). ``scene``, ``event_frame``, ``event_points``:
    switch those parts off (e.g. to make long benchmark recordings small). ``threaded``: encode
    and log on a writer thread (see :class:`RolloutLogger`), with at most ``max_pending`` steps
    queued; False does everything inside the calls. ``columns_every``: every per-step value
    (images, events, time series, poses) is buffered and sent as columns (``send_columns``)
    every this many steps, much cheaper than one ``log`` per value (a live viewer sees them that
    much later; ``evla-view`` streaming live uses 3).
    """

    event_window_n: int = 2000
    jpeg_quality: int = 90
    max_event_points: int | None = None
    scene: bool = True
    event_frame: bool = True
    event_points: bool = True
    threaded: bool = False
    max_pending: int = 4
    columns_every: int = 30

    def __post_init__(self):
        if isinstance(self.event_window_n, bool) or not isinstance(self.event_window_n, int) or self.event_window_n <= 0:
            raise ValueError(f"event_window_n must be a positive integer; got {self.event_window_n!r}")
        if isinstance(self.jpeg_quality, bool) or not isinstance(self.jpeg_quality, int) or not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality must be an integer in 1..100; got {self.jpeg_quality!r}")
        m = self.max_event_points
        if m is not None and (isinstance(m, bool) or not isinstance(m, int) or m <= 0):
            raise ValueError(f"max_event_points must be None or a positive integer; got {m!r}")
        for name in ("max_pending", "columns_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer; got {v!r}")


def blueprint(width: int, height: int, eye: tuple | None = None, window_n: int = 2000):
    """The default layout: 3D scene and stage log | APS, event frame, raw events | plots.

    ``eye``: optional (position, look_target) of the 3D view's camera, world metres.
    """
    rr = import_rerun()
    rrb = rr.blueprint
    eye_controls = None if eye is None else rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=[0, 0, 1])
    bounds = rrb.VisualBounds2D(x_range=[0, width], y_range=[0, height])

    def image_view(name, entity):
        return rrb.Spatial2DView(name=name, origin="/wrist", contents=[entity], visual_bounds=bounds)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="scene", origin="/scene", eye_controls=eye_controls),
                rrb.TextLogView(name="stages reached", origin="/task/log"),
                rrb.TextDocumentView(name="instruction", origin="/task/instruction"),
                row_shares=[6, 2, 1],
            ),
            rrb.Vertical(
                image_view("APS frame", "/wrist/aps"),
                image_view(f"event frame (recent {window_n}, count)", "/wrist/event_frame"),
                rrb.Spatial2DView(name="raw events of the step", origin="/wrist", contents=["/wrist/events"],
                                  visual_bounds=bounds, background=[0, 0, 0]),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="joints: state and action (LeRobot units)", origin="/robot"),
                rrb.TimeSeriesView(name="score and stages", origin="/task",
                                   contents=["/task/score", "/task/success", "/task/stages/**"]),
                rrb.TimeSeriesView(name="events per step", origin="/sensor", contents=["/sensor/n_events"]),
            ),
            column_shares=[5, 3, 4],
        ),
        rrb.TimePanel(timeline="step"),
        collapse_panels=True,
    )


class RolloutLogger:
    """Logs one episode of an EVLA/* env to a ``rerun.RecordingStream``.

    Call :meth:`log_reset` after ``env.reset`` and :meth:`log_step` after each ``env.step``,
    then :meth:`close`. Generic over the EVLA/* envs: the scene comes from the MuJoCo model, the
    stages from ``info["stages"]``. The logger only reads the env (``env.unwrapped.model`` /
    ``.data``) and never changes the observations it is given.

    Cost: per step the logger encodes the APS frame (JPEG), computes the event frame, and
    buffers every value; every ``LoggerConfig.columns_every`` steps it sends the buffers with
    ``send_columns`` (one call per entity instead of one ``log`` per value and step). See
    ``benchmarks/rerun_overhead.py`` for the measured overhead.

    Threading (``LoggerConfig.threaded``, off by default): the calls read what they need from the
    env at once (scene poses) and hand the rest to one writer thread, in call order; at most
    ``max_pending`` steps wait, and an error in the writer is raised by the next call. On two
    busy cores this was no faster than logging inline (the writer's Python work competes for the
    GIL with ``env.step``), so it is there for machines with idle cores. Rerun's time cursor is
    per thread, so every ``log`` on this stream happens on the writer thread.
    """

    def __init__(self, rec, env, config: LoggerConfig | None = None, spec: dict | None = None):
        self.rr = import_rerun()
        self.rec = rec
        self.env = env.unwrapped
        self.config = config or LoggerConfig()
        self.spec = dict(spec or {})
        self.width = int(self.env.sensor_config.width)
        self.height = int(self.env.sensor_config.height)
        self.window = RecentCount(self.config.event_window_n)
        self.buffer = EventBuffer([self.window])
        self.batches: list[ShapeBatch] = scene_batches(self.env.model) if self.config.scene else []
        self.dynamic_batches = [b for b in self.batches if b.dynamic]
        self._dynamic_all = _merged(self.dynamic_batches)  # one pose read for all of them
        self._dynamic_split = np.cumsum([len(b.geom_ids) for b in self.dynamic_batches])[:-1]
        cam = self.env.model.camera(so100.WRIST_CAMERA) if self.config.scene else None
        self._cam_id = None if cam is None else int(cam.id)
        self._stages: dict[str, bool] = {}
        self._step = 0
        self._t_us = 0
        self._owns_file = False
        self._pending: deque[Future] = deque()
        self._columns: dict[str, _Column] = {}  # writer thread only
        self._buffered_steps = 0
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="evla-rerun") if self.config.threaded else None
        self.last_info: dict | None = None
        """The ``info`` of the last logged step (the episode's outcome after the last step)."""

    # --- construction helpers ----------------------------------------------------------------
    @classmethod
    def to_file(cls, path, env, config: LoggerConfig | None = None, spec: dict | None = None,
                recording_id: str | None = None) -> "RolloutLogger":
        """A logger writing to a new .rrd at ``path`` (no viewer). Close it (or use ``with``)."""
        rr = import_rerun()
        path = Path(path)
        if path.suffix != ".rrd":
            raise ValueError(f"a Rerun recording path must end in .rrd; got {str(path)!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        batcher = rr.ChunkBatcherConfig(flush_num_bytes=FILE_FLUSH_NUM_BYTES)
        rec = rr.RecordingStream(APP_ID, recording_id=recording_id or str(uuid.uuid4()), batcher_config=batcher)
        rec.save(str(path))
        logger = cls(rec, env, config, spec)
        logger._owns_file = True
        return logger

    def close(self) -> None:
        """Wait for the writer, flush everything to the sink; a logger made by :meth:`to_file`
        also closes its file. Raises the writer's error, if it had one."""
        try:
            self._submit(self._flush_columns)
            self._drain(0)
        finally:
            if self._writer is not None:
                self._writer.shutdown(wait=True)
                self._writer = None
            self.rec.flush()
            if self._owns_file:
                self.rec.disconnect()

    def __enter__(self) -> "RolloutLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- logging -------------------------------------------------------------------------------
    def log_reset(self, obs: dict, info: dict) -> None:
        """Static parts (blueprint, scene shapes, instruction, properties) and step 0."""
        self._step, self._t_us = 0, int(info["t_us"])
        self.last_info = info
        eye = self._eye()
        fixed = [(b, batch_poses(b, self.env.data)) for b in self.batches if not b.dynamic]
        self._submit(self._write_reset, obs, info, eye, fixed, self._snapshot())

    def log_step(self, action, obs: dict, reward: float, info: dict) -> None:
        """One ``env.step``: ``action`` was computed from the previous observation; ``obs``,
        ``reward`` and ``info`` are what the step returned."""
        a = np.array(action, dtype=np.float64).reshape(-1)  # a copy: callers may reuse the array
        prev = (self._step, self._t_us)
        self._step, self._t_us = self._step + 1, int(info["t_us"])
        self.last_info = info
        self._submit(self._write_step, prev, a, float(reward), self._step, obs, info, self._snapshot())

    def event_frame(self, t_us: int) -> np.ndarray:
        """The logged event frame: (H, W) uint8, the polarity-agnostic count of the recent-count
        window ending at ``t_us``, min-max normalised (the paper's Eq. 3 before the optional
        Bayer demosaic; equal to every channel of ``count_frame(..., bayer=False)``)."""
        window = self.buffer.select(self.window, int(t_us))
        counts = np.bincount(window["y"].astype(np.intp) * self.width + window["x"], minlength=self.height * self.width)
        lo, hi = int(counts.min()), int(counts.max())
        # the same float32 pipeline as event_count -> min_max_normalise -> to_uint8, applied once
        # per distinct count value (a lookup table), so the result is identical and ~4x cheaper
        levels = to_uint8(min_max_normalise(np.arange(lo, hi + 1, dtype=np.float32)))
        return levels[counts - lo if lo else counts].reshape(self.height, self.width)

    # --- caller's thread -----------------------------------------------------------------------
    def _submit(self, fn, *args) -> None:
        if self._writer is None:
            fn(*args)
            return
        self._pending.append(self._writer.submit(fn, *args))
        self._drain(self.config.max_pending)

    def _drain(self, keep: int) -> None:
        """Wait until at most ``keep`` jobs are pending; re-raise a finished job's error."""
        while self._pending and (len(self._pending) > keep or self._pending[0].done()):
            self._pending.popleft().result()

    def _snapshot(self) -> tuple:
        """Poses of the moving geoms and of the wrist camera, now (the env moves on)."""
        if not self.config.scene:
            return ()
        d = self.env.data
        pos, quat = batch_poses(self._dynamic_all, d) if self._dynamic_all is not None else (np.empty((0, 3)),) * 2
        poses = list(zip(np.split(pos, self._dynamic_split), np.split(quat, self._dynamic_split)))
        cam = None if self._cam_id is None else (d.cam_xpos[self._cam_id].copy(), d.cam_xmat[self._cam_id].copy())
        return poses, cam

    def _eye(self) -> tuple | None:
        """A 3D view from behind and above the arm, looking at the middle of the workspace."""
        m, d = self.env.model, self.env.data
        root = int(m.body(so100.ROBOT_ROOT_BODY).id)
        objects = [batch_poses(b, d)[0] for b in self.batches if b.group == "objects"]
        if root < 0 or not objects:
            return None
        base = d.xpos[root].astype(np.float64)
        work = np.concatenate(objects).mean(axis=0).astype(np.float64)
        ahead = work[:2] - base[:2]
        ahead = ahead / (np.linalg.norm(ahead) or 1.0)
        side = np.array([-ahead[1], ahead[0]])
        target = (base + work) / 2
        position = target + np.r_[-0.55 * ahead + 0.30 * side, 0.45]
        return position.tolist(), target.tolist()

    # --- writer thread -------------------------------------------------------------------------
    def _set_time(self, step: int, t_us: int) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("sim_time", duration=np.timedelta64(t_us, "us"))

    def _write_reset(self, obs, info, eye, fixed, snapshot) -> None:
        rr, rec = self.rr, self.rec
        self.buffer.reset()
        self._stages = {name: bool(v) for name, v in info["stages"].items()}
        rec.send_blueprint(blueprint(self.width, self.height, eye, self.config.event_window_n), make_active=True)
        name = self.spec.get("env_id") or (self.env.spec.id if getattr(self.env, "spec", None) else type(self.env).__name__)
        title = name + "".join(f" {k}={self.spec[k]}" for k in ("seed",) if k in self.spec)
        rec.send_recording_name(title)
        rec.send_property("episode", rr.AnyValues(
            env_id=str(name),
            spec_json=json.dumps(self.spec, sort_keys=True, default=str),
            task=str(self.env.task),
        ))
        rec.log("task/instruction", rr.TextDocument(str(self.env.task)), static=True)
        rec.log("wrist/aps", rr.EncodedImage.from_fields(media_type="image/jpeg"), static=True)
        if self.config.event_points:
            rec.log("wrist/events", rr.AnnotationContext([(0, "OFF (p=-1)", OFF_COLOR), (1, "ON (p=+1)", ON_COLOR)]),
                    static=True)
            rec.log("wrist/events", rr.Points2D.from_fields(radii=0.5), static=True)  # half a pixel, every step
        if self.config.event_frame:
            rec.log("wrist/event_frame", rr.Image.from_fields(format=rr.components.ImageFormat(
                width=self.width, height=self.height, color_model="L", channel_datatype="U8")), static=True)
        names = list(so100.JOINT_NAMES)
        rec.log("robot/state", rr.SeriesLines(names=[f"{n} state" for n in names]), static=True)
        rec.log("robot/action", rr.SeriesLines(names=[f"{n} action" for n in names], widths=1.0), static=True)
        rec.log("task/score", rr.SeriesLines(names="score", widths=3.0), static=True)
        for stage in self._stages:
            rec.log(f"task/stages/{stage}", rr.SeriesLines(names=stage), static=True)
        if self.config.scene:
            self._write_scene_static(fixed)
        self._set_time(0, int(info["t_us"]))
        self._write_observation(0, obs, info, snapshot)

    def _write_step(self, prev, action, reward, step, obs, info, snapshot) -> None:
        rr = self.rr
        t_us = int(info["t_us"])
        self._column("robot/action", rr.Scalars, *prev, scalars=action)  # at the observation it came from
        self._set_time(step, t_us)
        self._column("task/reward", rr.Scalars, step, t_us, scalars=[reward])
        self._write_observation(step, obs, info, snapshot)

    def _write_observation(self, step: int, obs: dict, info: dict, snapshot: tuple) -> None:
        rr, rec, cfg = self.rr, self.rec, self.config
        image = obs["image"]
        events = np.asarray(obs["events"])
        t_us = int(info["t_us"])
        col, S = self._column, rr.Scalars
        col("wrist/aps", rr.EncodedImage, step, t_us, blob=_jpeg(image, cfg.jpeg_quality))
        self.buffer.append(events)
        if cfg.event_frame:
            # raw greyscale: exact, and cheaper than PNG; the file's LZ4 chunk compression keeps the
            # sparse frame at ~7 KiB (PNG: ~5.5 KiB for 0.3 ms more per step)
            col("wrist/event_frame", rr.Image, step, t_us, buffer=self.event_frame(t_us).tobytes())
        if cfg.event_points:
            pts = events
            if cfg.max_event_points is not None and pts.size > cfg.max_event_points:
                pts = pts[np.linspace(0, pts.size - 1, cfg.max_event_points).astype(np.int64)]
            xy = np.empty((pts.size, 2), dtype=np.float32)
            xy[:, 0] = pts["x"] + 0.5  # pixel centres
            xy[:, 1] = pts["y"] + 0.5
            col("wrist/events", rr.Points2D, step, t_us, positions=xy, class_ids=(pts["p"] > 0).astype(np.uint16))
        col("robot/state", S, step, t_us, scalars=np.asarray(obs["state"], dtype=np.float64))
        col("task/score", S, step, t_us, scalars=[float(info["score"])])
        col("task/success", S, step, t_us, scalars=[float(bool(info["is_success"]))])
        for stage, reached in info["stages"].items():
            col(f"task/stages/{stage}", S, step, t_us, scalars=[float(bool(reached))])
            if reached and not self._stages.get(stage, False):
                rec.log("task/log", rr.TextLog(f"step {step}: stage '{stage}' reached, score {info['score']:g}",
                                               level=rr.TextLogLevel.INFO))
            self._stages[stage] = self._stages.get(stage, False) or bool(reached)
        col("sensor/n_events", S, step, t_us, scalars=[float(events.size)])
        col("sensor/renders", S, step, t_us, scalars=[float(info.get("renders", 0))])
        col("sensor/aps_mean", S, step, t_us, scalars=[sum(cv2.mean(image)[:3]) / 3])  # = image.mean(), faster
        if cfg.scene:
            poses, cam = snapshot
            for b, (pos, quat) in zip(self.dynamic_batches, poses):
                if b.kind == "capsules":
                    col(f"scene/{b.entity}", rr.Capsules3D, step, t_us, translations=pos, quaternions=quat)
                else:
                    col(f"scene/{b.entity}", _ARCHETYPES[b.kind](rr), step, t_us, centers=pos, quaternions=quat)
            if cam is not None:
                col("scene/wrist_camera", rr.Transform3D, step, t_us, translation=cam[0][None], mat3x3=cam[1].reshape(1, 3, 3))
        self._buffered_steps += 1
        if self._buffered_steps >= cfg.columns_every:
            self._flush_columns()

    def _column(self, entity: str, archetype, step: int, t_us: int, **fields) -> None:
        """Buffer one row of ``entity`` (sent by :meth:`_flush_columns`)."""
        column = self._columns.get(entity)
        if column is None:
            column = self._columns[entity] = _Column(archetype)
        column.add(step, t_us, fields)

    def _flush_columns(self) -> None:
        rr = self.rr
        for entity, column in self._columns.items():
            if column.steps:
                self.rec.send_columns(entity, indexes=[
                    rr.TimeColumn("step", sequence=column.steps),
                    rr.TimeColumn("sim_time", duration=np.asarray(column.t_us, dtype="timedelta64[us]")),
                ], columns=column.columns())
                column.clear()
        self._buffered_steps = 0

    def _write_scene_static(self, fixed) -> None:
        rr, rec = self.rr, self.rec
        rec.log("scene", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for b in self.batches:
            common = dict(colors=b.colors, labels=list(b.names), show_labels=False)
            if b.kind == "boxes":
                arch = rr.Boxes3D(half_sizes=b.sizes, fill_mode="solid", **common)
            elif b.kind == "ellipsoids":
                arch = rr.Ellipsoids3D(half_sizes=b.sizes, fill_mode="solid", **common)
            elif b.kind == "capsules":
                arch = rr.Capsules3D(radii=b.sizes[:, 0], lengths=b.sizes[:, 1], fill_mode="solid", **common)
            else:
                arch = rr.Cylinders3D(radii=b.sizes[:, 0], lengths=b.sizes[:, 1], fill_mode="solid", **common)
            rec.log(f"scene/{b.entity}", arch, static=True)
        for b, (pos, quat) in fixed:
            rec.log(f"scene/{b.entity}", self._pose_fields(b, pos, quat), static=True)
        if self._cam_id is not None:
            m = self.env.model
            rec.log("scene/wrist_camera", rr.Pinhole(
                fov_y=math.radians(float(m.cam_fovy[self._cam_id])), aspect_ratio=self.width / self.height,
                camera_xyz=rr.ViewCoordinates.RUB, image_plane_distance=0.04,
            ), static=True)

    def _pose_fields(self, b: ShapeBatch, pos: np.ndarray, quat: np.ndarray):
        rr = self.rr
        if b.kind == "boxes":
            return rr.Boxes3D.from_fields(centers=pos, quaternions=quat)
        if b.kind == "ellipsoids":
            return rr.Ellipsoids3D.from_fields(centers=pos, quaternions=quat)
        if b.kind == "capsules":
            return rr.Capsules3D.from_fields(translations=pos, quaternions=quat)
        return rr.Cylinders3D.from_fields(centers=pos, quaternions=quat)


_ARCHETYPES = {
    "boxes": lambda rr: rr.Boxes3D,
    "ellipsoids": lambda rr: rr.Ellipsoids3D,
    "cylinders": lambda rr: rr.Cylinders3D,
}


def _merged(batches: list[ShapeBatch]) -> ShapeBatch | None:
    """One batch holding the geoms of ``batches`` (for reading all their poses at once)."""
    if not batches:
        return None
    return ShapeBatch(
        group="all", kind="mixed", geom_ids=np.concatenate([b.geom_ids for b in batches]),
        names=sum((b.names for b in batches), ()), colors=np.concatenate([b.colors for b in batches]),
        sizes=np.zeros((sum(len(b.geom_ids) for b in batches), 3), np.float32),
        offsets=np.concatenate([b.offsets for b in batches]), dynamic=True,
    )


class _Column:
    """Rows of one entity waiting for ``send_columns``: per row a step, a time and, per field,
    an array whose first axis is the row's instances."""

    def __init__(self, archetype):
        self.archetype = archetype
        self.clear()

    def clear(self) -> None:
        self.steps: list[int] = []
        self.t_us: list[int] = []
        self.lengths: list[int] = []
        self.fields: dict[str, list[np.ndarray]] = {}

    def add(self, step: int, t_us: int, fields: dict) -> None:
        self.steps.append(step)
        self.t_us.append(t_us)
        values = {k: v if isinstance(v, bytes) else np.asarray(v) for k, v in fields.items()}
        first = next(iter(values.values()))
        self.lengths.append(1 if isinstance(first, bytes) else len(first))  # a blob is one instance
        for k, v in values.items():
            self.fields.setdefault(k, []).append(v)

    def columns(self):
        data = {k: v if isinstance(v[0], bytes) else np.concatenate(v) for k, v in self.fields.items()}
        return self.archetype.columns(**data).partition(self.lengths)


def _jpeg(image: np.ndarray, quality: int) -> bytes:
    """An (H, W, 3) RGB uint8 image as JPEG bytes (OpenCV's encoder: about twice as fast as
    ``rr.Image(...).compress()``, which goes through PIL)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover
        raise RuntimeError(f"JPEG encoding of a {image.shape} image failed")
    return buf.tobytes()


def check_env_id(env_id: str) -> None:
    """Raise ValueError naming ``env_id`` unless it is a registered EVLA/* id."""
    from evla_sim.envs import registered_ids

    known = registered_ids()
    if env_id not in known:
        raise ValueError(f"unknown env id {env_id!r}; registered EVLA ids: {known}")


def log_episode_to_rrd(
    path,
    env_id: str,
    env_kwargs: dict | None = None,
    seed: int = 0,
    options: dict | None = None,
    policy: Callable[[dict], Any] | None = None,
    max_steps: int | None = None,
    config: LoggerConfig | None = None,
) -> dict:
    """Run one episode and save it as one .rrd at ``path``; returns its outcome.

    ``policy``: ``obs -> action`` (its ``reset()`` is called after ``env.reset`` when it has
    one); None runs the task's scripted expert. The episode ends at success (terminated), the
    env's time limit (truncated) or after ``max_steps`` steps. The fields mirror
    the episode records of ``evla-bench run`` (env id, kwargs, seed, reset options).
    Returns ``{"path", "steps", "score", "is_success", "stages"}``.
    """
    import gymnasium as gym

    check_env_id(env_id)
    if max_steps is not None and (isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 0):
        raise ValueError(f"max_steps must be None or an integer >= 0; got {max_steps!r}")
    env_kwargs, options = dict(env_kwargs or {}), dict(options or {})
    spec = {"env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "options": options}
    env = gym.make(env_id, **env_kwargs)
    try:
        if policy is None:
            from evla_sim.experts import for_env

            policy = for_env(env)
        with RolloutLogger.to_file(path, env, config, spec) as log:
            steps = run_logged_episode(env, log, policy, seed, options, max_steps)
            info = log.last_info
    finally:
        env.close()
    return {"path": str(path), "steps": steps, "score": float(info["score"]),
            "is_success": bool(info["is_success"]), "stages": dict(info["stages"])}


def run_logged_episode(env, log: RolloutLogger, policy, seed, options, max_steps=None) -> int:
    """reset + steps until terminated/truncated/``max_steps``, every one logged; returns steps."""
    obs, info = env.reset(seed=seed, options=options)
    if hasattr(policy, "reset"):
        policy.reset()
    log.log_reset(obs, info)
    steps, done = 0, False
    while not done and (max_steps is None or steps < max_steps):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        log.log_step(action, obs, reward, info)
        steps += 1
        done = terminated or truncated
    return steps
