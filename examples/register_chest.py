"""Register the chest CT to two DRRs from Python and plot targets, overlays and the cost.

    pip install matplotlib            # besides the fluoreg wheel (README, "From Python")
    python examples/register_chest.py [--ct PATH] [--optimizer mrf|simplex|...] [--out DIR]

The CT defaults to $FLUOREG_DATA/chest_ct.nii.gz (../shared/data without FLUOREG_DATA). The
targets are DRRs of the CT at a known pose (AP and lateral, the reference C-arm of docs/reference-geometry.md),
with 10 % noise; the registration starts from the identity, and the result's TRE is against
that known pose. Writes DIR/chest_registration.png, DIR/chest_cost.png and DIR/result.tfm (for 3D Slicer).
"""

import argparse
import os
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import fluoreg  # noqa: E402

TRUTH = [6.0, -4.0, 8.0, 3.0, -4.0, 2.0]  # mm, degrees


def edges(image):
    """Gradient magnitude, for an outline overlay."""
    gy, gx = np.gradient(image.astype(np.float64))
    return np.hypot(gx, gy)


def main():
    data = pathlib.Path(os.environ.get("FLUOREG_DATA", "../shared/data"))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ct", default=str(data / "chest_ct.nii.gz"))
    parser.add_argument("--optimizer", default="mrf")
    parser.add_argument("--out", default="chest-example")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    ct = fluoreg.read_volume(args.ct)  # Hounsfield units, converted with mu_water 0.02 /mm
    print(ct)
    carms = {name: fluoreg.CArm(850, 1020, 256, 256, 1.5, primary_deg=angle)
             for name, angle in [("ap", 0.0), ("lateral", 90.0)]}
    rng = np.random.default_rng(0)
    views = []
    for name, carm in carms.items():
        target = fluoreg.drr(ct, carm, TRUTH, renderer="trilinear")
        target = target + rng.uniform(-0.05, 0.05, target.shape) * np.ptp(target)
        views.append(fluoreg.View(name, carm, target))

    def progress(event):
        if event["event"] == "level":
            print(f"level {event['level']} of {event['levels']}: {event['detector_px']} px")

    result = fluoreg.register(ct, views, [0.0] * 6, method=args.optimizer, truth=TRUTH,
                              progress=progress)
    print(f"found {np.round(result.pose, 3)}; TRE {result.initial_tre_mm:.2f} -> "
          f"{result.tre_mm:.3f} mm; {result.drr_count} DRRs in {result.wall_s:.1f} s; "
          f"confidence {result.verdict}")
    result.write_tfm(out / "result.tfm")

    fig, axes = plt.subplots(2, 3, figsize=(13, 8.5))
    for row, view in enumerate(views):
        found = fluoreg.drr(ct, view.camera, result.pose, renderer="trilinear")
        start = fluoreg.drr(ct, view.camera, [0.0] * 6, renderer="trilinear")
        axes[row, 0].imshow(view.image, cmap="gray")
        axes[row, 0].set_title(f"{view.name}: target (DRR at the truth, noise)")
        for col, (label, drr, colour) in enumerate([("start", start, "Reds"), ("found", found, "Greens")], 1):
            e = edges(drr)
            axes[row, col].imshow(view.image, cmap="gray")
            axes[row, col].imshow(np.ma.masked_less(e, np.quantile(e, 0.92)), cmap=colour, alpha=0.8)
            axes[row, col].set_title(f"{view.name}: edges of the {label} DRR")
        for ax in axes[row]:
            ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(out / "chest_registration.png", dpi=90)

    fig, ax = plt.subplots(figsize=(7, 4))
    history = result.history
    for level in sorted({h["level"] for h in history}, reverse=True):
        steps = [(i, h["cost"]) for i, h in enumerate(history) if h["level"] == level]
        ax.plot(*zip(*steps), marker=".", label=f"level {level}")
    ax.set_xlabel("iteration (all levels)")
    ax.set_ylabel("cost (lower is better)")
    ax.set_title(f"{args.optimizer}: cost per iteration")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "chest_cost.png", dpi=90)
    print(f"wrote {out}/chest_registration.png, chest_cost.png, result.tfm")


if __name__ == "__main__":
    main()
