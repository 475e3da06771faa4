#!/usr/bin/env python3
"""Small valid seed files for the fuzz targets, written into fuzz/corpus/<target>/.

Needs numpy and pydicom (`pip install numpy pydicom`). The experiment seed comes from a real
run: `fluoreg experiment two-view --runs 2 --phantom-dims 32 --phantom-voxel-mm 6
--detector-px 40 --pixel-mm 6.4 --levels 1 --labels 3 --out /tmp/ex`, then
`python3 fuzz/seeds.py /tmp/ex`.
"""
import gzip
import json
import os
import shutil
import struct
import sys
import zlib

import numpy as np
import pydicom
from pydicom.dataset import FileDataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

here = os.path.dirname(os.path.abspath(__file__))
c = os.path.join(here, "corpus")
for t in ["nifti", "metaimage", "nrrd", "dicom", "dicom_compressed", "images", "case", "experiment"]:
    os.makedirs(os.path.join(c, t), exist_ok=True)


def put(target, name, data):
    with open(os.path.join(c, target, name), "wb") as f:
        f.write(data)


v = (np.arange(27, dtype="<i2") * 10 - 100).tobytes()
put("metaimage", "v.mha", b"ObjectType = Image\nNDims = 3\nDimSize = 3 3 3\nElementSpacing = 1 1 2\n"
    b"ElementType = MET_SHORT\nElementDataFile = LOCAL\n" + v)
z = zlib.compress(np.arange(16, dtype="<f4").tobytes())
put("metaimage", "i.mha", b"ObjectType = Image\nNDims = 2\nDimSize = 4 4\nElementType = MET_FLOAT\n"
    b"CompressedData = True\nCompressedDataSize = %d\nElementDataFile = LOCAL\n" % len(z) + z)
put("nrrd", "v.nrrd", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 3 3 3\n"
    b"space: left-posterior-superior\nspace directions: (1,0,0) (0,1,0) (0,0,2)\n"
    b"encoding: raw\nendian: little\n\n" + v)
put("nrrd", "g.nrrd", b"NRRD0004\ntype: short\ndimension: 3\nsizes: 3 3 3\nencoding: gzip\n"
    b"endian: little\n\n" + gzip.compress(v))

h = bytearray(348)
struct.pack_into("<i", h, 0, 348)
struct.pack_into("<8h", h, 40, 3, 3, 3, 3, 1, 1, 1, 1)
struct.pack_into("<h", h, 70, 4)
struct.pack_into("<h", h, 72, 16)
struct.pack_into("<8f", h, 76, 1, 1, 1, 2, 1, 1, 1, 1)
struct.pack_into("<f", h, 108, 352.0)
struct.pack_into("<f", h, 112, 1.0)
h[344:348] = b"n+1\0"
nii = bytes(h) + bytes(4) + v
put("nifti", "v.nii", nii)
put("nifti", "v.nii.gz", gzip.compress(nii))


def png(w, hh, rows, bit=8):
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    raw = b"".join(b"\0" + r for r in rows)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, hh, bit, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


put("images", "a.png", png(4, 4, [bytes(range(i * 4, i * 4 + 4)) for i in range(4)]))
put("images", "b.png", png(2, 2, [b"\x00\x01\x02\x03", b"\x04\x05\x06\x07"], 16))


def dicom(modality, sop):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop
    meta.MediaStorageSOPInstanceUID = generate_uid()
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = FileDataset("x", {}, file_meta=meta, preamble=b"\0" * 128)
    ds.Modality, ds.SOPClassUID = modality, sop
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.SeriesInstanceUID = "1.2.3.4"
    ds.Rows, ds.Columns, ds.SamplesPerPixel = 4, 4, 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
    ds.PixelData = (np.arange(16, dtype="<u2") * 100).tobytes()
    return ds


ct = dicom("CT", "1.2.840.10008.5.1.4.1.1.2")
ct.ImagePositionPatient, ct.ImageOrientationPatient = [0, 0, 0], [1, 0, 0, 0, 1, 0]
ct.PixelSpacing, ct.RescaleSlope, ct.RescaleIntercept = [1, 1], 1, -1024
ct.save_as(os.path.join(c, "dicom", "ct.dcm"), enforce_file_format=True)
cr = dicom("CR", "1.2.840.10008.5.1.4.1.1.1")
cr.ImagerPixelSpacing, cr.PhotometricInterpretation = [0.2, 0.2], "MONOCHROME1"
cr.save_as(os.path.join(c, "dicom", "cr.dcm"), enforce_file_format=True)

shutil.copy(os.path.join(here, "..", "examples", "case.toml"), os.path.join(c, "case"))
if len(sys.argv) > 1:
    ex = sys.argv[1]
    manifest = json.load(open(os.path.join(ex, "experiment.json")))
    runs = open(os.path.join(ex, "runs.jsonl")).read()
    put("experiment", "two-view", (json.dumps(manifest) + "\n\n" + runs).encode())

# dicom_compressed: byte 0 the transfer syntax (0 RLE), bytes 1-2 rows and columns less one,
# then the frame. A 2 x 2 16-bit RLE frame: two segments (high bytes, low bytes), each one
# literal run of 4 bytes.
high = bytes([3, 0, 0, 1, 1])
low = bytes([3, 10, 20, 30, 40])
header = struct.pack("<16I", 2, 64, 64 + len(high), *([0] * 13))
put("dicom_compressed", "rle_2x2", bytes([0, 1, 1]) + header + high + low)
