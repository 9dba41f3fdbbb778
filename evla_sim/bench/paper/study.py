"""The paper study as data: the datasets to record, the policies to train on them and the
sweeps that score them (the sim's versions of Tab. 1-4, Tab. S1, Tab. S4 and Tab. S5 of "E-VLA:
Event-Augmented Vision-Language-Action Model for Dark and Blurred Scenes").

The sweeps and the paper's numbers they are compared with are defined together in
:mod:`evla_sim.bench.paper.evaluations` (re-exported here), the plan types of the datasets and
policies in :mod:`evla_sim.bench.paper.study_plans`. :mod:`evla_sim.bench.paper.pipeline` runs it
(``evla-bench pipeline``). Every stage's output is keyed by a hash of its plan's fields, so a
changed field reruns that stage and the stages after it.

Units: illuminance in lux, times in control steps (30 Hz) unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

from evla_sim.bench.paper.evaluations import (
    EVALUATIONS,
    MULTITASK,
    SORTING,
    STACKING,
    EvaluationPlan,
)
from evla_sim.bench.paper.study_plans import DatasetPlan, PolicyPlan
from evla_sim.envs.task_spec import load_task_spec

MIX, BRIGHT = "pickplace-100-40lux", "pickplace-200lux"
BRIGHT_SETTLED, BRIGHT_DAGGER = "pickplace-200lux-settled", "pickplace-200lux-settled-dagger1"
TASK_MIXES: dict[str, tuple[str, str, int]] = {
    SORTING: ("sorting", "Sorting", 56),
    STACKING: ("stacking", "Stacking", 37),
}
"""Tab. S5's tasks: the short name of their datasets and policies, their label, and the paper's
demonstrations per lux level (its supplementary's counts, as ``evla-record``'s defaults)."""

DATASETS: tuple[DatasetPlan, ...] = (
    # The paper's Pick-Place mix (72 demonstrations at each of 200, 100, 75 and 40 lux and 20
    # recovery episodes) in two datasets that record side by side on two cores.
    DatasetPlan(BRIGHT, (200.0,), 72, recovery=20),
    DatasetPlan(MIX, (100.0, 75.0, 40.0), 72),
    # Tab. 2's models: the same 92 slots at 200 lux demonstrated by the settled Markovian expert,
    # then one DAgger round (40 slots driven by the image-only policy trained on them, every
    # visited state labelled by that expert).
    DatasetPlan(BRIGHT_SETTLED, (200.0,), 72, recovery=20, expert="markovian_settled"),
    DatasetPlan(
        BRIGHT_DAGGER,
        (200.0,),
        40,
        seed=101,
        expert="markovian_settled",
        dagger_policy="image_only_200lux_settled",
        max_episode_steps=600,
    ),
) + tuple(
    # Tab. S5 (and Tab. 3's Sorting columns): the same mix for Sorting and for Stacking.
    plan
    for task, (short, _, per_lux) in TASK_MIXES.items()
    for plan in (
        DatasetPlan(f"{short}-200lux", (200.0,), per_lux, recovery=20, task=task),
        DatasetPlan(f"{short}-100-40lux", (100.0, 75.0, 40.0), per_lux, task=task),
    )
)

_MIXED = (BRIGHT, MIX)
REPLAN = {"n_action_steps": 20}
"""Every study policy predicts 40-step chunks and executes the first 20 (0.67 s at 30 Hz)
before predicting the next: more closed-loop than the paper's synchronous whole chunks."""
CNN = {"encoder": "cnn", "random_shift_px": 4}
"""Image only and the adapters use the CNN encoder family (a compact GroupNorm ResNet) trained
with a random shift of up to 4 pixels (DrQ): on the same 92 demonstrations and 4000 steps, image
only at 200 lux succeeded in 8 of 20 episodes without the shift, as the ViT did, and in 18 with
it; on the mix at 75 lux in 20 of 20 against the ViT's 15 (``benchmarks/results/competence``,
``benchmarks/results/policy_probes``). The overlay stays on the ViT, which did better there."""
EVENT_STAGE = {"train_stage": "events", "optimizer_lr": 5e-4}
JOINT_STAGE = {"optimizer_lr": 1e-4}
"""The adapter's progressive schedule (the paper's Action -> Event -> Joint, its Tab. 5): the
image-only policy of the same data is the Action stage; the Event stage starts from it and
trains only the event branch and the fusion (learning rate 5e-4 as the paper's); the Joint
stage then fine-tunes everything (1e-4)."""
STAGE_STEPS = 4500
"""Steps of each adapter stage (the paper: 10k each). On the mix, the gated adapter
(:data:`ADAPTER_GATE`) succeeded at 20 lux in 6 of 20 episodes after 1500 steps a stage, in 11 of
20 after 4500 and in 11 of 20 after 6000 (``benchmarks/results/competence``, "Longer adapter stages")."""
ADAPTER_GATE = {"dark_events": True, "cnn_fuse": "mlp", "lit_fusion_penalty": 1.0}
"""How every adapter learns to use events where the frame is dark, and only there: a dropped
sample's event frame is the DVS's at the dark frame's lux too (``dark_events``), each stage's
fusion is the paper's MLP on the concatenated features (``cnn_fuse``), which sees the image
features and so can gate on them, and a penalty on the fusion's event term in lit samples
(``lit_fusion_penalty``) asks it to. With 4500 steps a stage, on the mix: 39 of 40 episodes at
75 lux (the earlier ungated adapter 12 of 20), 31 of 40 at 25 lux and 24 of 40 at 20 lux (9 of
20) (``benchmarks/results/competence``)."""

