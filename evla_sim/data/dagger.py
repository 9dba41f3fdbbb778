"""DAgger episodes (Ross, Gordon and Bagnell, "A Reduction of Imitation Learning and Structured
Prediction to No-Regret Online Learning", AISTATS 2011): a learned policy drives the arm, and
every state it visits is labelled with the action the expert would take there.

The labels need an expert that can answer for any state, not only for states on its own path:
:class:`evla_sim.experts.MarkovianExpert`, whose action is a function of the state alone. At
each control step :class:`DaggerRollout` asks both, at the same state: the oracle for the label
(what the dataset stores) and the learner for the action the env executes (with probability
``beta``, the oracle's own: DAgger's mixture policy, ``beta`` = 0 being its usual choice after
the first round). Episodes are kept whether or not the learner succeeded: its failures are the
states the demonstrations lack.

The mixture's draws come from a generator seeded from the episode's seed, so a recording
stays deterministic as far as the learner is.
"""

from __future__ import annotations

import numpy as np

from evla_sim.values import finite_number

BETA_STREAM = 0xDA66E
"""Mixed with the episode seed into the mixture's generator (independent of the env's streams)."""


def check_beta(beta) -> float:
    """``beta`` as a float if it is a probability (0 to 1); else ValueError naming it."""
    beta = finite_number("dagger_beta", beta, positive=False)
    if beta > 1:
        raise ValueError(f"dagger_beta must be a probability from 0 to 1; got {beta!r}")
    return beta


class DaggerRollout:
    """A :class:`evla_sim.rollout.Policy` whose action is the ``oracle``'s label, while
    :meth:`execute` hands the env the ``learner``'s action of the same step (or, with
    probability ``beta``, the oracle's).

    Pass it to :func:`evla_sim.rollout.run_episode` with ``execute=rollout.execute``; call
    :meth:`start_episode` with the episode's seed before each episode. It reads the learner's
    event frame; the oracle reads the simulator. ``learner_steps`` and ``oracle_steps`` count
    whose action the env executed in the last episode. ``learner_recipe``: the learner's recipe
    (name, file, sha256) for the journal, if it came from one.
    """

    def __init__(self, learner, oracle, beta: float = 0.0, learner_recipe: dict | None = None):
        if getattr(oracle, "event_frame", None) is not None:
            raise ValueError(f"the DAgger oracle must read the simulator's state, not an event frame; got {oracle!r}")
        self.learner, self.oracle, self.beta = learner, oracle, check_beta(beta)
        self.learner_recipe = learner_recipe
        self.event_frame = learner.event_frame
        self.name = f"DAgger({getattr(learner, 'name', type(learner).__name__)})"
        self._rng = np.random.default_rng(BETA_STREAM)
        self._executed: np.ndarray | None = None
        self.learner_steps = self.oracle_steps = 0

    def made_by(self) -> dict:
        """How its episodes are made, for the recorder's journal: the labels, what the env
        executed, and the learner's recipe."""
        made = {
            "labels": f"{type(self.oracle).__name__} (the oracle of every visited state)",
            "executed": f"the learner's action, the oracle's with probability {self.beta:g} (DAgger)",
        }
        if self.learner_recipe is not None:
            made["learner_recipe"] = dict(self.learner_recipe)
        return made

    def start_episode(self, episode_seed: int) -> None:
        """Seed the mixture's draws from the episode's reset seed."""
        self._rng = np.random.default_rng([int(episode_seed), BETA_STREAM])

    def reset(self) -> None:
        self.learner.reset()
        self.oracle.reset()
        self._executed = None
        self.learner_steps = self.oracle_steps = 0

    @property
    def done(self) -> bool:
        return False  # the learner decides when the episode ends (success or the time limit)

    @property
    def queued_actions(self) -> int:
        return self.learner.queued_actions

    def __call__(self, obs: dict) -> np.ndarray:
        label = np.asarray(self.oracle(obs), np.float32)
        acted = np.asarray(self.learner(obs), np.float32)  # every step, so its action queue stays in step
        if self.beta and self._rng.random() < self.beta:
            acted = label
            self.oracle_steps += 1
        else:
            self.learner_steps += 1
        self._executed = acted
        return label

    def execute(self, label: np.ndarray) -> np.ndarray:
        """The action the env executes for the step whose label is ``label``."""
        if self._executed is None:
            raise RuntimeError("DaggerRollout.execute called before the step's action was computed")
        return self._executed
