"""The paper's tables as the study's evaluations, each defined once, in one place: the preset it
runs (its columns and rows), the sweep that scores it (policies, configurations, seeds, episode
cut) and the paper's numbers it is compared with (title, levels, success % per method, and the
pairs of methods its claims rest on). :func:`get_preset` looks up these presets and the general
ones of :mod:`evla_sim.bench.sweeps.presets` (``evla-bench run --preset NAME``).

:mod:`evla_sim.bench.paper.paper_comparison` puts the sim's results beside the paper's,
:mod:`evla_sim.bench.paper.significance` tests the pairs, and
:mod:`evla_sim.bench.paper.pipeline` runs the sweeps; :mod:`evla_sim.bench.paper.evaluation_plan`
says what a table and an evaluation are. Paper: "E-VLA: Event-Augmented Vision-Language-Action
Model for Dark and Blurred Scenes", Pick-Place, 20 real trials per cell.
"""

from __future__ import annotations

from evla_sim.bench.paper.evaluation_plan import (  # noqa: F401  (re-exported: the study's vocabulary)
    PICK_PLACE,
    SORTING,
    STACKING,
    UNITS,
    EvaluationPlan,
    PaperTable,
    condition_level,
    mildest_first,
)
from evla_sim.bench.sweeps.presets import (
    GENERAL_PRESETS,
    Condition,
    Preset,
    Variant,
    blur_conditions,
    lux_conditions,
)
from evla_sim.envs import STUDY_EPISODE_STEPS
from evla_sim.sensors import ApsConfig, DvsConfig

_TAB1_LUX = (75, 40, 35, 30, 25, 20)
_BLUR_MS = (100, 200, 300, 400, 500, 1000)

LOWLIGHT = Preset("lowlight", "paper Tab. 1: 75 .. 20 lux", lux_conditions(*_TAB1_LUX))
OOD = Preset(
    "ood",
    "paper Tab. 2: the training illuminance (200 lux) and unseen ones",
    (Condition("200 lux (train)", 200.0),) + lux_conditions(100, 75, 40, 30, 20),
)
BLUR = Preset(
    "blur",
    "paper Tab. 3: exposure 100-1000 ms, lux lowered to keep 200 lux x 10 ms of light",
    blur_conditions(*_BLUR_MS),
    tasks=("EVLA/PickPlace-v0", "EVLA/Sorting-v0"),
)
EXTREME = Preset("extreme", "paper Tab. S1: 15 .. 2 lux", lux_conditions(15, 10, 8, 6, 4, 2))
WINDOWS = Preset(
    "windows",
    "paper Tab. 4: fixed-duration vs recent-count event windows",
    lux_conditions(*_TAB1_LUX),
    variants=tuple(
        [Variant(f"{ms} ms window", {"window": "fixed_duration", "window_size": ms * 1000}) for ms in (5, 20, 40)]
        + [Variant(f"{n} events", {"window": "recent_count", "window_size": n}) for n in (500, 2000, 4000)]
    ),
)
REPRESENTATIONS = Preset(
    "representations",
    "paper Tab. S4: event representations",
    lux_conditions(75, 40, 30, 20),
    variants=tuple(
        Variant(name.replace("_", " "), {"representation": name})
        for name in ("voxel_grid", "time_surface", "polarity_sum", "count")
    ),
)
"""Tab. S4 as variants: one policy reading each representation (``evla-bench run --preset
representations``); the study's ``representations`` evaluation scores one adapter trained per
representation instead, as the paper did, in the ``lowlight`` preset."""
_ADAPTER_TAB1 = (100, 100, 95, 90, 90, 90)
_MIX_PAIRS = (("adapter", "image_only"), ("overlay", "image_only"), ("adapter", "overlay"))


