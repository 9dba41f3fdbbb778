"""Writing rollouts into a LeRobot dataset: the frame writer (a rollout observer) and the
LeRobot helpers the recorder needs. LeRobot is imported on first use."""

from __future__ import annotations

import contextlib
import os
import warnings
from collections.abc import Iterator

import numpy as np

from evla_sim.data.features import ACTION_KEY, EVENT_FRAME_KEY, EVENTS_INDEX_KEY, IMAGE_KEY, STATE_KEY
from evla_sim.events.types import empty_events
from evla_sim.rollout import RolloutObserver, StepView

LEROBOT_EXTRA = "pip install 'evla-sim[lerobot]'"


def import_lerobot_dataset():
    """``LeRobotDataset``, or an ImportError saying which extra installs it."""
    os.environ.setdefault("HF_HUB_OFFLINE", "1")  # datasets are local: never wait for the hub
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as err:
        raise ImportError(f"recording and reading evla-sim datasets needs LeRobot: {LEROBOT_EXTRA} ({err})") from err
    return LeRobotDataset


def video_backend() -> str:
    """The video decoder LeRobot should use here: ``"torchcodec"`` where it loads, else
    ``"pyav"``. LeRobot makes the same choice when given none
    (``lerobot.utils.import_utils.get_safe_default_video_backend``), but logs torchcodec's whole
    loading traceback (several screens) every time it is unavailable, as on a machine without
    FFmpeg's shared libraries; passing the choice avoids that. Decoding is exact with either."""
    try:
        import torchcodec  # noqa: F401
    except (ImportError, OSError, RuntimeError):
        return "pyav"
    return "torchcodec"


def quiet_lerobot_output() -> None:
    """Keep a terminal for the recorder's own progress bar: no SVT-AV1 banner per video, no HF
    ``datasets`` bar per episode. Call before ``datasets`` is imported: LeRobot re-enables those
    bars in code, and only the environment variable takes priority."""
    os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1: errors only
    os.environ.setdefault("HF_DATASETS_DISABLE_PROGRESS_BARS", "1")
    warnings.filterwarnings("ignore", message="Cannot enable progress bars", category=UserWarning)


@contextlib.contextmanager
def scheduling_kept() -> Iterator[None]:
    """Restore the calling thread's CPU scheduling policy when the block ends.

    SVT-AV1, the AV1 encoder LeRobot writes the APS videos with, switches the thread that starts
    an encoder to real-time ``SCHED_FIFO`` priority 99 when the process may (as root): observed
    here with PyAV 15 / SVT-AV1 3.0. The recorder would then run, and every process it starts
    would inherit, a real-time policy that starves the rest of the machine.
    """
    if not hasattr(os, "sched_getscheduler"):  # not Linux
        yield
        return
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        yield
    finally:
        if os.sched_getscheduler(0) != policy or os.sched_getparam(0) != param:
            os.sched_setscheduler(0, policy, param)


def drop_episode(dataset) -> None:
    """Discard the episode being recorded, after LeRobot's image-writer threads have finished
    its staged PNGs (deleting them earlier would race with the writes)."""
    writer = getattr(dataset.writer, "image_writer", None)
    if writer is not None:
        writer.wait_until_done()
    dataset.clear_episode_buffer(delete_images=True)


class FrameWriter(RolloutObserver):
    """Adds one LeRobot frame per control step to ``dataset`` and collects the raw events.

    Frame ``i`` is the observation the policy acted on at step ``i``, the event frame it saw
    (the rollout's, so what is stored is what the policy received), the ``[start, stop)`` slice
    of the episode's raw events that the step produced, and the action taken (LeRobot's
    convention).
    """

    def __init__(self, dataset):
        self.dataset = dataset
        self.frames = 0
        self._chunks: list[np.ndarray] = []
        self._n_events = 0

    def on_reset(self, step: StepView) -> None:
        self.frames, self._chunks, self._n_events = 0, [], 0

    def on_action(self, step: StepView, action) -> None:
        if step.event_frame is None:
            raise ValueError("FrameWriter needs the rollout to build an event frame (run_episode(event_frame=...))")
        events = np.asarray(step.obs["events"]).view(np.ndarray)
        self._chunks.append(events)
        self.dataset.add_frame(
            {
                IMAGE_KEY: step.obs["image"],
                EVENT_FRAME_KEY: step.event_frame,
                EVENTS_INDEX_KEY: np.array([self._n_events, self._n_events + events.size], dtype=np.int64),
                STATE_KEY: np.asarray(step.obs["state"], dtype=np.float32),
                ACTION_KEY: np.asarray(action, dtype=np.float32),
                "task": step.task,
            }
        )
        self._n_events += events.size
        self.frames += 1

    def events(self) -> np.ndarray:
        """Every event of the frames written so far, in time order."""
        return np.concatenate(self._chunks) if self._chunks else empty_events()