BRIGHT_DARK_LUX = {"dark_dropout_lux": [2.0, 50.0]}
"""The 200-lux adapter's dark frames span 2-50 lux, not the default 2-25: its lit frames are all
200 lux, so with 2-25 nothing it trained on looked like a dim 30-50-lux frame, and its gated
fusion stayed shut there: 0 and 2 of 20 at 40 and 30 lux (``benchmarks/results/ood`` at commit
c147cd6), against 17 and 17 with 2-50 lux, and 18 / 14 / 14 of 20 at 100 / 75 / 20 lux against 10
/ 10 / 15 (``benchmarks/results/competence``, "The 200-lux adapter's dark range"). The mix keeps the
default: its demonstrations hold 40- and 75-lux frames, where the fusion is penalised as lit."""

_MIX_TEXT = "308 scripted-expert Pick-Place demonstrations at 200, 100, 75 and 40 lux (the paper's mix)"
_BRIGHT = (BRIGHT_SETTLED, BRIGHT_DAGGER)
_SETTLED_TEXT = "92 settled-Markovian-expert Pick-Place demonstrations at 200 lux"
_BRIGHT_TEXT = f"{_SETTLED_TEXT} and 40 DAgger episodes at 200 lux (the paper's Tab. 2 models)"


def _adapter_stages(
    name: str,
    datasets: tuple[str, ...],
    image_only: str,
    text: str,
    event_frame: dict | None = None,
    data_fields: dict | None = None,
) -> tuple[PolicyPlan, ...]:
    """The Event stage ``<name>_events`` from ``image_only``, then the Joint stage ``name``: the
    study's one adapter recipe, reading ``event_frame`` (``EventFrameSpec`` fields; None: the
    paper's count of the newest 2000 events), with ``data_fields`` (config fields that fit the
    recipe to its data, as :data:`BRIGHT_DARK_LUX`)."""
    frame = {} if event_frame is None else {"event_frame": event_frame}
    recipe = {**REPLAN, **CNN, **ADAPTER_GATE, **(data_fields or {}), **frame}
    return (
        PolicyPlan(
            f"{name}_events",
            datasets,
            "adapter",
            f"E-VLA event adapter after its Event stage (event branch and fusion trained from {image_only}), "
            f"trained on {text}",
            {**recipe, **EVENT_STAGE},
            steps=STAGE_STEPS,
            init_from=image_only,
        ),
        PolicyPlan(
            name,
            datasets,
            "adapter",
            f"E-VLA hierarchical event adapter (progressive schedule from {image_only}), trained on {text}",
            {**recipe, **JOINT_STAGE},
            steps=STAGE_STEPS,
            init_from=f"{name}_events",
        ),
    )


REPRESENTATIONS = (
    ("polarity_sum", {"representation": "polarity_sum", "demosaic": True}, "polarity-sum accumulation"),
    ("time_surface", {"representation": "time_surface", "demosaic": False}, "time-surface"),
    ("voxel_grid", {"representation": "voxel_grid", "demosaic": False}, "3-bin voxel-grid"),
)
"""Tab. S4's event representations beside the count frame ``adapter`` reads, as (name, event
frame, label): one adapter each (``adapter_<name>``), on the same data and by the same recipe.
The RGGB demosaic applies to the accumulation frames only."""
WINDOWS = (
    ("window500", {"window": "recent_count", "window_size": 500}, "newest-500-event count"),
    ("window4000", {"window": "recent_count", "window_size": 4000}, "newest-4000-event count"),
    ("window20ms", {"window": "fixed_duration", "window_size": 20_000}, "20-ms count"),
)
"""Tab. 4's event windows beside the newest 2000 events ``adapter`` reads, as (name, event frame,
label): one adapter each (``adapter_<name>``), on the same data and by the same recipe, as the
paper retrained one per window."""


