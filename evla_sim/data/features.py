"""The LeRobot features of an evla-sim dataset: names, shapes and units shared with LeRobot's SO100.

A frame (one 30 Hz control step) holds what the policy saw and what it did:

* ``observation.images.wrist``: the APS frame, (H, W, 3) uint8, stored as video;
* ``observation.images.wrist_events``: the event representation at the frame's time (by default
  the paper's count frame over the newest 2000 events, Eq. 3), (H, W, 3) uint8, stored as PNG
  images: lossless, since a lossy video codec smears sparse event frames;
* ``events_index``: int64 ``[start, stop)`` into the episode's raw-event side file (see
  :mod:`evla_sim.data.event_files`): the events of the control step that ended at this frame, so
  ``events[:stop]`` is everything the camera had produced by then. Bookkeeping, not an
  observation: outside ``observation.*``, so LeRobot's policies do not take it as a state input
  (dataset format 3; format 2 named it ``observation.events_index``);
* ``observation.state``: float32 (6,) measured joint positions, ``action``: float32 (6,) joint
  targets, both in LeRobot SO100 units (arm joints in degrees about mid-range, gripper 0-100)
  with LeRobot's names (``shoulder_pan.pos`` ... ``gripper.pos``), so sim and real data mix;
* the task string (the env's language instruction).
"""

from __future__ import annotations

from evla_sim.robot import CONTROL_HZ, MOTOR_NAMES, ROBOT_TYPE  # noqa: F401  (ROBOT_TYPE: re-exported)

FPS = CONTROL_HZ
"""Frames per second: one frame per control step."""

from evla_sim.features import (  # the dataset's feature names, re-exported
    ACTION_KEY,
    EVENT_FRAME_KEY,
    EVENTS_INDEX_KEY,
    IMAGE_KEY,
    STATE_KEY,
)


def dataset_features(width: int = 346, height: int = 260) -> dict[str, dict]:
    """The LeRobot ``features`` dict of an evla-sim dataset with ``width`` x ``height`` frames."""
    image = {"shape": (height, width, 3), "names": ["height", "width", "channels"]}
    return {
        IMAGE_KEY: {"dtype": "video", **image},
        EVENT_FRAME_KEY: {"dtype": "image", **image},
        EVENTS_INDEX_KEY: {"dtype": "int64", "shape": (2,), "names": ["start", "stop"]},
        STATE_KEY: {"dtype": "float32", "shape": (len(MOTOR_NAMES),), "names": list(MOTOR_NAMES)},
        ACTION_KEY: {"dtype": "float32", "shape": (len(MOTOR_NAMES),), "names": list(MOTOR_NAMES)},
    }
