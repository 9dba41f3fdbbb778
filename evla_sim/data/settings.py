"""What every episode of one recorded dataset shares: :class:`RecordingSettings`."""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field

from evla_sim.data.dagger import check_beta
from evla_sim.data.plan import EpisodeSlot
from evla_sim.events.spec import EventFrameSpec
from evla_sim.experts.build import check_expert_kind
from evla_sim.sensors.config import MAX_EXPOSURE_S
from evla_sim.values import finite_number

RESERVED_ENV_KWARGS = ("lux", "random_arm_pose", "render_mode", "width", "height", "exposure_s", "bayer", "device_seed")
"""Env kwargs that are settings fields or set per slot, so ``env_kwargs`` may not hold them."""


@dataclass(frozen=True)
class RecordingSettings:
    """What every episode of one dataset shares (checked again on resume).

    Args:
        width, height: frame size in pixels (the DAVIS346: 346 x 260).
        exposure_s: APS exposure time (s).
        bayer: colour (RGGB) sensor, as in the paper.
        device_seed: the simulated camera unit (threshold mismatch, fixed-pattern noise).
        event_frame: the :class:`~evla_sim.events.EventFrameSpec` of the stored event frames
            (default: the paper's count frame of the newest 2000 events, demosaicked on the
            colour sensor); the raw events are stored too, so other frames can be rebuilt.
        env_kwargs: further env kwargs (JSON values), e.g. ``{"sensor_overrides": {...}}``.
        base_seed: mixed into every slot's seeds (a different dataset from the same plan).
        max_attempts: tries per slot before it is given up (each attempt a new seed).
        max_episode_steps: override the task's time limit (control steps); None keeps it.
        action_noise_deg: DART-style noise injection (:mod:`evla_sim.data.dart`): the standard
            deviation (degrees) of the Gaussian noise added to each executed arm joint target,
            while the stored action stays the expert's; 0 (the default): none.
        action_noise_correlation_s: the noise's correlation time (s): 0 (the default) draws it
            afresh at every control step; > 0 makes it an Ornstein-Uhlenbeck process whose offset
            persists for about that long (:class:`evla_sim.data.dart.ActionNoise`).
        expert: the scripted expert that acts and labels (``evla_sim.experts.EXPERT_KINDS``):
            ``"timed"`` (the default), ``"markovian"`` or ``"markovian_settled"``.
        dagger_policy: DAgger (:mod:`evla_sim.data.dagger`): the recipe name (or file) of the
            learned policy that drives the arm, every visited state labelled by the expert,
            which must then be a Markovian one; every episode is kept, succeeded or not.
            None (the default): the expert acts.
        dagger_beta: with ``dagger_policy``, the probability (0 to 1) that a step executes the
            expert's action instead of the learner's (DAgger's mixture); default 0.
    """

    width: int = 346
    height: int = 260
    exposure_s: float = 0.010
    bayer: bool = True
    device_seed: int = 346
    event_frame: EventFrameSpec = field(default_factory=EventFrameSpec)
    env_kwargs: dict = field(default_factory=dict)
    base_seed: int = 0
    max_attempts: int = 3
    max_episode_steps: int | None = None
    action_noise_deg: float = 0.0
    action_noise_correlation_s: float = 0.0
    expert: str = "timed"
    dagger_policy: str | None = None
    dagger_beta: float = 0.0

    def __post_init__(self):
        if self.max_episode_steps is not None and (
            isinstance(self.max_episode_steps, bool)
            or not isinstance(self.max_episode_steps, int)
            or self.max_episode_steps < 1
        ):
            raise ValueError(f"max_episode_steps must be None or an integer >= 1; got {self.max_episode_steps!r}")
        for name in ("width", "height", "max_attempts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1; got {value!r}")
        if not isinstance(self.bayer, bool):
            raise ValueError(f"bayer must be True or False; got {self.bayer!r}")
        if not (
            isinstance(self.exposure_s, (int, float))
            and not isinstance(self.exposure_s, bool)
            and math.isfinite(self.exposure_s)
            and self.exposure_s > 0
        ):
            raise ValueError(f"exposure_s must be a finite number > 0 (seconds); got {self.exposure_s!r}")
        if self.exposure_s > MAX_EXPOSURE_S:  # the sensor's own limit, checked before any env is made
            raise ValueError(f"exposure_s must be at most {MAX_EXPOSURE_S:g} s; got {self.exposure_s!r}")
        if isinstance(self.device_seed, bool) or not isinstance(self.device_seed, int) or self.device_seed < 0:
            raise ValueError(f"device_seed must be an integer >= 0; got {self.device_seed!r}")
        object.__setattr__(
            self, "action_noise_deg", finite_number("action_noise_deg", self.action_noise_deg, positive=False)
        )
        object.__setattr__(
            self,
            "action_noise_correlation_s",
            finite_number("action_noise_correlation_s", self.action_noise_correlation_s, positive=False),
        )
        if self.action_noise_correlation_s and not self.action_noise_deg:
            raise ValueError(
                f"action_noise_correlation_s={self.action_noise_correlation_s!r} needs action_noise_deg > 0 "
                "(the noise it correlates)"
            )
        check_expert_kind(self.expert)
        object.__setattr__(self, "dagger_beta", check_beta(self.dagger_beta))
        if self.dagger_policy is not None:
            if not isinstance(self.dagger_policy, str) or not self.dagger_policy:
                raise ValueError(f"dagger_policy must be a policy recipe name or file; got {self.dagger_policy!r}")
            if self.expert == "timed":
                raise ValueError(
                    f"dagger_policy={self.dagger_policy!r} needs a Markovian expert, expert='markovian' or "
                    f"'markovian_settled' (the oracle that labels the states the policy visits); got expert={self.expert!r}"
                )
        elif self.dagger_beta:
            raise ValueError(f"dagger_beta={self.dagger_beta!r} needs a dagger_policy (the learner it mixes with)")
        if not isinstance(self.event_frame, EventFrameSpec):
            raise ValueError(f"event_frame must be an EventFrameSpec; got {self.event_frame!r}")
        object.__setattr__(self, "event_frame", self.event_frame.resolve(self.bayer))  # what is stored
        reserved = sorted(set(self.env_kwargs) & set(RESERVED_ENV_KWARGS))
        if reserved:
            raise ValueError(f"env_kwargs may not set {reserved}: they are RecordingSettings fields or set per slot")
        try:
            json.dumps(self.env_kwargs)
        except TypeError as err:
            raise ValueError(f"env_kwargs must be JSON values; got {self.env_kwargs!r} ({err})") from None

    def to_dict(self) -> dict:
        """Plain JSON values (the form stored in ``recording.json`` and compared on resume)."""
        d = dataclasses.asdict(self)
        d["event_frame"] = self.event_frame.to_dict()
        for name in ("action_noise_deg", "action_noise_correlation_s"):
            if not d[name]:  # datasets recorded before the option existed read the same
                del d[name]
        if d["expert"] == "timed":
            del d["expert"]
        if d["dagger_policy"] is None:
            del d["dagger_policy"], d["dagger_beta"]
        return json.loads(json.dumps(d))

    @classmethod
    def from_dict(cls, data: dict) -> RecordingSettings:
        """The inverse of :meth:`to_dict`."""
        data = dict(data)
        data["event_frame"] = EventFrameSpec.from_dict(data.get("event_frame") or {})
        return cls(**data)

    def env_kwargs_for(self, slot: EpisodeSlot) -> dict:
        """The env kwargs of a slot's episodes (the initial arm pose is a reset option)."""
        return {
            "lux": slot.lux,
            "exposure_s": self.exposure_s,
            "width": self.width,
            "height": self.height,
            "bayer": self.bayer,
            "device_seed": self.device_seed,
            **self.env_kwargs,
        }
