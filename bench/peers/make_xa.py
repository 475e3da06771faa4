#!/usr/bin/env python3
"""DICOM XA files made independently of fluoreg's writer and geometry code: plastimatch renders
the DRR, pydicom writes the file, and the geometry comes from the words of DICOM PS3.3
C.8.7.5.1.2 (the angles place the detector; LAO and cranial positive; 0 / 0 = the patient faces
the detector) and the XA convention of a heads-up image seen from the detector.
Usage: make_xa.py CT_IDENTITY.mha OUT_DIR NAME:PRIMARY:SECONDARY [...]   (numpy, pydicom)
"""
import math
import os
import subprocess
import sys

import numpy as np
import pydicom
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

SOD, SID, PX, MM = 1000.0, 1500.0, 200, 2.0
XA = "1.2.840.10008.5.1.4.1.1.12.1"


def unit(v):
    return v / np.linalg.norm(v)


def letters(v):
    names = [("L", "R"), ("P", "A"), ("H", "F")]
    order = np.argsort(-np.abs(v))
    return "".join(names[i][0 if v[i] > 0 else 1] for i in order if abs(v[i]) > 0.2)


def read_pfm(path):
    with open(path, "rb") as f:
        magic, size, scale, body = f.read().split(b"\n", 3)
    w, h = map(int, size.split())
    dtype = "<f4" if float(scale) < 0 else ">f4"
    return np.frombuffer(body[: 4 * w * h], dtype=dtype).reshape(h, w)


def view(ct, out_dir, name, a_deg, b_deg, process=None):
    """Write OUT_DIR/NAME.dcm; `process` (optional) turns the DRR into the stored image."""
    a, b = math.radians(a_deg), math.radians(b_deg)
    left, anterior, head = np.eye(3)[0], -np.eye(3)[1], np.eye(3)[2]
    # The detector: a longitude a from anterior towards the left, a latitude b towards the head.
    d = unit((anterior * math.cos(a) + left * math.sin(a)) * math.cos(b) + head * math.sin(b))
    to_source = -d
    up = unit(head - head.dot(d) * d)  # heads-up: the head's direction on the detector
    prefix = os.path.join(out_dir, f"{name}_")
    subprocess.run(
        ["plastimatch", "drr", "--sad", str(SOD), "--sid", str(SID), "-r", f"{PX} {PX}",
         "-z", f"{PX * MM} {PX * MM}", "--nrm", " ".join(map(str, to_source)),
         "--vup", " ".join(map(str, up)), "-i", "exact", "-t", "pfm", "-a", "1", "-O", prefix,
         ct],
        check=True, capture_output=True)
    drr = read_pfm(prefix + "0000.pfm")
    # plastimatch's columns run along up x to_source (seen from the source); the XA image is
    # seen from the detector: its columns run the other way.
    image = drr[:, ::-1]
    columns_dir = -np.cross(up, to_source)
    if process is not None:
        image = process(image)
    lo, hi = float(image.min()), float(image.max())
    slope = (hi - lo) / 65535.0
    stored = np.round((image - lo) / slope).astype(np.uint16)
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = XA
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset(os.path.join(out_dir, f"{name}.dcm"), {}, file_meta=meta, preamble=b"\0" * 128)
    ds.SOPClassUID, ds.SOPInstanceUID = XA, meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID, ds.SeriesInstanceUID = generate_uid(), generate_uid()
    ds.Modality, ds.PatientName, ds.PatientID = "XA", "make_xa^plastimatch", "peer"
    ds.DistanceSourceToDetector, ds.DistanceSourceToPatient = SID, SOD
    ds.PositionerPrimaryAngle, ds.PositionerSecondaryAngle = a_deg, b_deg
    ds.ImagerPixelSpacing = [MM, MM]
    ds.PatientOrientation = [letters(columns_dir), letters(-up)]
    ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
    ds.Rows, ds.Columns = stored.shape
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.RescaleSlope, ds.RescaleIntercept = f"{slope:.10g}", f"{lo:.10g}"
    ds.PixelData = stored.tobytes()
    ds.save_as(ds.filename, enforce_file_format=True)
    print(f"{ds.filename}: primary {a_deg}, secondary {b_deg}, PatientOrientation "
          f"{ds.PatientOrientation[0]}\\{ds.PatientOrientation[1]}")


if __name__ == "__main__":
    ct, out_dir = sys.argv[1], sys.argv[2]
    for spec in sys.argv[3:]:
        name, a, b = spec.split(":")
        view(ct, out_dir, name, float(a), float(b))
