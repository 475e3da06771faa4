#!/usr/bin/env python3
"""The study's tables for docs/realistic-xrays.md, from the summary.json of each realistic-*
folder (run after docs/experiments/realistic-study.sh): python3 docs/experiments/realistic-tables.py"""
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))


def rows(prefix):
    out = []
    for name in sorted(os.listdir(HERE)):
        path = os.path.join(HERE, name, "summary.json")
        if not name.startswith(prefix) or not os.path.isfile(path):
            continue
        s = json.load(open(path))
        flags = {c["method"]: c["counts"] for c in s.get("confidence", [])}
        cells = []
        for o in s["optimizers"]:
            c = flags.get(o["method"], {})
            tre = o.get("mean_success_tre_mm")
            cells.append(
                f"{o['successes']}/{o['runs']}, {tre:.2f} mm" if tre is not None
                else f"{o['successes']}/{o['runs']}, -"
            )
            cells.append(
                f"{c.get('failures_flagged', 0)}/{c.get('failures', 0)}, "
                f"{c.get('successes_flagged', 0)}/{c.get('successes', 0)}"
            )
        out.append((name[len(prefix):] or "default", cells))
    return out


def table(title, prefix):
    print(f"**{title}** (per optimiser: successes / runs and mean final mTRE of the successes; "
          "failure detector: failures flagged / failures, false alarms / successes)\n")
    print("| setting | MRF | MRF detector | simplex | simplex detector |")
    print("| --- | --- | --- | --- | --- |")
    for name, cells in rows(prefix):
        print(f"| {name} | " + " | ".join(cells) + " |")
    print()


if __name__ == "__main__":
    table("Phantom, the simulator's settings (local-ncc:11)", "realistic-phantom-")
    table("Chest CT, measures and settings", "realistic-chest-")
    sys.exit(0)
