"""The training cache's dark frames: the adapter's image dropout seen as the sensor would see it.

The adapter's image dropout replaces a sample's APS frame by what the sensor
would show of the same scene in the dark. For each frame, the full-resolution decoded APS frame
(before resizing) is re-simulated by :func:`evla_sim.sensors.relight.relight_aps_frame` at a lux
drawn uniformly from ``config.dark_dropout_lux`` (one generator per dataset and episode, seeded
with :data:`DARK_FRAME_SEED`, the dataset's position and the episode index: a rebuild gives the
same frames), from the episode's recorded lux (the journal ``meta/evla_sim/episodes.jsonl``;
lux is per episode, not per frame) through the dataset's camera (``recording.json``'s
``sensor``: colour filter, APS settings, device seed), then passed through the same
:func:`~evla_sim.policies.evla.processor_evla.observation_to_model_frames` as the lit frame. The
cache never brightens: where the drawn lux is at or above the episode's, the dark frame is the
lit frame itself. A dataset without a simulated sensor (a real recording) gets all-zero dark
frames, the policy's fallback (manifest: each ``datasets`` entry's ``dark_frames``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evla_sim.data.commit import STATE_DIR
from evla_sim.data.integrity import DatasetError
from evla_sim.events.spec import EventFrameBuilder
from evla_sim.policies.evla.configuration_evla import EVENT_FRAME_KEY, IMAGE_KEY, OVERLAY_KEY, EvlaConfig
from evla_sim.policies.evla.processor_evla import observation_to_model_frames
from evla_sim.records import ResultsFile
from evla_sim.sensors import ApsConfig, Davis346Config, DvsConfig
from evla_sim.sensors.relight import relight_aps_frame
from evla_sim.sensors.relight_events import extra_noise_rate_hz, noise_events

DARK_FRAME_SEED = 346
"""Seeds the dark frames' lux draws and sensor noise (module docstring), with each dataset's
position and episode index; part of the cache key."""


def dark_frame_settings(config: EvlaConfig) -> dict | None:
    """What the dark frames depend on (None: the config's training uses none: an adapter with
    ``image_dropout=0``, an overlay with ``overlay_image_dropout=0``, another fusion)."""
    if config.fusion == "overlay" and config.overlay_image_dropout > 0:  # the events over the dark frame
        return {"lux": list(config.dark_dropout_lux), "seed": DARK_FRAME_SEED, "overlay": True}
    if config.fusion != "adapter" or config.image_dropout <= 0:
        return None
    settings = {"lux": list(config.dark_dropout_lux), "seed": DARK_FRAME_SEED}
    if config.dark_events:  # only when set, so that the caches without dark events keep their keys
        settings["events"] = True
    return settings


def channels_first(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (3, H, W), the cache's (and the model's) layout."""
    return frame.transpose(2, 0, 1)


def dark_frame_source(root: Path, recording: dict) -> tuple[Davis346Config | None, dict[int, float], str | None]:
    """(camera, lux by episode index, why not) for relighting a dataset's frames: the simulated
    camera of ``recording.json``'s ``sensor`` and each saved episode's lux from the journal
    (``meta/evla_sim/episodes.jsonl``). A dataset without a simulated sensor (a real recording:
    its ``sensor`` has no APS settings) gives (None, {}, the reason). DatasetError for a
    malformed sensor entry."""
    sensor = recording.get("sensor")
    if not isinstance(sensor, dict) or "aps" not in sensor:
        return None, {}, "no simulated sensor in recording.json (a real recording?): black frames"
    try:
        camera = Davis346Config(
            **{k: v for k, v in sensor.items() if k not in ("aps", "dvs")},
            aps=ApsConfig(**sensor["aps"]),
            dvs=DvsConfig(**sensor.get("dvs", {})),
        )
    except (TypeError, ValueError) as err:
        raise DatasetError(
            f"dataset {str(root)!r}: recording.json's sensor {sensor!r} is not a camera: {err}"
        ) from None
    journal = ResultsFile(Path(root) / STATE_DIR / "episodes.jsonl").load()
    lux = {int(r["episode_index"]): float(r["lux"]) for r in journal.values() if r["status"] == "ok" and "lux" in r}
    return camera, lux, None


