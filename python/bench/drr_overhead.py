"""What the Python binding adds to a DRR: `fluoreg.drr` timed from Python against the same
rendering timed inside Rust (`fluoreg.time_drr`), in alternation, 256 x 256 px.

    python python/bench/drr_overhead.py [--volume CT] [--renderer siddon|trilinear] [--rounds N]

Without --volume it uses $FLUOREG_DATA/chest_ct.nii.gz when present, else the built-in phantom.
"""

import argparse
import os
import pathlib
import statistics
import time

import fluoreg


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--volume")
    parser.add_argument("--renderer", default="siddon")
    parser.add_argument("--rounds", type=int, default=40)
    args = parser.parse_args()
    chest = pathlib.Path(os.environ.get("FLUOREG_DATA", "../shared/data")) / "chest_ct.nii.gz"
    path = args.volume or (str(chest) if chest.is_file() else None)
    volume = fluoreg.read_volume(path) if path else fluoreg.phantom()
    carm = fluoreg.CArm(850, 1020, 256, 256, 1.5)
    pose = [0.0] * 6
    fluoreg.drr(volume, carm, pose, renderer=args.renderer)  # builds the renderer once
    python_s, rust_s = [], []
    for _ in range(args.rounds):
        started = time.perf_counter()
        fluoreg.drr(volume, carm, pose, renderer=args.renderer)
        python_s.append(time.perf_counter() - started)
        rust_s.extend(fluoreg.time_drr(volume, carm, pose, renderer=args.renderer, repeats=1))
    py, rs = statistics.median(python_s), statistics.median(rust_s)
    print(f"volume: {path or 'built-in phantom'}; renderer {args.renderer}; 256 x 256 px; "
          f"{args.rounds} rounds in alternation")
    print(f"fluoreg.drr from Python: median {py * 1e3:.2f} ms")
    print(f"the Rust rendering alone: median {rs * 1e3:.2f} ms")
    print(f"overhead: {(py - rs) * 1e3:.3f} ms = {100 * (py - rs) / rs:.2f} %")


if __name__ == "__main__":
    main()
