#!/usr/bin/env python3
"""Rewrite the images of a `fluoreg simulate` folder as 16-bit PNGs that state nothing (a float
line-integral TIFF rescaled to 0..65535, a raw-count PNG as it is) and write DIR/plain.toml: the
case without `intensity` keys or masks. Usage: plain_png.py DIR   (numpy, SimpleITK)"""
import os
import re
import sys

import numpy as np
import SimpleITK as sitk



def write_plain(folder, convert, suffix):
    """Each view image NAME of the folder's case as NAME_SUFFIX.png, 16 bits, from
    `convert(name, pixels)`; DIR/plain.toml the case naming them, without `intensity` keys or
    masks."""
    case = open(os.path.join(folder, "case.toml")).read()
    for name in sorted(os.listdir(folder)):
        if name.endswith("_mask.png") or not (name.endswith(".tif") or name.endswith(".png")):
            continue
        a = sitk.GetArrayFromImage(sitk.ReadImage(os.path.join(folder, name))).astype(np.float64)
        out = name.rsplit(".", 1)[0] + f"_{suffix}.png"
        pixels = np.clip(np.round(convert(name, a)), 0, 65535).astype(np.uint16)
        sitk.WriteImage(sitk.GetImageFromArray(pixels), os.path.join(folder, out))
        case = case.replace(f'"{name}"', f'"{out}"')
    case = re.sub(r"(?m)^intensity = .*\n", "", case)
    case = re.sub(r"(?m)^mask = .*\n", "", case)
    with open(os.path.join(folder, "plain.toml"), "w") as f:
        f.write(case)


def rescaled(name, a):
    """A float TIFF's line integrals onto 0..65535; a PNG's counts as they are."""
    if name.endswith(".tif"):
        return (a - a.min()) / (a.max() - a.min()) * 65535.0
    return a


if __name__ == "__main__":
    write_plain(sys.argv[1], rescaled, "plain")