POLICIES: tuple[PolicyPlan, ...] = (
    PolicyPlan("image_only", _MIXED, "image", f"E-VLA image-only baseline, trained on {_MIX_TEXT}", {**REPLAN, **CNN}),
    PolicyPlan(
        "image_augment",
        _MIXED,
        "image",
        f"image only with training-time darkening and motion-blur augmentation, trained on {_MIX_TEXT}",
        {**REPLAN, "augment": True},
    ),
    PolicyPlan(
        "image_enhance",
        _MIXED,
        "image",
        "image only on multi-scale-Retinex-enhanced frames (a classical stand-in for the paper's "
        f"RetinexNet row), trained on {_MIX_TEXT}",
        {**REPLAN, "enhance": "retinex"},
    ),
    # The overlay stays on the ViT: on the mix, the CNN with the random shift succeeded in 8 of 20
    # at 75 lux against the ViT's 16 (p = 0.012, benchmarks/results/competence/mix_cnn).
    PolicyPlan("overlay", _MIXED, "overlay", f"E-VLA parameter-free event overlay, trained on {_MIX_TEXT}", REPLAN),
    *_adapter_stages("adapter", _MIXED, "image_only", _MIX_TEXT),
    # The DAgger round's learner: on the settled expert's 92 demonstrations, 16 of 20 at 200 lux;
    # on those and its 40 DAgger episodes, 20 of 20 (benchmarks/results/competence).
    PolicyPlan(
        "image_only_200lux_settled",
        (BRIGHT_SETTLED,),
        "image",
        f"E-VLA image-only baseline, trained on {_SETTLED_TEXT} (the learner of the DAgger round of {BRIGHT_DAGGER})",
        {**REPLAN, **CNN},
    ),
    PolicyPlan(
        "image_only_200lux",
        _BRIGHT,
        "image",
        f"E-VLA image-only baseline, trained on {_BRIGHT_TEXT}",
        {**REPLAN, **CNN},
    ),
    PolicyPlan("overlay_200lux", _BRIGHT, "overlay", f"E-VLA event overlay, trained on {_BRIGHT_TEXT}", REPLAN),
    *_adapter_stages("adapter_200lux", _BRIGHT, "image_only_200lux", _BRIGHT_TEXT, data_fields=BRIGHT_DARK_LUX),
) + tuple(
    plan
    for table, variants in (("Tab. S4", REPRESENTATIONS), ("Tab. 4", WINDOWS))
    for name, frame, label in variants
    for plan in _adapter_stages(
        f"adapter_{name}", _MIXED, "image_only", f"{_MIX_TEXT}, reading the {label} event frame ({table})", frame
    )
)


def _task_policies(task: str) -> tuple[PolicyPlan, ...]:
    """Tab. S5's policies of one task, trained on that task's mix alone (the small family reads
    no instruction, so one policy per task): image only, the overlay and the adapter by the
    progressive schedule, each as its Pick-Place counterpart."""
    short, label, per_lux = TASK_MIXES[task]
    datasets = (f"{short}-200lux", f"{short}-100-40lux")
    text = f"{4 * per_lux + 20} scripted-expert {label} demonstrations at 200, 100, 75 and 40 lux (the paper's mix)"
    return (
        PolicyPlan(
            f"image_only_{short}", datasets, "image", f"E-VLA image-only baseline, trained on {text}", {**REPLAN, **CNN}
        ),
        PolicyPlan(
            f"overlay_{short}", datasets, "overlay", f"E-VLA parameter-free event overlay, trained on {text}", REPLAN
        ),
        *_adapter_stages(f"adapter_{short}", datasets, f"image_only_{short}", text),
    )


POLICIES += tuple(plan for task in TASK_MIXES for plan in _task_policies(task))


