"""Load a fluoreg result into 3D Slicer: the CT, the found pose as a transform, the X-ray views.

In Slicer's Python console (View > Python Console), or `Slicer --python-script THIS -- ARGS`:

    exec(open("scripts/slicer/load_fluoreg_result.py").read())
    load_fluoreg_result("fluoreg-demo", ct="fluoreg-demo/phantom.nrrd", transform="result_mrf.tfm")

`folder` is what `fluoreg register --pictures nrrd` or `fluoreg demo --pictures nrrd` wrote;
`ct` the registered volume (the case's CT file, or the demo's phantom.nrrd); `transform` the
ITK transform file in the folder (`result.tfm`, or the demo's `result_OPTIMIZER.tfm`).
See docs/slicer.md.
"""

import glob
import os
import sys


def load_fluoreg_result(folder, ct, transform="result.tfm"):
    import slicer  # only inside 3D Slicer

    # The transform file holds ct_from_world (ITK's resampling direction); Slicer reads it as
    # the inverse of its "to parent" transform, so the CT under it moves by world_from_ct:
    # onto the views, where the registration put it.
    pose = slicer.util.loadTransform(os.path.join(folder, transform))
    volume = slicer.util.loadVolume(ct)
    volume.SetAndObserveTransformNodeID(pose.GetID())
    # The targets, DRRs and overlays lie on their detectors in the world frame (one-slice
    # volumes), so they need no transform.
    views = []
    for path in sorted(glob.glob(os.path.join(folder, "*.nrrd"))):
        name = os.path.basename(path)
        if name.startswith(("target_", "drr_", "overlay_")):
            views.append(slicer.util.loadVolume(path, {"show": False}))
    slicer.util.setSliceViewerLayers(background=volume, fit=True)
    return volume, pose, views


if __name__ == "__main__" and len(sys.argv) >= 3:
    load_fluoreg_result(*sys.argv[1:4])
