#!/usr/bin/env python3
"""One line of figures for a track.jsonl written by `fluoreg track` with a truth.

    summary.py TRACK_JSONL [NAME]

Latency over tracked frames (median, 99th percentile, max), mTRE (median over all frames,
worst over tracked frames that are not the first after a lost frame), the prediction alone,
verdicts, lost and re-acquired frames; after a lost frame, how many frames until the track is
back within 1 mm; and the translation error split into the AP beam's direction (world y: the
depth of an AP view) and the detector plane (x, z).
"""
import json
import math
import sys


def quantile(values, q):
    if not values:
        return float("nan")
    v = sorted(values)
    return v[min(len(v), max(1, math.ceil(q * len(v)))) - 1]


def main():
    path = sys.argv[1]
    name = sys.argv[2] if len(sys.argv) > 2 else path
    frames = [json.loads(line) for line in open(path) if line.strip()]
    tracked = [f for f in frames if f["status"] == "tracked"]
    latency = [f["latency_ms"] for f in tracked]
    tre = [f["tre_mm"] for f in frames]
    tracked_tre = [f["tre_mm"] for f in tracked]
    predicted = [f["prediction_tre_mm"] for f in tracked]
    depth = [abs(f["params_user"][1] - f["truth_params_user"][1]) for f in tracked]
    in_plane = [
        math.hypot(
            f["params_user"][0] - f["truth_params_user"][0],
            f["params_user"][2] - f["truth_params_user"][2],
        )
        for f in tracked
    ]
    verdicts = {}
    for f in frames:
        verdicts[f["verdict"]] = verdicts.get(f["verdict"], 0) + 1
    lost = [f["frame"] for f in frames if f["lost"]]
    recovered = []
    for k in lost:
        later = [f for f in frames if f["frame"] > k and f["tre_mm"] <= 1.0]
        recovered.append(later[0]["frame"] - k if later else None)
    print(
        f"{name}: {len(frames)} frames; latency median {quantile(latency, 0.5):.1f} ms, "
        f"p99 {quantile(latency, 0.99):.1f} ms, max {quantile(latency, 1.0):.1f} ms; "
        f"mTRE median {quantile(tre, 0.5):.2f} mm, worst tracked {quantile(tracked_tre, 1.0):.2f} mm; "
        f"prediction alone median {quantile(predicted, 0.5):.2f} mm; "
        f"translation error median in-plane {quantile(in_plane, 0.5):.2f} mm, "
        f"along the AP beam {quantile(depth, 0.5):.2f} mm; verdicts {verdicts}; "
        f"lost frames {lost}, back within 1 mm after {recovered} frames; "
        f"re-acquired {[f['frame'] for f in frames if f['status'] == 'reacquired']} "
        f"({[round(f['latency_ms']) for f in frames if f['status'] == 'reacquired']} ms)"
    )


if __name__ == "__main__":
    main()
