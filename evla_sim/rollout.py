"""One episode loop and one policy contract for every EVLA/* consumer.

``evla-bench`` (results rows), ``evla-record`` (dataset frames) and ``evla-view`` (Rerun
recordings) all run episodes through :func:`run_episode`; what differs is the list of
:class:`RolloutObserver`\\ s. A scripted expert and a learned policy both satisfy
:class:`Policy`, so either runs anywhere.

    from evla_sim.rollout import run_episode
    outcome = run_episode(env, policy, seed=0, options={"config": 3}, observers=[logger])
    outcome.score, outcome.is_success, outcome.steps

What the policy is given at each control step (:func:`policy_input`): the env's observation
(``image``, ``events``, ``state``), the language instruction as ``task``, and, when the policy
names an :class:`~evla_sim.events.EventFrameSpec`, ``event_frame``: that spec's frame at the
step's time, (H, W, 3) uint8, and ``event_window``: the :class:`EventWindowView` of the step
(the window's raw events, and the overlay of Eqs. 4-5 on demand). Both come from the episode's
one :class:`~evla_sim.events.EventFrameBuilder`, which this loop owns: no policy or observer
keeps a window of its own. Observers receive the same frame and view, so a dataset stores, and
a Rerun recording shows, exactly what the policy saw. Without observers the frame is built only
at the steps where the policy reads its observation (:attr:`Policy.reads_observation`).

The env must be an EVLA/* env (or wrap one): ``env.unwrapped`` exposes ``sensor_config``
(``width``, ``height``, ``bayer``) and ``task`` (the instruction), and ``info`` carries
``t_us``, ``score``, ``is_success`` and ``stages``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from evla_sim.events.spec import EventFrameBuilder, EventFrameSpec

POLICY_MEMBERS = ("event_frame", "reset", "__call__", "done", "queued_actions")


@runtime_checkable
class Policy(Protocol):
    """What :func:`run_episode` needs from a policy.

    Attributes:
        event_frame: the :class:`~evla_sim.events.EventFrameSpec` of the event frame the
            policy reads (``obs["event_frame"]``), or None if it reads none (a scripted expert
            reads the simulator's state; an image-only policy reads ``obs["image"]``).
        done: True once the policy has nothing left to do (a scripted expert back at home).
            The loop may then end the episode early (``done_grace_steps``); learned policies
            are never done.
        queued_actions: actions already planned and not yet returned (a chunked policy's action
            queue; 0 means the next call computes a new chunk). Observers can log re-planning.
        reads_observation: optional (default True): False when the next call acts from the
            queue without reading ``obs`` (a chunked policy between chunks). The loop then skips
            building the step's event frame unless an observer needs it (~1.5 ms a step for a
            346x260 count frame); ``obs["event_window"]`` is there either way.

    Methods:
        reset(): forget the last episode; called after every ``env.reset``.
        __call__(obs) -> action: float32 (6,) absolute joint targets in LeRobot SO100 units
            (see :mod:`evla_sim.robot`); ``obs`` is :func:`policy_input`'s dict.
    """

    event_frame: EventFrameSpec | None

    def reset(self) -> None: ...

    def __call__(self, obs: dict[str, Any]) -> np.ndarray: ...

    @property
    def done(self) -> bool: ...

    @property
    def queued_actions(self) -> int: ...


def check_policy(policy) -> None:
    """Raise TypeError naming what ``policy`` lacks of the :class:`Policy` contract."""
    missing = [m for m in POLICY_MEMBERS if not hasattr(policy, m)]
    if missing:
        raise TypeError(
            f"{type(policy).__name__} is not an evla_sim Policy: it lacks {missing} (see evla_sim.rollout.Policy)"
        )
    spec = policy.event_frame
    if spec is not None and not isinstance(spec, EventFrameSpec):
        raise TypeError(f"{type(policy).__name__}.event_frame must be an EventFrameSpec or None; got {spec!r}")


@dataclass(frozen=True)
class EventWindowView:
    """The episode's event window at one step's time ``t_us`` (microseconds), read-only: the
    source of every event input of that step. ``spec`` is the resolved spec of the window."""

    builder: EventFrameBuilder = field(repr=False)
    t_us: int

    @property
    def spec(self) -> EventFrameSpec:
        return self.builder.spec

    def events(self) -> np.ndarray:
        """The raw events of the window (the event dtype, time order)."""
        return self.builder.window_events(self.t_us)

    def frame(self) -> np.ndarray:
        """The spec's event frame, (H, W, 3) uint8."""
        return self.builder.frame(self.t_us)

    def overlay(self, image: np.ndarray) -> np.ndarray:
        """The window's events painted over ``image`` (overlay fusion, Eqs. 4-5), (H, W, 3) uint8."""
        return self.builder.overlay(image, self.t_us)


