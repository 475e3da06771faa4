#!/usr/bin/env python3
"""Summarise bench/intensity/detect.sh's lines: per kind, key and method, the successes
(final mTRE within 2 mm), their mean and largest mTRE, the verdicts of the successes, the
initial mTRE range and the detected models. Usage: summary.py LINES"""
import collections
import sys

groups = collections.defaultdict(list)
for line in open(sys.argv[1]):
    k, ct, kind, key, optimizer, initial, final, verdict, model = line.split()
    groups[(kind, key, optimizer)].append((float(initial), float(final), verdict, model))
print("| kind | key | method | successes (<= 2 mm) | mean / max mTRE of successes | verdicts of successes | initial mTRE | model used |")
print("| --- | --- | --- | --- | --- | --- | --- | --- |")
for (kind, key, optimizer), runs in sorted(groups.items()):
    ok = [r for r in runs if r[1] <= 2.0]
    verdicts = collections.Counter(r[2] for r in ok)
    models = collections.Counter(r[3] for r in runs)
    mean = sum(r[1] for r in ok) / len(ok) if ok else float("nan")
    worst = max((r[1] for r in ok), default=float("nan"))
    lo, hi = min(r[0] for r in runs), max(r[0] for r in runs)
    print(f"| {kind} | {key} | {optimizer} | {len(ok)}/{len(runs)} | {mean:.3f} / {worst:.3f} mm | "
          f"{', '.join(f'{v} {n}' for v, n in sorted(verdicts.items()))} | {lo:.1f}-{hi:.1f} mm | "
          f"{', '.join(f'{m} {n}' for m, n in sorted(models.items()))} |")
