#!/usr/bin/env python3
"""Write a NIfTI-1 int16 CT (the chest CT of shared/data) as a MetaImage that plastimatch's
DRR ray tracer reads right: HU values, identity direction (the LPS j axis, which runs anterior
in this CT, is flipped to run posterior), grid centre at the origin (the isocentre).
plastimatch ignores direction cosines, so this is how it gets the same geometry as fluoreg.

Usage: ct_to_identity_mha.py CT.nii.gz OUT.mha   (standard library only)
"""
import array
import gzip
import struct
import sys


def main(src, dst):
    opener = gzip.open if src.endswith(".gz") else open
    with opener(src, "rb") as f:
        raw = f.read()
    dim = struct.unpack("<8h", raw[40:56])
    nx, ny, nz = dim[1:4]
    (datatype,) = struct.unpack("<h", raw[70:72])
    if datatype != 4:
        sys.exit(f"{src}: datatype {datatype}: this script handles int16 (4) only")
    pixdim = struct.unpack("<8f", raw[76:108])
    sx, sy, sz = pixdim[1:4]
    offset = int(struct.unpack("<f", raw[108:112])[0])
    slope, inter = struct.unpack("<ff", raw[112:120])
    srow_y = struct.unpack("<4f", raw[296:312])
    data = array.array("h")
    data.frombytes(raw[offset : offset + 2 * nx * ny * nz])
    if sys.byteorder != "little":
        data.byteswap()
    if slope not in (0.0, 1.0):
        sys.exit(f"{src}: scl_slope {slope}: this script handles slope 1 only")
    shift = int(round(inter))
    # RAS srow_y > 0 means j runs anterior in RAS, i.e. -y in LPS: flip it to run +y.
    flip_j = srow_y[1] > 0
    out = array.array("h", bytes(2 * nx * ny * nz))
    for k in range(nz):
        for j in range(ny):
            jj = ny - 1 - j if flip_j else j
            src_row = (k * ny + j) * nx
            dst_row = (k * ny + jj) * nx
            out[dst_row : dst_row + nx] = data[src_row : src_row + nx]
    if shift:
        out = array.array("h", (v + shift for v in out))
    origin = [-(n - 1) / 2 * s for n, s in ((nx, sx), (ny, sy), (nz, sz))]
    header = (
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\n"
        f"Offset = {origin[0]} {origin[1]} {origin[2]}\nCenterOfRotation = 0 0 0\n"
        f"ElementSpacing = {sx} {sy} {sz}\nDimSize = {nx} {ny} {nz}\n"
        "ElementType = MET_SHORT\nElementDataFile = LOCAL\n"
    )
    with open(dst, "wb") as f:
        f.write(header.encode())
        f.write(out.tobytes())


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
