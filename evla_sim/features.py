"""The feature keys of evla-sim: one name for each thing a dataset frame, a policy input and a
LeRobot checkpoint carry, shared by the data, policy and training layers (LeRobot's naming:
``observation.images.<camera>``, ``observation.state``, ``action``).

* :data:`IMAGE_KEY`: the APS frame of the wrist camera, (H, W, 3) uint8;
* :data:`EVENT_FRAME_KEY`: the event representation at the frame's time (by default the paper's
  count frame over the newest 2000 events, Eq. 3), (H, W, 3) uint8;
* :data:`OVERLAY_KEY`: the APS frame with the events overlaid (the paper's Eqs. 4-5), a model
  input built from the raw events, never stored;
* :data:`DARK_IMAGE_KEY`: training only: the APS frame re-simulated at low light, which the
  adapter's image dropout puts in place of the frame; never a model input of its own;
* :data:`DARK_EVENTS_KEY`: training only: the event frame of the same scene at the dark frame's
  low light, which the image dropout puts in place of the event frame (``dark_events``);
* :data:`EVENTS_INDEX_KEY`: int64 ``[start, stop)`` into the episode's raw-event side file:
  bookkeeping, outside LeRobot's ``observation.*`` namespace, so that no LeRobot policy takes it
  as an input (LeRobot makes every ``observation.*`` feature that is no image a state input);
  datasets of format 2 and older stored it as :data:`LEGACY_EVENTS_INDEX_KEY`;
* :data:`STATE_KEY`, :data:`ACTION_KEY`: float32 (6,) joint positions and targets in LeRobot
  SO100 units.

:data:`OBSERVATION_FIELD` maps each image input to the field of an evla-sim observation dict
(:func:`evla_sim.rollout.policy_input`) that feeds it.
"""

IMAGE_KEY = "observation.images.wrist"
EVENT_FRAME_KEY = "observation.images.wrist_events"
OVERLAY_KEY = "observation.images.wrist_overlay"
DARK_IMAGE_KEY = "observation.images.wrist_dark"
DARK_EVENTS_KEY = "observation.images.wrist_events_dark"
EVENTS_INDEX_KEY = "events_index"
LEGACY_EVENTS_INDEX_KEY = "observation.events_index"
STATE_KEY = "observation.state"
ACTION_KEY = "action"

OBSERVATION_FIELD = {IMAGE_KEY: "image", EVENT_FRAME_KEY: "event_frame", OVERLAY_KEY: "overlay"}
"""Which observation field feeds each model image input."""
