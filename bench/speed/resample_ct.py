#!/usr/bin/env python3
"""Resample a CT to isotropic voxels of a given size (the held-out kind of CT for the speed
benchmarks: coarser voxels than the chest CT's, a smaller grid). Linear interpolation after a
Gaussian anti-aliasing blur of sigma = half the new voxel, air (-1000 HU) outside.

    python3 bench/speed/resample_ct.py IN OUT VOXEL_MM

Needs SimpleITK (pip install SimpleITK)."""
import sys

import SimpleITK as sitk


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    src, dst, voxel = sys.argv[1], sys.argv[2], float(sys.argv[3])
    image = sitk.ReadImage(src, sitk.sitkFloat32)
    spacing = image.GetSpacing()
    size = [int(round(n * s / voxel)) for n, s in zip(image.GetSize(), spacing)]
    sigma = [max(0.0, (voxel**2 - s**2)) ** 0.5 / 2.0 for s in spacing]
    smoothed = sitk.SmoothingRecursiveGaussian(image, sigma) if max(sigma) > 0 else image
    out = sitk.Resample(
        smoothed,
        size,
        sitk.Transform(),
        sitk.sitkLinear,
        image.GetOrigin(),
        [voxel] * 3,
        image.GetDirection(),
        -1000.0,
        sitk.sitkFloat32,
    )
    sitk.WriteImage(out, dst)
    print(f"{src}: {image.GetSize()} voxels of {spacing} mm -> {dst}: {tuple(size)} of {voxel} mm")


if __name__ == "__main__":
    main()