def _sensor_variants() -> tuple[Variant, ...]:
    """The camera constants the study's conclusions could hang on, each moved one way and the
    other from its default (:class:`~evla_sim.sensors.DvsConfig`, :class:`~evla_sim.sensors.ApsConfig`):
    the DVS contrast threshold x0.8 / x1.2 (ON and OFF), its shot-noise rate x0.5 / x2, and the
    APS black level -50 % / +50 % (where black clipping sets in)."""
    dvs, aps = DvsConfig(), ApsConfig()
    out = []
    for factor in (0.8, 1.2):
        fields = {
            "threshold_on": round(dvs.threshold_on * factor, 6),
            "threshold_off": round(dvs.threshold_off * factor, 6),
        }
        out.append(Variant(f"DVS threshold x{factor:g}", sensor={"dvs": fields}))
    for factor in (0.5, 2.0):
        fields = {"shot_noise_hz_at_1lux": round(dvs.shot_noise_hz_at_1lux * factor, 6)}
        out.append(Variant(f"DVS shot noise x{factor:g}", sensor={"dvs": fields}))
    for change in (-50, 50):
        level = aps.black_level_dn * (1 + change / 100)
        out.append(Variant(f"APS black level {change:+d} %", sensor={"aps": {"black_level_dn": level}}))
    return tuple(out)


SENSITIVITY = Preset(
    "sensitivity",
    "the conclusions under other sensor constants (evaluation only, no retraining): DVS threshold "
    "x0.8 / x1.2, DVS shot noise x0.5 / x2, APS black level -/+50 %, at 40 and 20 lux",
    lux_conditions(40, 20),
    variants=_sensor_variants(),
)
"""Each row a sensor variant; the default sensor's row at these levels is ``lowlight``'s."""


def _task_pairs(short: str) -> tuple[tuple[str, str], ...]:
    """The paper's pairs for the policies of one task (``image_only_<short>`` ...)."""
    return tuple((f"{a}_{short}", f"{b}_{short}") for a, b in _MIX_PAIRS)


def _task_rows(short: str, image, overlay, adapter, expert: bool = True) -> dict:
    """A table's rows for the policies of one task, with the paper's success % per level."""
    rows = {
        f"image_only_{short}": ("Image only", image),
        f"overlay_{short}": ("Overlay", overlay),
        f"adapter_{short}": ("Event adapter", adapter),
    }
    if expert:
        rows["scripted_expert"] = ("(scripted expert: no paper row)", None)
    return rows


MULTITASK = "image_only_multitask"
"""The one image-only policy of Sorting and Stacking, conditioned on the instruction (the
study's plan of it: :mod:`evla_sim.bench.paper.study`); each task's sweep scores it beside that
task's own image-only policy, trained for half its steps."""


def _task_lowlight(task: str, short: str, label: str, image, overlay, adapter) -> EvaluationPlan:
    """Tab. S5's half for one task: its own policies in its own preset ``short`` at 75 .. 20 lux,
    and the multi-task image-only policy beside its own (:data:`MULTITASK`)."""
    rows = _task_rows(short, image, overlay, adapter)
    rows[MULTITASK] = ("Image only, one policy of both tasks (not in the paper's table)", None)
    return EvaluationPlan(
        short,
        Preset(short, f"paper Tab. S5: {label}, 75 .. 20 lux", lux_conditions(*_TAB1_LUX), tasks=(task,)),
        (f"image_only_{short}", f"overlay_{short}", f"adapter_{short}", MULTITASK, "scripted_expert"),
        max_episode_steps=STUDY_EPISODE_STEPS[task],
        paper=PaperTable(
            f"Tab. S5: {label} in low light (trained on 200/100/75/40 lux)",
            _TAB1_LUX,
            rows,
            comparisons=(*_task_pairs(short), (MULTITASK, f"image_only_{short}")),
        ),
    )