@dataclass(frozen=True)
class StepView:
    """One moment of an episode, as observers see it.

    ``index``: control steps since the reset (0 at the reset). ``obs`` and ``info``: what the env
    returned. ``task``: the episode's instruction. ``event_frame``: the event frame at this step
    ((H, W, 3) uint8) or None. ``action``: the action whose step led here (None at the reset);
    ``reward``: that step's. ``window``: the step's :class:`EventWindowView` (None when the
    rollout builds no event frame).
    """

    index: int
    obs: dict
    info: dict
    task: str
    event_frame: np.ndarray | None
    action: np.ndarray | None = None
    reward: float = 0.0
    terminated: bool = False
    truncated: bool = False
    window: EventWindowView | None = None


@dataclass(frozen=True)
class EpisodeOutcome:
    """How an episode ended. ``end``: ``"success"``, ``"time limit"`` (the env truncated),
    ``"policy done"`` (the policy was done for ``done_grace_steps`` steps without success) or
    ``"max steps"``. ``events``: DVS events over the episode. ``event_frame``: the resolved
    spec of the frame the policy read (None if it read none). ``wall_s``: seconds it took."""

    steps: int
    score: float
    is_success: bool
    stages: dict
    events: int
    end: str
    event_frame: EventFrameSpec | None
    info: dict = field(repr=False)
    wall_s: float = 0.0


class RolloutObserver:
    """Base of the things that watch an episode; every hook is a no-op by default.

    Order per episode: :meth:`on_reset`, then for each step :meth:`on_action` (the policy acted on
    ``step``; the env has not stepped yet) and :meth:`on_step` (what the env returned), then
    :meth:`on_end`.
    """

    def on_reset(self, step: StepView) -> None:
        """After ``env.reset`` and ``policy.reset``."""

    def on_action(self, step: StepView, action: np.ndarray) -> None:
        """The policy chose ``action`` from ``step`` (frame i of a dataset: obs_i and action_i)."""

    def on_step(self, step: StepView) -> None:
        """After ``env.step(step.action)``."""

    def on_end(self, outcome: EpisodeOutcome) -> None:
        """After the last step."""


def policy_input(obs: dict, task: str, event_frame: np.ndarray | None, window: EventWindowView | None = None) -> dict:
    """The dict a policy is called with: the env's observation plus ``task`` (the instruction)
    and, when the policy reads events, ``event_frame`` and ``event_window`` (the step's
    :class:`EventWindowView`). The env's arrays are not copied."""
    out = dict(obs)
    out["task"] = task
    if event_frame is not None:
        out["event_frame"] = event_frame
    if window is not None:
        out["event_window"] = window
    return out


def frame_builder(env, spec: EventFrameSpec | None) -> EventFrameBuilder | None:
    """The builder of ``spec``'s frames for ``env``'s sensor (None for None)."""
    if spec is None:
        return None
    cfg = env.unwrapped.sensor_config
    return EventFrameBuilder(spec, cfg.height, cfg.width, cfg.bayer)


def _check_count(name: str, value) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0):
        raise ValueError(f"{name} must be None or an integer >= 0; got {value!r}")


