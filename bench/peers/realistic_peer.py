#!/usr/bin/env python3
"""Processed radiographs made without fluoreg's simulator, to check that registration does not
depend on its details: plastimatch renders the line integrals (make_xa.py's geometry), and this
script applies its own chain, every stage a different model from fluoreg::simulate's: a
saturating beam-hardening curve, scatter as a box-filtered fraction of the transmission,
Poisson noise, a two-scale dynamic-range compression with edge boost (not an unsharp mask),
a gamma tone curve, a BLACK collimated border of unequal widths and burned-in white text.
Usage: realistic_peer.py CT_IDENTITY.mha OUT_DIR SEED NAME:PRIMARY:SECONDARY [...]  (numpy, pydicom)
"""
import sys

import numpy as np

import make_xa


def box(image, r):
    """Mean over a (2r+1)^2 window, edges replicated (summed-area table)."""
    p = np.pad(image, r + 1, mode="edge")
    c = p.cumsum(0).cumsum(1)
    n = 2 * r + 1
    s = c[n:, n:] - c[:-n, n:] - c[n:, :-n] + c[:-n, :-n]
    h, w = image.shape
    return s[:h, :w] / (n * n)


def processed(rng):
    def process(line_integral):
        l_eff = line_integral / (1.0 + 0.05 * line_integral)   # beam hardening
        t = np.exp(-l_eff)
        t = t + 0.8 * box(t, 30)                                 # scatter, SPR about 0.8
        n0 = 3000.0
        counts = rng.poisson(n0 * t).astype(float)
        log = -np.log(np.maximum(counts, 0.5) / (1.8 * n0))
        low = box(log, 15)
        y = 0.4 * low + 2.0 * (log - low)                       # range compression + edges
        lo, hi = np.percentile(y, [0.5, 99.5])
        y = np.clip((y - lo) / (hi - lo), 0.0, 1.0) ** 0.7 * 60000.0
        h, w = y.shape
        y[: int(0.09 * h), :] = 0.0                              # black collimation
        y[h - int(0.05 * h):, :] = 0.0
        y[:, : int(0.07 * w)] = 0.0
        y[:, w - int(0.11 * w):] = 0.0
        for k in range(6):                                       # burned-in text
            x0 = int(0.15 * w) + k * 7
            y[int(0.84 * h): int(0.84 * h) + 6, x0: x0 + 4] = 65535.0
        y[int(0.14 * h): int(0.14 * h) + 9, int(0.75 * w): int(0.75 * w) + 3] = 65535.0
        return y
    return process


if __name__ == "__main__":
    ct, out_dir, seed = sys.argv[1], sys.argv[2], int(sys.argv[3])
    rng = np.random.default_rng(seed)
    for spec in sys.argv[4:]:
        name, a, b = spec.split(":")
        make_xa.view(ct, out_dir, name, float(a), float(b), processed(rng))
