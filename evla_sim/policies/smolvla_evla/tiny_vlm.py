"""A tiny, randomly initialised SmolVLM-style model folder, written by the project, for running
SmolVLA offline (tests, CPU smoke runs).

LeRobot's SmolVLA reads its VLM's ``config.json``, tokenizer and processor by name through
``transformers`` even with ``load_vlm_weights=False``; the default name is a Hugging Face hub id
(``HuggingFaceTB/SmolVLM2-500M-Video-Instruct``). :func:`write_tiny_smolvlm` writes a local
folder with the same structure (a ``SmolVLMConfig`` with a 12-layer SigLIP-style vision tower,
so the paper's fusion layers 3/6/9/12 exist, a 2-layer Llama-style text model, a word-level
tokenizer with SmolVLM's special tokens, SmolVLM's image and video processors); pass it as
``vlm_model_name``. It holds no weights: a policy built on it is random, and only useful to check
that the code runs. Reproducing the paper needs the real SmolVLA weights (``lerobot/smolvla_base``)
and their VLM (``HuggingFaceTB/SmolVLM2-500M-Video-Instruct``), downloaded to a local folder.
"""

from __future__ import annotations

import json
from pathlib import Path

SPECIAL_TOKENS = {
    "fake_image_token": "<fake_token_around_image>",
    "global_image_token": "<global-img>",
    "image_token": "<image>",
    "end_of_utterance_token": "<end_of_utterance>",
}
_WORDS = [
    "pick", "up", "the", "red", "green", "blue", "cube", "and", "place", "it", "in", "cup", "sort", "stack", "on",
    "top", "of", "each", "into", "matching", "a", "an", "to",
]  # fmt: skip


def write_tiny_smolvlm(
    directory: str | Path,
    *,
    vision_dim: int = 32,
    vision_layers: int = 12,
    image_size: int = 64,
    patch_size: int = 16,
    text_dim: int = 64,
    text_layers: int = 2,
    vision_heads: int = 2,
    vision_intermediate: int | None = None,
    text_heads: int | None = None,
    text_kv_heads: int | None = None,
    text_intermediate: int | None = None,
    head_dim: int = 16,
    scale_factor: int = 2,
) -> Path:
    """Write the tiny model folder (module docstring) into ``directory`` and return it. The
    same arguments give the same files. ``image_size`` must be a multiple of
    ``scale_factor * patch_size`` (SmolVLM's connector shuffles scale x scale patches). Larger
    shapes (:data:`SMOLVLM2_500M_SHAPES`) give a random stand-in of the real model's size, for
    speed and memory checks."""
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast, SmolVLMConfig, SmolVLMProcessor
    from transformers.models.smolvlm.image_processing_smolvlm import SmolVLMImageProcessor
    from transformers.models.smolvlm.video_processing_smolvlm import SmolVLMVideoProcessor

    if image_size % (scale_factor * patch_size):
        raise ValueError(
            f"image_size ({image_size}) must be a multiple of scale_factor * patch_size ({scale_factor * patch_size})"
        )
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    special = ["<pad>", "<unk>", "<|im_start|>", *dict.fromkeys(SPECIAL_TOKENS.values()), "<video>"]
    characters = [chr(c) for c in range(ord("a"), ord("z") + 1)] + list("0123456789.,!?'-")
    vocab = {t: i for i, t in enumerate(dict.fromkeys(special + characters + _WORDS))}
    tokenizer = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.Whitespace()
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tokenizer,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<|im_start|>",
        eos_token="<end_of_utterance>",
        extra_special_tokens=dict(SPECIAL_TOKENS),
    )
    heads = text_heads or max(1, text_dim // head_dim)
    config = SmolVLMConfig(
        vision_config={
            "hidden_size": vision_dim,
            "intermediate_size": vision_intermediate or 2 * vision_dim,
            "num_hidden_layers": vision_layers,
            "num_attention_heads": vision_heads,
            "image_size": image_size,
            "patch_size": patch_size,
        },
        text_config={
            "model_type": "llama",
            "hidden_size": text_dim,
            "intermediate_size": text_intermediate or 2 * text_dim,
            "num_hidden_layers": text_layers,
            "num_attention_heads": heads,
            "num_key_value_heads": text_kv_heads or max(1, heads // 2),
            "head_dim": head_dim,
            "vocab_size": len(vocab),
            "max_position_embeddings": 8192,
        },
        scale_factor=scale_factor,
        image_token_id=vocab["<image>"],
        vocab_size=len(vocab),
    )
    config.save_pretrained(directory)
    size = {"longest_edge": image_size}
    processor = SmolVLMProcessor(
        image_processor=SmolVLMImageProcessor(size=size, max_image_size=size),
        tokenizer=fast,
        video_processor=SmolVLMVideoProcessor(size=size, max_image_size=size),
        image_seq_len=(image_size // patch_size) ** 2 // scale_factor**2,
    )
    processor.save_pretrained(directory)
    (directory / "EVLA_TINY_MODEL.json").write_text(
        json.dumps({"note": "random tiny SmolVLM-style config written by evla-sim; no weights"}, indent=1)
    )
    return directory


SMOLVLM2_500M_SHAPES = {
    "vision_dim": 768, "vision_layers": 12, "vision_heads": 12, "vision_intermediate": 3072, "image_size": 512,
    "patch_size": 16, "text_dim": 960, "text_layers": 32, "text_heads": 15, "text_kv_heads": 5,
    "text_intermediate": 2560, "head_dim": 64, "scale_factor": 4,
}  # fmt: skip
"""The shapes of SmolVLM2-500M-Video-Instruct (its published config.json: a 12-layer 768-d SigLIP
at 512 px, a 32-layer 960-d text model, pixel-shuffle factor 4) for :func:`write_tiny_smolvlm`:
a random stand-in of the same size (its vocabulary stays tiny), for GPU speed and memory checks."""


def tiny_smolvla_options(vlm_dir: str | Path, image_size: int = 64) -> dict:
    """``SmolVLAEvlaConfig`` fields that fit a :func:`write_tiny_smolvlm` folder: its path, 2 VLM
    layers, images padded to ``image_size``, and a small adapter."""
    return {
        "vlm_model_name": str(vlm_dir),
        "num_vlm_layers": 2,
        "resize_imgs_with_padding": (image_size, image_size),
        "adapter_dim": 16,
        "adapter_heads": 2,
        "tokenizer_max_length": 16,
    }
