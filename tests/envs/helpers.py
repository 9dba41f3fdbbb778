"""Small builders shared by the env tests."""

import numpy as np

from evla_sim.sim import so100


def servo_targets(env) -> np.ndarray:
    """The action that keeps the servos' current targets: the arm stays exactly still."""
    u = env.unwrapped
    return so100.radians_to_lerobot(u.data.ctrl[u._act], u._limits).astype(np.float32)
