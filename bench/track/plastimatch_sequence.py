#!/usr/bin/env python3
"""A biplane fluoroscopy sequence rendered by another tool: plastimatch DRRs of a CT that
breathes and drifts, written as one multi-frame (cine) DICOM XA file per view with
make_xa.py's geometry, and the true pose of each frame. `fluoreg case new` reads the files'
geometry; bench/track/plastimatch.sh turns its case into a sequence case and tracks it.

The CT moves by translations only: frame k's CT centre is at t_k in the world (the isocentre
at the origin), which plastimatch renders by moving its isocentre to -t_k in the CT's frame
(make_xa.py's CT has its grid centre at the origin and LPS axes). t_k: irregular breathing of
15 mm peak to peak along the superior axis (Lujan's cos^4 shape, periods and depths varying
by up to 25 % per cycle, a seeded draw of its own) plus a 1.5 mm/s drift to the patient's
left, at FPS frames per second. Each frame gets uniform noise of 2 % of its range (a DRR
without noise makes every verdict `failed`: any renderer's difference from plastimatch's is
then many times the image's own noise).

Usage: plastimatch_sequence.py CT_IDENTITY.mha OUT_DIR FRAMES FPS   (numpy, pydicom, plastimatch)
"""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pydicom
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "peers"))
import make_xa  # noqa: E402

PX, MM = 256, 1.5
SOD, SID = 850.0, 1020.0


def breathing(times, seed=11, pp=15.0, period=4.0, e=0.25):
    rng = np.random.default_rng(seed)
    out, start, cycles = [], 0.0, []
    while start <= max(times) + period:
        p, a = period * (1 + e * rng.uniform(-1, 1)), pp * (1 + e * rng.uniform(-1, 1))
        cycles.append((start, p, a))
        start += p
    for t in times:
        s, p, a = next(c for c in cycles if c[0] <= t < c[0] + c[1])
        out.append(a * (1 - math.cos(math.pi * (t - s) / p) ** 4))
    return out


def render(ct, prefix, a_deg, isocenter):
    a = math.radians(a_deg)
    left, anterior, head = np.eye(3)[0], -np.eye(3)[1], np.eye(3)[2]
    d = make_xa.unit(anterior * math.cos(a) + left * math.sin(a))
    to_source, up = -d, head
    subprocess.run(
        ["plastimatch", "drr", "--sad", str(SOD), "--sid", str(SID), "-r", f"{PX} {PX}",
         "-z", f"{PX * MM} {PX * MM}", "--nrm", " ".join(map(str, to_source)),
         "--vup", " ".join(map(str, up)), "--isocenter", " ".join(f"{v:.6f}" for v in isocenter),
         "-i", "exact", "-t", "pfm", "-a", "1", "-O", prefix, ct],
        check=True, capture_output=True)
    # Seen from the detector, as make_xa.py's XA images.
    return make_xa.read_pfm(prefix + "0000.pfm")[:, ::-1], make_xa.letters(-np.cross(up, to_source)), make_xa.letters(-up)


def write_cine(path, frames, a_deg, orientation, fps):
    stack = np.stack(frames)
    lo, hi = float(stack.min()), float(stack.max())
    slope = (hi - lo) / 65535.0
    stored = np.round((stack - lo) / slope).astype(np.uint16)
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = make_xa.XA
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(path, {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID, ds.SOPInstanceUID = make_xa.XA, meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID, ds.SeriesInstanceUID = generate_uid(), generate_uid()
    ds.Modality, ds.PatientName, ds.PatientID = "XA", "plastimatch^sequence", "peer"
    ds.DistanceSourceToDetector, ds.DistanceSourceToPatient = SID, SOD
    ds.PositionerPrimaryAngle, ds.PositionerSecondaryAngle = a_deg, 0.0
    ds.ImagerPixelSpacing = [MM, MM]
    ds.PatientOrientation = list(orientation)
    ds.NumberOfFrames = len(frames)
    ds.FrameTime = f"{1000.0 / fps:.4f}"
    # Line integrals: larger values where less of the beam arrives.
    ds.PixelIntensityRelationship, ds.PixelIntensityRelationshipSign = "LOG", -1
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.Rows, ds.Columns = stored.shape[1:]
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.RescaleSlope, ds.RescaleIntercept = f"{slope:.10g}", f"{lo:.10g}"
    ds.PixelData = stored.tobytes()
    ds.save_as(path, enforce_file_format=True)


def main(ct, out_dir, frames, fps):
    frames, fps = int(frames), float(fps)
    os.makedirs(out_dir, exist_ok=True)
    times = [k / fps for k in range(frames)]
    z = breathing(times)
    shifts = [(1.5 * t, 0.0, zk) for t, zk in zip(times, z)]
    with open(os.path.join(out_dir, "truth.jsonl"), "w") as f:
        for k, (t, s) in enumerate(zip(times, shifts)):
            f.write(json.dumps({"frame": k, "time_s": t, "translation_mm": list(s),
                                "rotation_deg": [0.0, 0.0, 0.0]}) + "\n")
    noise = np.random.default_rng(5)
    for name, a_deg in [("ap", 0.0), ("lat", 90.0)]:
        images, orientation = [], None
        for k, s in enumerate(shifts):
            image, cols, rows = render(ct, os.path.join(out_dir, f"{name}_"), a_deg, [-v for v in s])
            # A detector's noise: uniform, 2 % of the frame's range (as `--drr-noise 0.02`).
            span = float(image.max() - image.min())
            images.append(image + noise.uniform(-0.01, 0.01, image.shape) * span)
            orientation = (cols, rows)
        write_cine(os.path.join(out_dir, f"{name}.dcm"), images, a_deg, orientation, fps)
        print(f"{name}.dcm: {frames} frames, PatientOrientation {orientation}")


if __name__ == "__main__":
    main(*sys.argv[1:5])
