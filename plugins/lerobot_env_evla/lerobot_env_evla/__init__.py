"""LeRobot env plugin for evla-sim: ``lerobot-eval --env.type=evla`` (imported by LeRobot's
plugin discovery, see pyproject.toml).

    lerobot-eval --env.type=evla --env.task=PickPlace-v0 --env.lux=20 \
        --policy.path=outputs/train/act/checkpoints/last/pretrained_model --eval.n_episodes=10

:class:`EvlaEnvConfig` is an ``EnvConfig`` (``lerobot/envs/configs.py``) registered as ``"evla"``;
``task`` is an EVLA task (``PickPlace-v0``, ``Sorting-v0``, ``Stacking-v0``, or the full
``EVLA/...`` id), ``lux``, ``exposure_s``, the event window and representation, the image size and
``fixed_config`` are fields. The env is evla-sim's with LeRobot's observation convention
(:mod:`evla_sim.envs.lerobot_obs`): ``pixels/wrist`` (APS frame), ``pixels/wrist_events`` (the event
frame) and ``agent_pos``, mapped to ``observation.images.wrist``, ``observation.images.wrist_events``
and ``observation.state``, the names of an evla-sim dataset's features; success is the env's
``info["is_success"]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig

import evla_sim  # noqa: F401  (registers EVLA/*)
from evla_sim.envs import STUDY_EPISODE_STEPS, TASK_IDS
from evla_sim.events.spec import EventFrameSpec
from evla_sim.features import ACTION_KEY, EVENT_FRAME_KEY, IMAGE_KEY, STATE_KEY

PACKAGE = "lerobot_env_evla"
TASKS = tuple(i.removeprefix("EVLA/") for i in TASK_IDS)

for _task in TASKS:
    _id = f"{PACKAGE}/{_task}"
    if _id not in gym.registry:
        gym.register(
            id=_id,
            entry_point="evla_sim.envs.lerobot_obs:make_lerobot_env",
            kwargs={"task_id": f"EVLA/{_task}"},
            max_episode_steps=gym.spec(f"EVLA/{_task}").max_episode_steps,
        )


@EnvConfig.register_subclass("evla")
@dataclass
class EvlaEnvConfig(EnvConfig):
    """evla-sim's tasks for ``lerobot-eval`` (module docstring).

    Fields: ``task``; ``lux`` (illuminance); ``exposure_s`` (APS exposure, None: the env's 10 ms);
    ``events`` (False: no event camera); ``event_window``, ``event_window_size``,
    ``event_representation`` (the :class:`~evla_sim.events.EventFrameSpec`; the paper's count of
    the newest 2000 events by default); ``width``, ``height`` (the camera, 346x260 by default);
    ``fixed_config`` (0..9: one of the task's fixed evaluation configurations at every reset;
    None: random spawns from the seed); ``episode_length`` (control steps; None: the study's cut,
    :data:`evla_sim.envs.STUDY_EPISODE_STEPS` as ``evla-bench`` scores it: 600 for Pick-Place and
    Stacking, 1200 for Sorting).

    ``lerobot-eval`` reports ``pc_success`` (``info["is_success"]``) and ``avg_sum_reward``: the
    env's reward is the step's gain in the paper's partial credit, so an episode's summed reward
    is its partial-credit score (0-1) and ``avg_sum_reward`` x 100 is the partial credit in
    percent that ``evla-bench`` reports.
    """

    task: str | None = "PickPlace-v0"
    fps: int = 30
    lux: float = 200.0
    exposure_s: float | None = None
    events: bool = True
    event_window: str = "recent_count"
    event_window_size: int = 2000
    event_representation: str = "count"
    width: int = 346
    height: int = 260
    fixed_config: int | None = None
    episode_length: int | None = None
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        name = str(self.task).removeprefix("EVLA/")
        if name not in TASKS:
            raise ValueError(f"EvlaEnvConfig.task must be one of {TASKS} (or EVLA/<task>); got {self.task!r}")
        self.task = name
        length = self.episode_length
        if length is not None and (isinstance(length, bool) or not isinstance(length, int) or length < 1):
            raise ValueError(f"EvlaEnvConfig.episode_length must be an integer >= 1 or None; got {length!r}")
        self.event_spec()  # validates the event-frame fields
        image = PolicyFeature(type=FeatureType.VISUAL, shape=(self.height, self.width, 3))
        self.features = {
            "action": PolicyFeature(type=FeatureType.ACTION, shape=(6,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(6,)),
            "pixels/wrist": image,
        }
        self.features_map = {
            "action": ACTION_KEY,
            "agent_pos": STATE_KEY,
            "pixels/wrist": IMAGE_KEY,
        }
        if self.events:
            self.features["pixels/wrist_events"] = image
            self.features_map["pixels/wrist_events"] = EVENT_FRAME_KEY

    def event_spec(self) -> EventFrameSpec:
        return EventFrameSpec(
            window=self.event_window, window_size=self.event_window_size, representation=self.event_representation
        )

    @property
    def package_name(self) -> str:
        return PACKAGE

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {
            "lux": float(self.lux),
            "width": self.width,
            "height": self.height,
            "events": self.events,
            "event_frame": self.event_spec().to_dict(),
            "config": self.fixed_config,
            "render_mode": "rgb_array",
        }
        if self.exposure_s is not None:
            kwargs["exposure_s"] = float(self.exposure_s)
        steps = self.episode_length or STUDY_EPISODE_STEPS.get(f"EVLA/{self.task}")
        if steps is not None:
            kwargs["max_episode_steps"] = int(steps)
        return kwargs