def _multitask_policy() -> PolicyPlan:
    """Image only for Sorting and Stacking at once, one policy conditioned on the instruction
    (``EvlaConfig.tasks``: a learned vector per instruction), trained on both tasks' mixes for
    as many steps as the two per-task image-only policies together: the paper fine-tunes one
    multi-task policy (Sec. 4.1, "the same multi-task, multi-illumination dataset"), the sim
    one per task; the ``sorting`` and ``stacking`` sweeps score both at equal training cost."""
    instructions = []
    for short, _, _ in TASK_MIXES.values():
        instruction = load_task_spec(f"{short}.json").instruction
        if "{" in instruction:  # a colour placeholder: one instruction per colour, not one per task
            raise ValueError(f"the {short} instruction {instruction!r} varies by episode; list each variant")
        instructions.append(instruction)
    datasets = tuple(f"{short}-{mix}" for short, _, _ in TASK_MIXES.values() for mix in ("200lux", "100-40lux"))
    tasks = " and ".join(label for _, label, _ in TASK_MIXES.values())
    return PolicyPlan(
        MULTITASK,
        datasets,
        "image",
        f"E-VLA image-only baseline of {tasks} in one policy conditioned on the instruction, trained on both "
        "tasks' mixes (200, 100, 75 and 40 lux) for the steps of the two per-task policies together",
        {**REPLAN, **CNN, "tasks": instructions},
        steps=4000 * len(TASK_MIXES),
    )


POLICIES += (_multitask_policy(),)


@dataclass(frozen=True)
class Study:
    """The datasets, policies and evaluations of one study, each looked up by name."""

    datasets: tuple[DatasetPlan, ...]
    policies: tuple[PolicyPlan, ...]
    evaluations: tuple[EvaluationPlan, ...]

    def dataset(self, name: str) -> DatasetPlan:
        return _by_name(self.datasets, name, "dataset")

    def policy(self, name: str) -> PolicyPlan:
        return _by_name(self.policies, name, "policy")

    def evaluation(self, name: str) -> EvaluationPlan:
        return _by_name(self.evaluations, name, "evaluation")

    def __post_init__(self):
        policies = [p.name for p in self.policies]
        for plan in self.policies:
            if plan.init_from is not None and plan.init_from not in policies[: policies.index(plan.name)]:
                raise ValueError(
                    f"policy {plan.name}: init_from {plan.init_from!r} must name a policy listed before it"
                )
        for data in self.datasets:
            if data.dagger_policy is None:
                continue
            if data.dagger_policy not in policies:
                raise ValueError(
                    f"dataset {data.name}: dagger_policy {data.dagger_policy!r} is no policy of the study; "
                    f"its policies: {', '.join(policies)}"
                )
            if self._needs(data.dagger_policy, data.name):
                raise ValueError(
                    f"dataset {data.name}: its dagger_policy {data.dagger_policy!r} trains on it (directly or "
                    "through the data or the warm start it trains on): a policy cannot drive its own data"
                )

    def _needs(self, policy: str, dataset: str, seen: frozenset = frozenset()) -> bool:
        """Whether training ``policy`` needs ``dataset`` recorded: among its datasets, or needed
        by the DAgger policy of one of them, or by the policy it starts from (``seen``: the
        policies on the way here, so that a cycle elsewhere ends the search)."""
        if policy in seen:
            return False
        plan, seen = self.policy(policy), seen | {policy}
        for name in plan.datasets:
            driver = self.dataset(name).dagger_policy
            if name == dataset or (driver is not None and self._needs(driver, dataset, seen)):
                return True
        return plan.init_from is not None and self._needs(plan.init_from, dataset, seen)

    def intermediate(self, policy: str) -> bool:
        """Whether ``policy`` is only a stage on the way to others: another policy starts from
        it (``init_from``), and no evaluation scores it and no dataset's DAgger round is driven
        by it. The pipeline keeps such a stage out of ``policies/`` (it is not committed) and
        trains it only while a policy that starts from it must be trained."""
        return (
            any(p.init_from == policy for p in self.policies)
            and not any(policy in e.policies for e in self.evaluations)
            and not any(d.dagger_policy == policy for d in self.datasets)
        )

    @property
    def names(self) -> set[str]:
        return {p.name for p in (*self.datasets, *self.policies, *self.evaluations)}


def _by_name(items, name: str, what: str):
    for item in items:
        if item.name == name:
            return item
    raise ValueError(f"unknown {what} {name!r}; the study's: {', '.join(i.name for i in items)}")


PAPER_STUDY = Study(DATASETS, POLICIES, EVALUATIONS)
