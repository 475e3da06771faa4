#!/usr/bin/env python3
"""Compare experiment folders run by run: per optimiser the success count, the mean and
90th-percentile final TRE (mm) and the median wall time (s), each folder's and the change.
The accuracy rule of a default that changes registration results: mean and p90 TRE no worse by
more than 0.02 mm, the same success count.

    python3 bench/speed/compare_runs.py BEFORE_DIR AFTER_DIR"""
import json
import statistics
import sys


def load(folder):
    runs = {}
    for line in open(f"{folder}/runs.jsonl"):
        r = json.loads(line)
        runs[(r["optimizer"], r["run"])] = r
    return runs


def p90(values):
    v = sorted(values)
    return v[min(len(v) - 1, int(round(0.9 * (len(v) - 1))))]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    before, after = load(sys.argv[1]), load(sys.argv[2])
    print("| optimizer | runs | success | mean TRE | p90 TRE | median time |")
    print("| --- | --- | --- | --- | --- | --- |")
    for optimizer in sorted({k[0] for k in before}):
        keys = sorted(k for k in before if k[0] == optimizer and k in after)
        row = []
        for runs in (before, after):
            tre = [runs[k]["final_tre_mm"] for k in keys]
            row.append((
                sum(runs[k]["success"] for k in keys),
                statistics.mean(tre),
                p90(tre),
                statistics.median(runs[k]["wall_s"] for k in keys),
            ))
        (s0, m0, q0, t0), (s1, m1, q1, t1) = row
        print(
            f"| {optimizer} | {len(keys)} | {s0} -> {s1} | {m0:.3f} -> {m1:.3f} mm ({m1 - m0:+.3f}) "
            f"| {q0:.3f} -> {q1:.3f} mm ({q1 - q0:+.3f}) | {t0:.2f} -> {t1:.2f} s |"
        )


if __name__ == "__main__":
    main()