class DarkFrames:
    """Writes the dark frames of one dataset into the cache's ``out`` array (module docstring,
    "Dark frames"): relit by :func:`~evla_sim.sensors.relight.relight_aps_frame` where the
    dataset has a simulated ``camera``, all-zero (``reason``) where it has none."""

    def __init__(
        self,
        out: np.ndarray,
        config: EvlaConfig,
        camera: Davis346Config | None,
        lux_by_episode: dict[int, float],
        reason: str | None,
        position: int,
    ):
        self.out, self.config, self.camera = out, config, camera
        self.lux_by_episode, self.reason, self.position = lux_by_episode, reason, position
        self.low_lux, self.high_lux = config.dark_dropout_lux
        self.drawn_lux: list[float] = []  # the lux of each written frame (never above its episode's)

    def episode_rng(self, episode: int) -> np.random.Generator:
        """The episode's generator (lux draws, then sensor noise, frame by frame)."""
        return np.random.default_rng([DARK_FRAME_SEED, self.position, episode])

    def source_lux(self, episode: int) -> float:
        if episode not in self.lux_by_episode:
            raise DatasetError(
                f"episode {episode} has no lux in the dataset's journal (meta/evla_sim/episodes.jsonl): "
                f"its dark frames cannot be relit"
            )
        return self.lux_by_episode[episode]

    def write(self, row: int, obs: dict, episode: int, rng: np.random.Generator, paint=None) -> None:
        """The dark twin of ``obs`` (the frame's model observation, full-resolution ``image``)
        at cache row ``row``: its APS frame relit, or for overlay fusion ``paint(relit frame)``,
        the window's events painted over it (``EventFrameBuilder.overlay`` at the row's time);
        a dataset without a simulated camera gets an all-zero frame."""
        if self.camera is None:
            self.out[row] = 0
            return
        lux = float(rng.uniform(self.low_lux, self.high_lux))
        source = self.source_lux(episode)
        image = obs["image"]
        if lux < source:  # the cache never brightens: at or above the episode's lux the frame stays
            image = relight_aps_frame(np.ascontiguousarray(image), source, lux, rng, self.camera)
        self.drawn_lux.append(min(lux, source))
        dark = {**obs, "image": image}
        key = IMAGE_KEY
        if paint is not None:
            dark["overlay"], key = paint(image), OVERLAY_KEY
        self.out[row] = channels_first(observation_to_model_frames(dark, self.config)[key])

    @property
    def last_lux(self) -> float | None:
        """The lux of the frame written last (None: no frame yet, or black frames)."""
        return self.drawn_lux[-1] if self.drawn_lux else None

    def describe(self) -> dict:
        """The manifest entry: how this dataset's dark frames were made."""
        if self.camera is None:
            return {"source": "black", "reason": self.reason}
        drawn = np.asarray(self.drawn_lux, np.float64)
        return {
            "source": "relit",
            "bayer": self.camera.bayer,
            "episode_lux": sorted(set(self.lux_by_episode.values())),
            "mean_lux": round(float(drawn.mean()), 3) if drawn.size else None,
        }


class DarkEvents:
    """Writes the dark event frames of one dataset into the cache's ``out`` array (module
    docstring, "Dark events"), each at the lux of the same row's dark frame
    (:attr:`DarkFrames.last_lux`), for the event window of ``builder``."""

    def __init__(self, out: np.ndarray, config: EvlaConfig, camera: Davis346Config | None, position: int):
        self.out, self.config, self.camera, self.position = out, config, camera, position
        self.added: list[int] = []

    def episode_rng(self, episode: int) -> np.random.Generator:
        """The episode's generator of noise events (a stream apart from the dark frames')."""
        return np.random.default_rng([DARK_FRAME_SEED, self.position, episode, 1])

    def write(
        self,
        row: int,
        obs: dict,
        builder: EventFrameBuilder,
        t_us: int,
        episode_start_us: int,
        source_lux: float,
        lux: float | None,
        rng: np.random.Generator,
    ) -> None:
        """The dark twin of ``obs``'s event frame (``obs["event_frame"]``, built by ``builder``
        at ``t_us``; ``obs["image"]``: the lit full-resolution APS frame) at cache row ``row``:
        with the extra shot noise of ``lux`` over ``source_lux`` (the episode's) since
        ``episode_start_us`` (the sensor's first frame), the recorded frame itself where ``lux``
        is None (no simulated camera) or not below ``source_lux``."""
        frame = obs["event_frame"]
        if self.camera is not None and lux is not None and lux < source_lux:
            rate = extra_noise_rate_hz(np.ascontiguousarray(obs["image"]), source_lux, lux, self.camera)
            window = builder.spec
            if window.window == "recent_count":
                extra = noise_events(rate, episode_start_us, t_us, rng, max_events=window.window_size)
            else:
                start = max(episode_start_us, t_us - window.window_size)
                extra = noise_events(rate, start, t_us, rng)
            frame = builder.frame_with(extra, t_us)
            self.added.append(int(extra.size))
        model = observation_to_model_frames({**obs, "event_frame": frame}, self.config)
        self.out[row] = channels_first(model[EVENT_FRAME_KEY])

    def describe(self) -> dict:
        """The manifest entry: how this dataset's dark event frames were made."""
        if self.camera is None:
            return {"source": "recorded", "reason": "no simulated sensor: the recorded event frames"}
        added = np.asarray(self.added, np.float64)
        return {
            "source": "relit shot noise",
            "mean_noise_events_drawn": round(float(added.mean()), 1) if added.size else 0.0,
        }
