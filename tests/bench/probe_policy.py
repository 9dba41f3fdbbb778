"""A test double for the benchmark's policy plumbing: the scripted expert's actions, plus a record
of every event frame the rollout handed it (saved under ``log_dir``, one file per spec)."""

import hashlib
import json
from pathlib import Path

import numpy as np

from evla_sim.experts import for_env


class FrameProbe:
    queued_actions = 0

    def __init__(self, env, event_frame, log_dir: str):
        self.expert = for_env(env)
        self.event_frame = event_frame
        key = hashlib.sha256(json.dumps(event_frame.to_dict(), sort_keys=True).encode()).hexdigest()[:16]
        self.path = Path(log_dir) / f"{key}.npz"
        self.frames: list[np.ndarray] = []

    @property
    def done(self) -> bool:
        return self.expert.done

    def reset(self) -> None:
        self.expert.reset()
        self.frames = []

    def __call__(self, obs):
        self.frames.append(np.array(obs["event_frame"]))
        np.savez(self.path, frames=np.stack(self.frames), spec=json.dumps(self.event_frame.to_dict()))
        return self.expert(obs)


def make(env, event_frame, log_dir):
    return FrameProbe(env, event_frame, log_dir)


class HoldStill:
    """A broken policy for the regression gate's test: it holds the arm where the episode starts."""

    event_frame = None
    queued_actions = 0
    done = False

    def reset(self) -> None:
        self.action = None

    def __call__(self, obs):
        if self.action is None:
            self.action = np.array(obs["state"], dtype=np.float32)
        return self.action


def make_still(env, event_frame):
    return HoldStill()


def make_flaky(env, event_frame, fail_if: str):
    """The scripted expert, or a RuntimeError while the file ``fail_if`` exists (an episode that
    fails for a reason outside the policy, such as a worker that cannot load it)."""
    if Path(fail_if).exists():
        raise RuntimeError(f"flaky policy: {fail_if} exists")
    return for_env(env)


class GivesUp(FrameProbe):
    """Acts as the expert for ``steps`` control steps, then raises (an episode that fails)."""

    def __init__(self, env, event_frame, log_dir: str, steps: int = 3):
        super().__init__(env, event_frame, log_dir)
        self.steps = steps

    def __call__(self, obs):
        if len(self.frames) >= self.steps:
            raise RuntimeError(f"the probe gives up after {self.steps} steps\nsecond line, not shown")
        return super().__call__(obs)


def make_giving_up(env, event_frame, log_dir, steps=3):
    return GivesUp(env, event_frame, log_dir, steps)
