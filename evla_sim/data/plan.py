"""What a recording contains: a list of episode slots (task, lux, initial arm pose, kind).

The default is the paper's mix (Sec. IV-A and the appendix): for each task, demonstrations at
200, 100, 75 and 40 lux, half from the fixed home arm pose and half from a random initial pose,
plus 20 recovery episodes from random poses at 200 lux. The default episode counts per lux level
(Pick-Place 72, Sorting 56, Stacking 37) make about the paper's 310 / 244 / 170 episodes per task
(724 in all; here 308 / 244 / 168 = 720).

Every slot has a stable key, and every attempt at it a seed derived from that key, so a
recording is reproducible and ``--resume`` knows which slots are done whatever order they ran in.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

from evla_sim.values import finite_number

PAPER_LUX: tuple[float, ...] = (200.0, 100.0, 75.0, 40.0)
PAPER_EPISODES_PER_LUX: dict[str, int] = {
    "EVLA/PickPlace-v0": 72,
    "EVLA/Sorting-v0": 56,
    "EVLA/Stacking-v0": 37,
}
PAPER_RECOVERY_EPISODES = 20
PAPER_RECOVERY_LUX = 200.0
ARM_POSES = ("home", "random")
KINDS = ("demo", "recovery")


@dataclass(frozen=True)
class EpisodeSlot:
    """One demonstration to record.

    ``arm_pose``: ``"home"`` (the fixed initial pose) or ``"random"`` (a collision-free draw
    near home, :func:`evla_sim.sim.poses.sample_arm_pose`). ``kind``: ``"demo"`` or
    ``"recovery"`` (the paper's extra random-pose episodes at normal light). ``index`` numbers the
    slots of one (task, lux, arm_pose, kind) group.
    """

    task: str
    lux: float
    arm_pose: str
    kind: str
    index: int

    def __post_init__(self):
        if self.arm_pose not in ARM_POSES:
            raise ValueError(f"arm_pose must be one of {ARM_POSES}; got {self.arm_pose!r}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}; got {self.kind!r}")
        finite_number("lux", self.lux, positive=False)

    @property
    def key(self) -> str:
        return f"{self.task}|lux={self.lux:g}|pose={self.arm_pose}|{self.kind}|{self.index}"

    def seed(self, attempt: int, base_seed: int = 0) -> int:
        """The reset seed of attempt ``attempt`` (0-based): a stable 31-bit hash of the key."""
        return zlib.crc32(f"{base_seed}|{self.key}|attempt={attempt}".encode()) & 0x7FFFFFFF


def _count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{name} must be an integer >= 0; got {value!r}")
    return value


def paper_mix(
    tasks: list[str] | tuple[str, ...] = tuple(PAPER_EPISODES_PER_LUX),
    lux: tuple[float, ...] = PAPER_LUX,
    episodes_per_lux: int | dict[str, int] | None = None,
    recovery_episodes: int = PAPER_RECOVERY_EPISODES,
    recovery_lux: float = PAPER_RECOVERY_LUX,
) -> list[EpisodeSlot]:
    """The paper's recording mix for ``tasks``, in recording order (task, then lux).

    ``episodes_per_lux``: demonstrations per task and lux level (an int for every task, or a
    dict by task id; default :data:`PAPER_EPISODES_PER_LUX`), split between the home pose
    (the larger half when odd) and random poses. ``recovery_episodes`` random-pose episodes
    per task are added at ``recovery_lux``.
    """
    if not tasks:
        raise ValueError("paper_mix needs at least one task")
    if not lux and not recovery_episodes:
        raise ValueError("paper_mix needs at least one lux level or some recovery episodes")
    _count("recovery_episodes", recovery_episodes)
    slots: list[EpisodeSlot] = []
    for task in tasks:
        if isinstance(episodes_per_lux, dict):
            if task not in episodes_per_lux:
                raise ValueError(f"episodes_per_lux has no count for {task!r}; it has {sorted(episodes_per_lux)}")
            n = _count(f"episodes_per_lux[{task!r}]", episodes_per_lux[task])
        elif episodes_per_lux is None:
            if task not in PAPER_EPISODES_PER_LUX:
                raise ValueError(f"no default episode count for {task!r}; pass episodes_per_lux")
            n = PAPER_EPISODES_PER_LUX[task]
        else:
            n = _count("episodes_per_lux", episodes_per_lux)
        for level in lux:
            home = (n + 1) // 2
            slots += [EpisodeSlot(task, float(level), "home", "demo", i) for i in range(home)]
            slots += [EpisodeSlot(task, float(level), "random", "demo", i) for i in range(n - home)]
        slots += [EpisodeSlot(task, float(recovery_lux), "random", "recovery", i) for i in range(recovery_episodes)]
    keys = [s.key for s in slots]
    if len(set(keys)) != len(keys):
        raise ValueError("the recording plan has the same episode twice (a lux level given twice?)")
    return slots
