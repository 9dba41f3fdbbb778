"""DART-style noise injection while recording (Laskey et al., "DART: Noise Injection for Robust
Imitation Learning", CoRL 2017): the env executes the expert's action plus Gaussian noise, while
the dataset stores the expert's clean action as the label. The arm drifts off the expert's path
and the labels show the way back, so a policy cloned from them learns to recover from the small
errors it will make itself (the compounding error of behaviour cloning; Ross et al., "A
Reduction of Imitation Learning and Structured Prediction to No-Regret Online Learning",
AISTATS 2011).

The noise is added to the five arm joint targets (LeRobot SO100 units: degrees about
mid-range), independently per joint and control step; the gripper target is left as the expert
gave it, so a grasp is never opened by noise. Its generator is seeded from the episode's seed,
so a recording stays deterministic.
"""

from __future__ import annotations

import numpy as np

from evla_sim.values import finite_number

ARM_JOINTS = 5
"""The first five of the six action values are arm joints; the sixth is the gripper."""
NOISE_STREAM = 0xDA27
"""Mixed with the episode seed into the noise generator's seed (independent of the env's streams)."""


class ActionNoise:
    """``execute(action) -> action + noise`` for :func:`evla_sim.rollout.run_episode` (module
    docstring). ``std_deg``: the noise's standard deviation per arm joint (degrees, > 0);
    ``rng``: its generator."""

    def __init__(self, std_deg: float, rng: np.random.Generator):
        self.std_deg = finite_number("action_noise_deg", std_deg, positive=True)
        self.rng = rng

    @classmethod
    def for_episode(cls, std_deg: float, episode_seed: int) -> ActionNoise:
        """The noise of one episode, seeded from its reset seed."""
        return cls(std_deg, np.random.default_rng([int(episode_seed), NOISE_STREAM]))

    def __call__(self, action: np.ndarray) -> np.ndarray:
        out = np.array(action, dtype=np.float32, copy=True)
        out[:ARM_JOINTS] += self.rng.normal(0.0, self.std_deg, ARM_JOINTS).astype(np.float32)
        return out
