"""DART-style noise injection while recording (Laskey et al., "DART: Noise Injection for Robust
Imitation Learning", CoRL 2017): the env executes the expert's action plus Gaussian noise, while
the dataset stores the expert's clean action as the label. The arm drifts off the expert's path
and the labels show the way back, so a policy cloned from them learns to recover from the small
errors it will make itself (the compounding error of behaviour cloning; Ross et al., "A
Reduction of Imitation Learning and Structured Prediction to No-Regret Online Learning",
AISTATS 2011).

The noise is added to the five arm joint targets (LeRobot SO100 units: degrees about
mid-range), independently per joint; the gripper target is left as the expert gave it, so a
grasp is never opened by noise. Its generator is seeded from the episode's seed, so a recording
stays deterministic.

The actions are absolute position targets, so noise drawn afresh at every control step does not
accumulate: the servos low-pass it and the arm jitters about the expert's path. With a
correlation time ``correlation_s`` > 0 the noise is an Ornstein-Uhlenbeck process
(Uhlenbeck and Ornstein, Phys. Rev. 36, 1930), ``n[t+1] = a n[t] + sqrt(1 - a^2) std e[t]``
with ``a = exp(-dt / correlation_s)`` and ``e`` standard normal: the same stationary standard
deviation, but an offset that persists for about ``correlation_s``, so the arm is carried off
the path and the clean labels show how to get back, as DART's noise does for a velocity-
controlled robot.
"""

from __future__ import annotations

import math

import numpy as np

from evla_sim.robot import CONTROL_DT_S
from evla_sim.values import finite_number

ARM_JOINTS = 5
"""The first five of the six action values are arm joints; the sixth is the gripper."""
NOISE_STREAM = 0xDA27
"""Mixed with the episode seed into the noise generator's seed (independent of the env's streams)."""


def noise_description(std_deg: float, correlation_s: float = 0.0) -> str:
    """What the noise adds to an executed action, for a recording's journal."""
    text = f" + N(0, {std_deg:g} deg) per arm joint (DART)"
    return text + (f", Ornstein-Uhlenbeck with a {correlation_s:g} s correlation time" if correlation_s else "")


class ActionNoise:
    """``execute(action) -> action + noise`` for :func:`evla_sim.rollout.run_episode` (module
    docstring).

    Args:
        std_deg: the noise's (stationary) standard deviation per arm joint (degrees, > 0).
        rng: its generator.
        correlation_s: the noise's correlation time (s, >= 0); 0: drawn afresh at every call.
        dt_s: the time between calls (s): the env's control step.
    """

    def __init__(
        self, std_deg: float, rng: np.random.Generator, correlation_s: float = 0.0, dt_s: float = CONTROL_DT_S
    ):
        self.std_deg = finite_number("action_noise_deg", std_deg, positive=True)
        self.correlation_s = finite_number("action_noise_correlation_s", correlation_s, positive=False)
        dt_s = finite_number("dt_s", dt_s, positive=True)
        self.rng = rng
        self._keep = math.exp(-dt_s / self.correlation_s) if self.correlation_s else 0.0
        self._state: np.ndarray | None = None

    @classmethod
    def for_episode(cls, std_deg: float, episode_seed: int, correlation_s: float = 0.0) -> ActionNoise:
        """The noise of one episode, seeded from its reset seed."""
        return cls(std_deg, np.random.default_rng([int(episode_seed), NOISE_STREAM]), correlation_s)

    def sample(self) -> np.ndarray:
        """The next noise vector (degrees, one per arm joint)."""
        draw = self.rng.normal(0.0, self.std_deg, ARM_JOINTS)
        if self._state is None or not self._keep:
            self._state = draw  # the stationary distribution from the first call on
        else:
            self._state = self._keep * self._state + math.sqrt(1.0 - self._keep**2) * draw
        return self._state

    def __call__(self, action: np.ndarray) -> np.ndarray:
        out = np.array(action, dtype=np.float32, copy=True)
        out[:ARM_JOINTS] += self.sample().astype(np.float32)
        return out
