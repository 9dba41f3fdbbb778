"""EvlaPolicy: the small, CPU-trainable E-VLA policy family as a LeRobot ``PreTrainedPolicy``.

Layout and API follow LeRobot 0.6.1's ACT (``lerobot/policies/act/modeling_act.py``):
``forward(batch) -> (loss, info)`` for training, ``predict_action_chunk(batch)`` and
``select_action(batch)`` (an action queue refilled only when empty) for acting, ``reset()`` at
each episode start, ``save_pretrained`` / ``from_pretrained`` from ``PreTrainedPolicy``. The
batch is the pre-processor's output: images (B, 3, H, W) float in [0, 1] under
``config.image_keys``, ``observation.state`` (B, 6) normalised, and for training ``action``
(B, chunk_size, 6) normalised (plus optional ``action_is_pad`` (B, chunk_size) bool).

The model (:class:`EvlaModel`): the encoder (``config.encoder``: the ViT of :mod:`.encoder` or the
CNN of :mod:`.cnn_encoder`) on the fusion mode's image input(s) -> feature vector (B,
feature_dim: a flattened spatial readout by default); concatenated with the normalised state -> an MLP head
-> chunk_size x 6 normalised actions; L1 loss (as ACT's, over non-padded steps). With
``config.motion_steps`` k > 0 the state input is the pair (B, 2, 6) [t - k, t] and the head also
reads the motion, state[t] - state[t - k], through a zero-initialised linear map added to its
first layer (:class:`EvlaModel`). With ``config.tasks`` the batch also carries ``task``, the
instruction (one string, or a list of B as LeRobot's collation gives), and the head adds that
instruction's learned vector (zero-initialised) to its first layer the same way.

Fusion modes (``config.fusion``; paper Sec. 3.4):

* ``image``: the APS frame.
* ``overlay``: the overlay image I^o of Eqs. 4-5 (each pixel with an event in the window takes the
  colour c(p) of its latest event's polarity, the others keep the APS frame), built from the raw
  events by ``EventFrameBuilder.overlay`` before the model; the model is the image-only one, so
  overlay fusion adds no parameter. With ``overlay_image_dropout`` a sample's overlay is, with
  that probability, the same events over its dark frame (the training cache's relit twin).
* ``adapter``: Eq. 6, the APS frame and the event frame through the encoder with its event
  branch (:class:`.encoder.EvlaEncoder` or :class:`.cnn_encoder.CnnEncoder`). While training, each sample's APS frame is replaced by a dark frame
  with probability ``image_dropout``: the batch's ``observation.images.wrist_dark``
  (:data:`~.configuration_evla.DARK_IMAGE_KEY`) where it carries one, the training cache's
  re-simulation of the same frame at 2-25 lux (``dark_dropout_lux``;
  :func:`evla_sim.sensors.relight.relight_aps_frame`), else an all-zero (black) frame (an old
  cache, LeRobot's own trainer); with ``dark_events``, the sample's event frame too, by the
  cache's event frame at that lux (``observation.images.wrist_events_dark``: the recorded events
  plus the DVS's extra shot noise there, :mod:`evla_sim.sensors.relight_events`). Whole-sample, and the *frame* rather than its tokens: the
  relit frame is what the sensor's APS frame at very low light looks like at test time (dark,
  noisy, mostly black-clipped, not exactly zero), so the encoder learns to lean on the events in
  the very input state it will meet; zeroing the tokens after the patch embedding would create a
  token distribution (no patch bias, no position embedding) that never occurs at test time.
* ``events``: the event frame through the image-only encoder (a diagnostic).
"""

from __future__ import annotations

from collections import deque

import torch
import torch.nn.functional as F
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from evla_sim.policies.evla.augment import augment_images, random_shift
from evla_sim.policies.evla.cnn_encoder import CnnEncoder
from evla_sim.policies.evla.config_checks import task_indices
from evla_sim.policies.evla.configuration_evla import (
    ACTION_DIM,
    ACTION_KEY,
    DARK_EVENTS_KEY,
    DARK_IMAGE_KEY,
    EVENT_FRAME_KEY,
    IMAGE_KEY,
    STATE_DIM,
    STATE_KEY,
    EvlaConfig,
)
from evla_sim.policies.evla.encoder import EvlaEncoder
from evla_sim.policies.evla.model_batch import check_batch, current_frames, replace_samples


