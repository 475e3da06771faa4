"""The confidence calibration tables of docs/confidence.md from the confidence-* experiments.

    python3 docs/experiments/confidence-tables.py [docs/experiments]

Failure: final mTRE >= 2 mm; flagged: verdict doubtful or failed. Per experiment: failures
flagged, false alarms on successes, and observed RMS error over predicted sd per parameter on
successes (the ratio the issue wants within 3), the residual depth the real-radiograph test
reads, and the assessment's time over the registration's (median per optimiser).
"""

import glob
import json
import math
import os
import sys

NAMES = ["tx", "ty", "tz", "rx", "ry", "rz"]


def rows(folder):
    with open(os.path.join(folder, "runs.jsonl")) as f:
        return [json.loads(line) for line in f if line.strip()]


def quantiles(values):
    values = sorted(v for v in values if v is not None)
    if not values:
        return "-"
    pick = lambda q: values[min(len(values) - 1, int(q * len(values)))]
    return f"{values[0]:.3f} / {pick(0.5):.3f} / {values[-1]:.3f}"


def main():
    base = sys.argv[1] if len(sys.argv) > 1 else "docs/experiments"
    print("| experiment | runs | failures flagged | false alarms | residual depth, failures (min / median / max) | successes |")
    print("| --- | --- | --- | --- | --- | --- |")
    ratios = []
    for folder in sorted(glob.glob(os.path.join(base, "confidence-*/"))):
        name = os.path.basename(folder.rstrip("/"))
        rs = rows(folder)
        fail = [r for r in rs if r["final_tre_mm"] >= 2.0]
        ok = [r for r in rs if r["final_tre_mm"] < 2.0]
        flagged = lambda r: r["confidence"]["verdict"] != "ok"
        depth = lambda r: min((d for d in r["confidence"].get("residual_depth", []) if d is not None), default=None)
        nf = sum(map(flagged, fail))
        na = sum(map(flagged, ok))
        pct = lambda a, b: f"{a} of {b} ({100 * a / b:.0f} %)" if b else "0 of 0"
        print(f"| `{name}` | {len(rs)} | {pct(nf, len(fail))} | {pct(na, len(ok))} | "
              f"{quantiles(map(depth, fail))} | {quantiles(map(depth, ok))} |")
        for opt in sorted({r["optimizer"] for r in ok}):
            sub = [r for r in ok if r["optimizer"] == opt]
            if len(sub) < 5:
                continue
            cells = []
            for i in range(6):
                err = [r["found"][i] - r["offset"][i] for r in sub]
                rms = math.sqrt(sum(e * e for e in err) / len(err))
                sd = math.sqrt(sum(r["confidence"]["sd"][i] ** 2 for r in sub) / len(sub))
                cells.append(f"{rms / sd:.1f}" if sd > 0 else "-")
            share = sorted(r["confidence"]["wall_s"] / r["wall_s"] for r in sub)
            ratios.append((name, opt, len(sub), cells, f"{100 * share[len(share) // 2]:.1f} %"))
    print()
    print("| experiment | optimizer | successes | " + " | ".join(NAMES) + " | assessment time / registration time (median) |")
    print("| --- | --- | --- | " + " | ".join("---" for _ in NAMES) + " | --- |")
    for name, opt, n, cells, area in ratios:
        print(f"| `{name}` | {opt} | {n} | " + " | ".join(cells) + f" | {area} |")


if __name__ == "__main__":
    main()
