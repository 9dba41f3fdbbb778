"""evla-bench: evla-sim's benchmarks.

Usage::

    evla-bench sensors                      # print the DAVIS346 calibration/speed table
    evla-bench sensors --json out.json      # ... and write the full result with its context
    evla-bench sensors --quick              # shorter streams and fewer repeats (CI)

``sensors`` needs no MuJoCo rendering; it finishes in well under a minute on two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path


def _write_json_atomic(path: Path, payload: dict) -> None:
    """Write JSON so that a kill never leaves a torn file: temp file in the same folder + rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _sensors(args: argparse.Namespace) -> int:
    from evla_sim.bench.sensor_bench import SensorBenchConfig, format_table, run

    cfg = SensorBenchConfig(duration_s=0.3, speed_repeats=20) if args.quick else SensorBenchConfig()
    result = run(cfg, progress=not args.no_progress)
    print(format_table(result))
    if args.json:
        _write_json_atomic(Path(args.json), result)
        print(f"\nwrote {args.json}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="evla-bench", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sensors = sub.add_parser("sensors", help="calibration, event rates and speed of the DAVIS346 model")
    sensors.add_argument("--json", metavar="FILE", help="also write the full result as JSON")
    sensors.add_argument("--quick", action="store_true", help="shorter streams, fewer repeats")
    sensors.add_argument("--no-progress", action="store_true", help="no progress bar")
    sensors.set_defaults(func=_sensors)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.command == "sensors" and args.json:
        target = Path(args.json)
        if target.is_dir():
            print(f"evla-bench: error: --json {args.json!r} is a directory; give a file path", file=sys.stderr)
            return 2
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
