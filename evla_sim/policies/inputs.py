"""The inputs and outputs of the E-VLA policies, shared by every family: which image inputs each
fusion mode reads (the paper's image-only baseline, its overlay, Eqs. 4-5, its adapter, Eq. 6,
and the events-only probe) and the state and action sizes."""

from evla_sim.features import EVENT_FRAME_KEY, IMAGE_KEY, OVERLAY_KEY
from evla_sim.robot import MOTOR_NAMES

STATE_DIM = ACTION_DIM = len(MOTOR_NAMES)
"""6: the SO100's five arm joints and gripper, LeRobot units (degrees about mid-range, 0-100)."""

FUSION_INPUTS = {
    "image": (IMAGE_KEY,),
    "overlay": (OVERLAY_KEY,),
    "adapter": (IMAGE_KEY, EVENT_FRAME_KEY),
    "events": (EVENT_FRAME_KEY,),
}
"""The image inputs of each fusion mode, in the order the model uses them."""

FUSIONS = tuple(FUSION_INPUTS)
"""The fusion modes: image only, the overlay, the adapter and the events-only probe."""


def image_keys_for(fusion: str) -> tuple[str, ...]:
    """The image inputs a fusion mode reads, in the order the model uses them (KeyError for an
    unknown mode: the configs check the mode first)."""
    return FUSION_INPUTS[fusion]