def run_episode(
    env,
    policy: Policy,
    *,
    seed: int | None = None,
    options: dict | None = None,
    observers: Sequence[RolloutObserver] = (),
    event_frame: EventFrameSpec | None = None,
    max_steps: int | None = None,
    done_grace_steps: int | None = None,
    execute: Callable[[np.ndarray], np.ndarray] | None = None,
) -> EpisodeOutcome:
    """Run one episode of ``env`` with ``policy``: reset, then step until the env terminates
    (success) or truncates (time limit), ``max_steps`` steps, or the policy has been done for
    more than ``done_grace_steps`` steps.

    Args:
        env: an EVLA/* env (see the module docstring); it is not closed.
        policy: a :class:`Policy`.
        seed, options: ``env.reset``'s arguments.
        observers: :class:`RolloutObserver`\\ s, called in order.
        event_frame: the event frame to build when the policy reads none (observers that store
            or show one: the recorder, the Rerun logger). When the policy reads one, it is the
            policy's; asking for another is an error (the policy's input must be what is stored).
        max_steps: stop after this many steps (None: the env's own limit).
        done_grace_steps: end the episode once ``policy.done`` has held for more than this many
            steps (None: ignore ``done``), e.g. to stop recording an expert that went home
            without success.
        execute: maps the policy's action to the one the env executes (None: the policy's
            own), e.g. :class:`evla_sim.data.dart.ActionNoise` for DART-style noise injection.
            Observers see the policy's action (``on_action``, ``StepView.action``): what a
            dataset stores as the label.
    """
    check_policy(policy)
    _check_count("max_steps", max_steps)
    _check_count("done_grace_steps", done_grace_steps)
    if policy.event_frame is not None:
        bayer = env.unwrapped.sensor_config.bayer
        if event_frame is not None and event_frame.resolve(bayer) != policy.event_frame.resolve(bayer):
            raise ValueError(
                f"the policy reads the event frame {policy.event_frame}, but the rollout was asked for {event_frame}"
            )
        event_frame = policy.event_frame
    builder = frame_builder(env, event_frame)
    reads_frame = policy.event_frame is not None
    start = time.perf_counter()

    obs, info = env.reset(seed=seed, options=dict(options or {}))
    policy.reset()
    task = str(env.unwrapped.task)
    frame = window = None
    every_frame = bool(observers)  # observers see the frame of every step; the policy may not need it
    if builder is not None:
        builder.reset()
        builder.append(obs["events"])
        window = EventWindowView(builder, int(info["t_us"]))
        frame = window.frame() if every_frame else None
    view = StepView(0, obs, info, task, frame, window=window)
    for o in observers:
        o.on_reset(view)

    steps = events = done_for = 0
    end = None
    while end is None:
        if max_steps is not None and steps >= max_steps:
            end = "max steps"
            break
        if reads_frame and frame is None and getattr(policy, "reads_observation", True):
            frame = window.frame()
        action = policy(policy_input(obs, task, frame, window) if reads_frame else policy_input(obs, task, None))
        for o in observers:
            o.on_action(view, action)
        obs, reward, terminated, truncated, info = env.step(action if execute is None else execute(action))
        steps += 1
        events += int(obs["events"].size)
        if builder is not None:
            builder.append(obs["events"])
            window = EventWindowView(builder, int(info["t_us"]))
            frame = window.frame() if every_frame else None
        view = StepView(steps, obs, info, task, frame, action, float(reward), bool(terminated), bool(truncated), window)
        for o in observers:
            o.on_step(view)
        done_for = done_for + 1 if policy.done else 0
        if terminated:
            end = "success" if info["is_success"] else "terminated"
        elif truncated:
            end = "time limit"
        elif done_grace_steps is not None and done_for > done_grace_steps:
            end = "policy done"
    outcome = EpisodeOutcome(
        steps=steps,
        score=float(info["score"]),
        is_success=bool(info["is_success"]),
        stages=dict(info["stages"]),
        events=events,
        end=end,
        event_frame=builder.spec if reads_frame else None,
        info=info,
        wall_s=time.perf_counter() - start,
    )
    for o in observers:
        o.on_end(outcome)
    return outcome
