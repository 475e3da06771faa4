#!/usr/bin/env python3
"""Relative RMS difference of fluoreg DRRs (.mha, float32) against plastimatch's (.pfm).

plastimatch writes its DRR in PFM (header "Pf", size, scale < 0 = little endian), rows in
the same order as fluoreg's (row 0 superior: checked, the flipped order differs by 40 %), in
line-integral units of mu per cm, so its values are multiplied by 10 to compare with
fluoreg's mu per mm. The figure is sqrt(sum (a - r)^2 / sum r^2) over the pixels the volume
covers (reference above 1e-3). Standard library only.

Usage: compare_drr.py PLASTIMATCH.pfm FLUOREG.mha [MORE.mha ...]
"""
import math
import struct
import sys


def read_pfm(path):
    data = open(path, "rb").read()
    magic, size, scale, body = data.split(b"\n", 3)
    if magic != b"Pf":
        sys.exit(f"{path}: expected a greyscale PFM (Pf)")
    w, h = map(int, size.split())
    order = "<" if float(scale) < 0 else ">"
    return w, h, struct.unpack(order + "f" * (w * h), body[: 4 * w * h])


def read_mha(path):
    data = open(path, "rb").read()
    marker = b"ElementDataFile = LOCAL\n"
    at = data.index(marker) + len(marker)
    n = (len(data) - at) // 4
    return struct.unpack("<" + "f" * n, data[at:])


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    w, h, ref = read_pfm(sys.argv[1])
    ref = [10.0 * r for r in ref]
    for path in sys.argv[2:]:
        img = read_mha(path)
        if len(img) != w * h:
            sys.exit(f"{path}: {len(img)} pixels, plastimatch's DRR has {w} x {h}")
        num = den = 0.0
        covered = 0
        for a, r in zip(img, ref):
            if r > 1e-3:
                num += (a - r) ** 2
                den += r * r
                covered += 1
        print(f"{path}: relative RMS {math.sqrt(num / den):.2e} over {covered} pixels")


if __name__ == "__main__":
    main()