def build_encoder(config: EvlaConfig) -> nn.Module:
    """The configured encoder family (``config.encoder``): :class:`.encoder.EvlaEncoder` (ViT)
    or :class:`.cnn_encoder.CnnEncoder`, with the event branch for ``fusion="adapter"``."""
    adapter = config.fusion == "adapter"
    return CnnEncoder(config, adapter) if config.encoder == "cnn" else EvlaEncoder(config, adapter)


class EvlaModel(nn.Module):
    """Encoder + action head (module docstring); ``forward`` returns (B, chunk_size, 6)."""

    def __init__(self, config: EvlaConfig):
        super().__init__()
        self.config = config
        self.encoder = build_encoder(config)
        d, h = self.encoder.feature_dim, config.head_hidden_dim
        self.head = nn.Sequential(
            nn.Linear(d + STATE_DIM, h),
            nn.GELU(),
            nn.Linear(h, h),
            nn.GELU(),
            nn.Linear(h, config.chunk_size * ACTION_DIM),
        )
        # The motion input: state[t] - state[t - k] into the head's first layer, zero at start.
        self.motion = None
        if config.motion_steps:
            self.motion = nn.Linear(STATE_DIM, h, bias=False)
            nn.init.zeros_(self.motion.weight)
        # The instruction: one learned vector per task into the head's first layer, zero at start.
        self.task_embedding = None
        if config.tasks:
            self.task_embedding = nn.Embedding(len(config.tasks), h)
            nn.init.zeros_(self.task_embedding.weight)

    def features(
        self,
        batch: dict[str, Tensor],
        drop_image: Tensor | None = None,
        drop_events: Tensor | None = None,
        fusion_energy: bool = False,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """The visual feature (B, encoder.feature_dim). ``drop_image``: (B,) bool: adapter
        samples whose APS frame is replaced by their dark frame (``batch[DARK_IMAGE_KEY]``, the
        shape of the APS input) or, where the batch has none, by a black (all-zero) frame, and
        overlay samples whose overlay is replaced by its dark twin (``batch[DARK_IMAGE_KEY]``, the
        same events over the dark frame; required); the adapter's
        event frame then by their dark event frame where the batch has one
        (``batch[DARK_EVENTS_KEY]``, ``dark_events``), else it stays. ``drop_events``: (B,) bool,
        adapter only: samples whose event frame is replaced by an all-zero one (no events).
        ``fusion_energy`` (CNN adapter): also the (B,) relative energy of the fusion's event
        term (:meth:`CnnEncoder.forward`)."""
        keys = self.config.image_keys
        first = batch[keys[0]]
        events = batch[EVENT_FRAME_KEY] if self.config.fusion == "adapter" else None
        if drop_image is not None and bool(drop_image.any()):
            dark = batch.get(DARK_IMAGE_KEY)
            if dark is None and self.config.fusion == "overlay":  # a black frame would drop the events too
                raise ValueError(
                    f"overlay_image_dropout needs the batch's {DARK_IMAGE_KEY!r} (the events over each frame's dark "
                    "twin), which evla-train's cache gives and LeRobot's own trainer does not"
                )
            first = replace_samples(
                first, torch.zeros_like(first) if dark is None else dark, drop_image, keys[0], DARK_IMAGE_KEY
            )
            if events is not None and batch.get(DARK_EVENTS_KEY) is not None:
                events = replace_samples(events, batch[DARK_EVENTS_KEY], drop_image, EVENT_FRAME_KEY, DARK_EVENTS_KEY)
        if events is not None and drop_events is not None and bool(drop_events.any()):
            events = replace_samples(events, torch.zeros_like(events), drop_events, EVENT_FRAME_KEY, "no events")
        if fusion_energy:
            return self.encoder(first, events, fusion_energy=True)
        return self.encoder(first, events)

    def forward(
        self,
        batch: dict[str, Tensor],
        drop_image: Tensor | None = None,
        drop_events: Tensor | None = None,
        fusion_energy: bool = False,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """(B, chunk_size, 6) normalised actions; with ``fusion_energy`` also the (B,) relative
        energy of the fusion's event term (:meth:`features`)."""
        feat = self.features(batch, drop_image, drop_events, fusion_energy)
        energy = None
        if fusion_energy:
            feat, energy = feat
        state = batch[STATE_KEY].to(feat.dtype)
        if self.motion is None and self.task_embedding is None:
            out = self.head(torch.cat([feat, state], dim=-1))
        else:
            now = state if self.motion is None else state[:, -1]  # with motion: (B, 2, 6) [t - k, t]
            hidden = self.head[0](torch.cat([feat, now], dim=-1))
            if self.motion is not None:
                hidden = hidden + self.motion(state[:, -1] - state[:, 0])
            if self.task_embedding is not None:
                index = task_indices(self.config.tasks, batch["task"], feat.shape[0])
                hidden = hidden + self.task_embedding(torch.as_tensor(index, device=feat.device))
            out = self.head[1:](hidden)
        out = out.view(-1, self.config.chunk_size, ACTION_DIM)
        return (out, energy) if fusion_energy else out


class EvlaPolicy(PreTrainedPolicy):
    """The E-VLA policy family (module docstring); ``config``: an :class:`EvlaConfig`."""

    config_class = EvlaConfig
    name = "evla"

    def __init__(self, config: EvlaConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        self.model = EvlaModel(config)
        if config.train_stage != "joint":
            trainable = self._stage_parameters(config.train_stage)
            for p in self.parameters():
                p.requires_grad_(id(p) in trainable)
        self._generator = torch.Generator().manual_seed(config.seed)
        self.reset()

    def _stage_parameters(self, stage: str) -> set[int]:
        """ids of the parameters that train in the adapter's ``stage`` ("events": the event
        branch, the fusion and the motion input where there is one; "joint_frozen_image": all
        but the image encoder's own, so the readout and the action head too; see
        ``EvlaConfig.train_stage``)."""
        encoder = self.model.encoder
        adapter = {id(p) for _, p in encoder.adapter_named_parameters()}
        if self.model.motion is not None:  # new beside the image policy as well
            adapter |= {id(p) for p in self.model.motion.parameters()}
        if stage == "events":
            return adapter
        readout = {id(p) for p in encoder.readout.parameters()} if encoder.readout is not None else set()
        image_encoder = {id(p) for p in encoder.parameters()} - adapter - readout
        return {id(p) for p in self.parameters()} - image_encoder

    # --- LeRobot API ---------------------------------------------------------------------------
    def get_optim_params(self) -> list[nn.Parameter]:
        """The trainable parameters (in the adapter's ``"events"`` stage, only its event branch and fusion)."""
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self) -> None:
        """Empty the action queue (and the temporal ensemble, and the state history of the
        motion input); call at every episode start."""
        self._action_queue: deque[Tensor] = deque([], maxlen=self.config.n_action_steps)
        self._states: deque[Tensor] = deque([], maxlen=self.config.motion_steps + 1)
        coeff = self.config.temporal_ensemble_coeff
        self._ensembler = None if coeff is None else ACTTemporalEnsembler(coeff, self.config.chunk_size)

    def drop_queued_actions(self) -> None:
        """Empty the action queue only, so the next ``select_action`` predicts a chunk; the
        episode's state history (motion input) and temporal ensemble stay."""
        self._action_queue.clear()

    @property
    def queued_actions(self) -> int:
        """Actions left in the queue (0: the next ``select_action`` predicts a new chunk)."""
        return len(self._action_queue)

    def seed(self, seed: int) -> None:
        """Re-seed the policy's generator (image dropout, augmentation)."""
        self._generator.manual_seed(int(seed))

    def _ensure_eval(self) -> None:
        """Switch to eval mode unless already in it: ``eval()`` walks every submodule (~1.5 ms
        a call for the CNN adapter on one CPU thread), and ``select_action`` runs every control
        step."""
        if self.training:
            self.eval()

    @property
    def reads_state_every_step(self) -> bool:
        """Whether ``select_action`` needs the state at every step, also between chunks (the
        motion input's history); the images only when a chunk is predicted."""
        return bool(self.config.motion_steps)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, chunk_size, 6) normalised actions for a pre-processed batch (eval mode; with the
        motion input, its state is the pair (B, 2, 6) [t - k, t])."""
        self._ensure_eval()
        batch = current_frames(batch, self.config)
        check_batch(batch, self.config, with_action=False)
        return self.model(batch)

    def _with_state_history(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Motion input: record ``batch``'s state (B, 6) and give the batch the pair [t - k, t]
        from the kept history (at an episode's first steps the oldest kept state, its first:
        LeRobot's padding). A batch without the state (a queued step of a caller that passes
        nothing) records nothing."""
        state = batch.get(STATE_KEY)
        if not isinstance(state, Tensor):
            return batch
        if state.ndim == 3:  # the history already given (LeRobot's dataset with delta indices)
            return batch
        self._states.append(state)
        batch = dict(batch)
        batch[STATE_KEY] = torch.stack([self._states[0], self._states[-1]], dim=1)
        return batch

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, 6): the next action; a new chunk is predicted only when the queue is empty
        (synchronous chunks), and its first ``n_action_steps`` actions are queued. With
        ``temporal_ensemble_coeff`` set, a chunk every call and the ensembled action (ACT).
        With ``motion_steps``, every call's state (B, 6) joins the history the motion input
        reads (:attr:`reads_state_every_step`)."""
        self._ensure_eval()
        if self.config.motion_steps:
            batch = self._with_state_history(batch)
        if self._ensembler is not None:
            return self._ensembler.update(self.predict_action_chunk(batch))
        if len(self._action_queue) == 0:
            actions = self.predict_action_chunk(batch)[:, : self.config.n_action_steps]
            self._action_queue.extend(actions.transpose(0, 1))
        return self._action_queue.popleft()

    def sample_image_dropout(self, batch_size: int) -> Tensor | None:
        """(B,) bool: samples whose APS frame is dropped this step (replaced by their dark frame:
        :meth:`EvlaModel.features`), with probability ``image_dropout`` for the adapter and
        ``overlay_image_dropout`` for the overlay; None outside training, for the other fusions,
        or where that probability is 0."""
        rate = {"adapter": self.config.image_dropout, "overlay": self.config.overlay_image_dropout}
        p = rate.get(self.config.fusion, 0.0)
        if not self.training or p <= 0:
            return None
        return torch.rand(batch_size, generator=self._generator) < p

    def sample_event_dropout(self, batch_size: int, drop_image: Tensor | None) -> Tensor | None:
        """(B,) bool: samples whose event frame is dropped this step (an all-zero frame), drawn
        with probability ``event_dropout`` among the samples whose APS frame is kept (never
        both); None outside training, for fusions other than ``adapter``, or with
        ``event_dropout=0`` (then nothing is drawn, so the other draws stay as they were)."""
        if not self.training or self.config.fusion != "adapter" or self.config.event_dropout <= 0:
            return None
        drop = torch.rand(batch_size, generator=self._generator) < self.config.event_dropout
        return drop if drop_image is None else drop & ~drop_image

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """L1 loss of the predicted chunk against ``batch["action"]`` (normalised units), plus
        ``lit_fusion_penalty`` times the fusion's relative event energy in the samples whose APS
        frame is kept."""
        batch = current_frames(batch, self.config)
        size = check_batch(batch, self.config, with_action=True)
        info: dict[str, float] = {}
        if self.training and self.config.augment:
            batch = dict(batch)
            c = self.config
            batch[IMAGE_KEY], augmented = augment_images(
                batch[IMAGE_KEY], self._generator, c.augment_prob, tuple(c.augment_gamma), tuple(c.augment_blur_px)
            )
            info["augmented"] = float(augmented.float().mean())
        if self.training and self.config.random_shift_px > 0:
            batch = dict(batch)
            keys = [k for k in (*self.config.image_keys, DARK_IMAGE_KEY, DARK_EVENTS_KEY) if k in batch]
            shifted = random_shift([batch[k] for k in keys], self.config.random_shift_px, self._generator)
            batch.update(zip(keys, shifted, strict=True))
        drop = self.sample_image_dropout(size)
        drop_events = self.sample_event_dropout(size, drop)
        if drop_events is not None:
            info["events_dropped"] = float(drop_events.float().mean())
        if drop is not None:
            info["image_dropped"] = float(drop.float().mean())
            info["dark_frames"] = float(DARK_IMAGE_KEY in batch)  # 1: relit frames, 0: black ones
            info["dark_events"] = float(DARK_EVENTS_KEY in batch)  # 1: the dark frames' event frames
        penalty = self.config.lit_fusion_penalty
        energy = None
        if penalty > 0:
            pred, energy = self.model(batch, drop, drop_events, fusion_energy=True)
        else:
            pred = self.model(batch, drop, drop_events)
        target = batch[ACTION_KEY]
        err = F.l1_loss(pred, target, reduction="none")
        if "action_is_pad" in batch:
            valid = ~batch["action_is_pad"].unsqueeze(-1)
            loss = (err * valid).sum() / (valid.sum() * err.shape[-1]).clamp_min(1)
        else:
            loss = err.mean()
        info["l1_loss"] = float(loss.detach())
        if energy is not None:
            lit = energy if drop is None else energy[~drop]
            lit_energy = lit.mean() if lit.numel() else energy.new_zeros(())  # every frame dropped
            info["lit_fusion_energy"] = float(lit_energy.detach())
            loss = loss + penalty * lit_energy
        return loss, info
