"""What a stock ``LeRobotDataset`` item with an action chunk costs on an evla-sim dataset, and
where the time goes.

LeRobot 0.6.1 (``lerobot.datasets.dataset_reader.DatasetReader._query_hf_dataset``) reads a
chunk as ``hf_dataset[key][indices]``. LeRobot formats its Hugging Face dataset with a custom
transform (``set_transform``), and for such a dataset ``datasets.Column.__getitem__`` decodes
every column of the selected rows ("the formatting transform may require all columns",
datasets 4.x ``arrow_dataset.Column``), so a 40-step action chunk also decodes 40 PNG event
frames. Measured per item, over the same random frames:

- ``item``: ``dataset[i]`` without ``delta_timestamps`` (the frame's own columns, the APS frame
  decoded from its video);
- ``chunk_N``: ``dataset[i]`` with ``delta_timestamps={"action": N steps}`` (N = 40: the
  study's chunk; N = 100: ACT's default);
- ``rows_all_columns_N`` / ``rows_action_only_N``: the chunk's rows read the way LeRobot does,
  against the same rows of the action column alone (``select_columns``): the part the event
  frames add;
- ``png_decode``: one event frame decoded from its PNG bytes;
- ``video_probe`` (``--video-probe``): whether the event frames would survive LeRobot's own
  video path bit-exactly (HEVC, lossless x265, planar RGB ``gbrp``, LeRobot's PyAV decoder), and
  its encode and one-frame decode times, against PNG.

Usage::

    python benchmarks/chunk_query.py data/pickplace-200lux-settled-extra40 --items 50 --video-probe \\
        --json benchmarks/results/chunk_query.json

Figures are milliseconds of wall time on this machine; compare rows of one run (the load of
the run is recorded beside them).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("HF_HUB_OFFLINE", "1")

FPS = 30
"""evla-sim's control and recording rate (Hz)."""


def _per_call_ms(fn, args_list) -> float:
    t0 = time.perf_counter()
    for a in args_list:
        fn(a)
    return 1e3 * (time.perf_counter() - t0) / len(args_list)


def measure_dataset(root: Path, items: int, chunks: tuple[int, ...], seed: int) -> tuple[dict, list[np.ndarray]]:
    """The per-item costs (ms) of ``root``'s LeRobot dataset, over ``items`` random frames, and
    60 consecutive event frames (2 s of episode 0) for :func:`video_probe`."""
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from PIL import Image

    from evla_sim.data.features import EVENT_FRAME_KEY

    plain = LeRobotDataset(f"evla-sim/{root.name}", root=root)
    rng = np.random.default_rng(seed)
    picks = [int(i) for i in rng.integers(0, len(plain), items)]
    plain[picks[0]]  # open the video files once before timing
    out = {"frames": len(plain), "episodes": plain.num_episodes, "items": items}
    out["item"] = _per_call_ms(plain.__getitem__, picks)
    hf = plain.hf_dataset
    actions = hf.select_columns(["action"])
    for n in chunks:
        chunked = LeRobotDataset(
            f"evla-sim/{root.name}", root=root, delta_timestamps={"action": [k / FPS for k in range(n)]}
        )
        chunked[picks[0]]
        out[f"chunk_{n}"] = _per_call_ms(chunked.__getitem__, picks)
        rows = [[min(len(hf) - 1, i + k) for k in range(n)] for i in picks]
        out[f"rows_all_columns_{n}"] = _per_call_ms(lambda r: hf["action"][r], rows)
        out[f"rows_action_only_{n}"] = _per_call_ms(lambda r: actions[r]["action"], rows)
    raw = hf.with_format(None).select_columns([EVENT_FRAME_KEY])
    raw = raw.cast_column(EVENT_FRAME_KEY, datasets.Image(decode=False))  # the stored PNG bytes
    pngs = [raw[i][EVENT_FRAME_KEY]["bytes"] for i in picks]
    out["png_decode"] = _per_call_ms(lambda b: np.asarray(Image.open(io.BytesIO(b))), pngs)
    first = plain.meta.episodes[0]["dataset_from_index"]
    frames = [np.asarray(Image.open(io.BytesIO(raw[i][EVENT_FRAME_KEY]["bytes"]))) for i in range(first, first + 60)]
    return out, frames


def video_probe(frames: list[np.ndarray]) -> dict:
    """Event frames through LeRobot's video encoder and decoder: lossless x265 in planar RGB
    (``gbrp``; LeRobot's depth streams use lossless x265 too), bit-exact or not, and the cost."""
    from lerobot.configs.video import RGBEncoderConfig
    from lerobot.datasets.video_utils import decode_video_frames, encode_video_frames
    from PIL import Image

    config = RGBEncoderConfig(vcodec="hevc", pix_fmt="gbrp", crf=None, g=2, extra_options={"x265-params": "lossless=1"})
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        png_bytes = 0
        for i, frame in enumerate(frames):
            Image.fromarray(frame).save(tmp / f"frame-{i:06d}.png")
            png_bytes += (tmp / f"frame-{i:06d}.png").stat().st_size
        video = tmp / "events.mp4"
        t0 = time.perf_counter()
        encode_video_frames(tmp, video, FPS, config, log_level=None)
        encode_s = time.perf_counter() - t0
        stamps = [i / FPS for i in range(len(frames))]
        decoded = decode_video_frames(video, stamps, 1e-4, backend="pyav", return_uint8=True)
        decoded = decoded.numpy().transpose(0, 2, 3, 1)
        exact = len(decoded) == len(frames) and all(np.array_equal(a, b) for a, b in zip(decoded, frames))
        one = _per_call_ms(
            lambda t: decode_video_frames(video, [t], 1e-4, backend="pyav", return_uint8=True), stamps[::3]
        )
        return {
            "codec": "hevc (libx265, lossless=1), pix_fmt gbrp, GOP 2",
            "frames": len(frames),
            "bit_exact": bool(exact),
            "encode_ms_per_frame": 1e3 * encode_s / len(frames),
            "decode_one_frame_ms": one,
            "kib_per_frame_video": video.stat().st_size / len(frames) / 1024,
            "kib_per_frame_png": png_bytes / len(frames) / 1024,
        }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset", type=Path, help="an evla-record dataset folder")
    p.add_argument("--items", type=int, default=50, help="random frames timed per row (default 50)")
    p.add_argument("--chunks", type=int, nargs="+", default=[40, 100], help="action chunk lengths (steps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video-probe", action="store_true", help="also try the event frames as lossless video")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args()
    if not (args.dataset / "meta" / "info.json").is_file():
        p.error(f"{args.dataset} holds no LeRobot dataset (no meta/info.json)")
    if args.items < 1:
        p.error(f"--items must be >= 1; got {args.items}")
    import lerobot

    load_before = os.getloadavg()
    result, frames = measure_dataset(args.dataset, args.items, tuple(args.chunks), args.seed)
    if args.video_probe:
        result["video_probe"] = video_probe(frames)
    result["machine"] = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "load_average_1min": [round(load_before[0], 2), round(os.getloadavg()[0], 2)],
        "lerobot": lerobot.__version__,
    }
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        args.json.write_text(text + "\n")


if __name__ == "__main__":
    main()