EVALUATIONS: tuple[EvaluationPlan, ...] = (
    EvaluationPlan(
        "lowlight",
        LOWLIGHT,
        ("image_only", "image_augment", "image_enhance", "overlay", "adapter", "scripted_expert"),
        paper=PaperTable(
            "Tab. 1: low light (trained on 200/100/75/40 lux)",
            _TAB1_LUX,
            {
                "image_only": ("Image only", (100, 80, 70, 35, 0, 0)),
                "image_augment": ("Image augmentation (appendix)", (100, 82.5, 75, 40, 12.5, 0)),
                "image_enhance": ("Image + RetinexNet", (100, 100, 85, 80, 25, 10)),
                "overlay": ("Overlay", (100, 100, 85, 75, 65, 60)),
                "adapter": ("Event adapter", _ADAPTER_TAB1),
                "scripted_expert": ("(scripted expert: no paper row)", None),
            },
            comparisons=_MIX_PAIRS,
        ),
    ),
    EvaluationPlan(
        "ood",
        OOD,
        ("image_only_200lux", "overlay_200lux", "adapter_200lux", "scripted_expert"),
        paper=PaperTable(
            "Tab. 2: out of distribution (trained on 200 lux only)",
            (200, 100, 75, 40, 30, 20),
            {
                "image_only_200lux": ("Image only", (None, 100, 65, 30, 0, 0)),
                "overlay_200lux": ("Overlay", (None, 100, 95, 55, 10, 10)),
                "adapter_200lux": ("Event adapter", (None, 100, 85, 75, 70, 45)),
                "scripted_expert": ("(scripted expert: no paper row)", None),
            },
            comparisons=(
                ("adapter_200lux", "image_only_200lux"),
                ("overlay_200lux", "image_only_200lux"),
                ("adapter_200lux", "overlay_200lux"),
            ),
        ),
    ),
    # Tab. 3: the mix policies (trained without blur) under exposures of 100-1000 ms, the light
    # lowered to keep 200 lux x 10 ms (the ``blur`` preset); the paper's Pick-Place columns (its
    # Sorting columns need Sorting policies, which the study does not train yet). No expert row:
    # it reads the physics state only, which the exposure does not change.
    EvaluationPlan(
        "blur",
        BLUR,
        ("image_only", "overlay", "adapter"),
        tasks=(PICK_PLACE,),
        paper=PaperTable(
            "Tab. 3: motion blur (exposure 100-1000 ms at 200 lux x 10 ms of light; trained without blur)",
            _BLUR_MS,
            {
                "image_only": ("Image only", (100, 85, 40, 30, 15, 0)),
                "overlay": ("Overlay", (100, 100, 90, 60, 60, 20)),
                "adapter": ("Event adapter", (100, 100, 85, 85, 50, 25)),
            },
            comparisons=_MIX_PAIRS,
            unit="ms",
        ),
    ),
    # Tab. 3's Sorting columns: the Sorting policies (trained without blur) in the same sweep.
    EvaluationPlan(
        "blur_sorting",
        BLUR,
        ("image_only_sorting", "overlay_sorting", "adapter_sorting"),
        tasks=(SORTING,),
        max_episode_steps=STUDY_EPISODE_STEPS[SORTING],
        paper=PaperTable(
            "Tab. 3: motion blur, Sorting (exposure 100-1000 ms at 200 lux x 10 ms of light; trained without blur)",
            _BLUR_MS,
            _task_rows(
                "sorting",
                (77.5, 75, 52.5, 32.5, 20, 5),
                (95, 95, 72.5, 70, 55, 32.5),
                (95, 85, 85, 72.5, 45, 32.5),
                expert=False,
            ),
            comparisons=_task_pairs("sorting"),
            unit="ms",
        ),
    ),
    _task_lowlight(
        SORTING,
        "sorting",
        "Sorting",
        (100, 85, 62.5, 30, 0, 0),
        (95, 80, 72.5, 70, 67.5, 50),
        (97.5, 85, 82.5, 82.5, 80, 70),
    ),
    _task_lowlight(
        STACKING,
        "stacking",
        "Stacking",
        (60, 45, 35, 15, 0, 0),
        (55, 60, 45, 40, 35, 30),
        (60, 55, 50, 55, 45, 40),
    ),
    EvaluationPlan(
        "extreme",
        EXTREME,
        ("overlay", "adapter", "scripted_expert"),
        paper=PaperTable(
            "Tab. S1: below 20 lux",
            (15, 10, 8, 6, 4, 2),
            {
                "overlay": ("Overlay (not in the paper's table)", None),
                "adapter": ("Event adapter", (95, 85, 90, 85, 80, 35)),
                "scripted_expert": ("(scripted expert: no paper row)", None),
            },
        ),
    ),
    # Tab. 4 as the paper ran it: one adapter trained per event window, each reading its own (the
    # ``windows`` preset instead changes the window a single policy reads). The 2000-event row is
    # ``adapter``, already scored at these levels by ``lowlight``.
    EvaluationPlan(
        "windows",
        LOWLIGHT,
        ("adapter_window500", "adapter_window4000", "adapter_window20ms"),
        paper=PaperTable(
            "Tab. 4: event windows (one adapter trained per window)",
            _TAB1_LUX,
            {
                "adapter": ("2000 events", _ADAPTER_TAB1),
                "adapter_window500": ("500 events", (100, 100, 60, 50, 50, 45)),
                "adapter_window4000": ("4000 events", (100, 100, 85, 85, 75, 70)),
                "adapter_window20ms": ("20 ms", (100, 85, 85, 80, 75, 70)),
            },
            rows_from={"adapter": "lowlight"},
            comparisons=tuple((f"adapter_{w}", "adapter") for w in ("window500", "window4000", "window20ms")),
            pooled=True,
        ),
    ),
    # Not a paper table: do Tab. 1's conclusions (the adapter against image only at 40 and 20
    # lux) hold when the sensor's constants move? The default sensor's episodes are lowlight's.
    EvaluationPlan(
        "sensitivity",
        SENSITIVITY,
        ("image_only", "adapter"),
        paper=PaperTable(
            "The conclusions under other sensor constants (no paper table; the default sensor is Tab. 1's)",
            (40, 20),
            {
                **{
                    policy: (f"{label}, the default sensor (Tab. 1's episodes)", None)
                    for policy, label in (("image_only", "Image only"), ("adapter", "Event adapter"))
                },
                **{
                    f"{policy} / {variant.label}": (f"{label}, {variant.label} (no paper row)", None)
                    for policy, label in (("image_only", "Image only"), ("adapter", "Event adapter"))
                    for variant in SENSITIVITY.variants
                },
            },
            rows_from={"image_only": "lowlight", "adapter": "lowlight"},
            comparisons=(("adapter", "image_only"),),
        ),
    ),
    # Tab. S4 as the paper ran it: one adapter trained per representation, each reading its own
    # (the ``representations`` preset instead changes the frame a single policy reads). The count
    # row is ``adapter``, already scored at these levels by ``lowlight``.
    EvaluationPlan(
        "representations",
        LOWLIGHT,
        ("adapter_polarity_sum", "adapter_time_surface", "adapter_voxel_grid"),
        paper=PaperTable(
            "Tab. S4: event representations (one adapter trained per representation)",
            _TAB1_LUX,
            {
                "adapter_voxel_grid": ("Voxel grid", (90, 80, 85, 80, 60, 35)),
                "adapter_time_surface": ("Time surface", (95, 85, 80, 80, 75, 80)),
                "adapter_polarity_sum": ("Accu. Sum", (90, 85, 80, 80, 75, 65)),
                "adapter": ("Accu. Count", _ADAPTER_TAB1),
            },
            rows_from={"adapter": "lowlight"},
            comparisons=tuple((f"adapter_{r}", "adapter") for r in ("polarity_sum", "time_surface", "voxel_grid")),
            pooled=True,
        ),
    ),
)


PRESETS: dict[str, Preset] = {
    **GENERAL_PRESETS,
    **{p.name: p for p in (LOWLIGHT, EXTREME, BLUR, OOD, WINDOWS, REPRESENTATIONS)},
    **{plan.preset.name: plan.preset for plan in EVALUATIONS},
}
"""Every preset ``evla-bench run --preset`` takes: the general ones and the paper tables'."""


def get_preset(name: str) -> Preset:
    """The preset named ``name`` (:data:`PRESETS`); ValueError listing the known ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    return PRESETS[name]


def _check_presets() -> None:
    """Two presets of one name must be one preset (a table's plans share it, never redefine it)."""
    seen: dict[str, Preset] = {}
    for preset in (*GENERAL_PRESETS.values(), *(plan.preset for plan in EVALUATIONS)):
        if seen.setdefault(preset.name, preset) != preset:
            raise ValueError(f"two different presets are named {preset.name!r}")


_check_presets()
