#!/usr/bin/env python3
"""Turn the line-integral DRRs of a `fluoreg simulate --drr-noise 0` folder into processed
radiographs by bench/peers/realistic_peer.py's chain (not fluoreg's simulator: beam hardening,
box scatter, Poisson noise, two-scale range compression, gamma, black collimation, burned-in
text), saved as 16-bit PNGs that state nothing, and write DIR/plain.toml: the case without any
`intensity` key or mask, as a user's would be.
Usage: peer_process.py DIR SEED   (numpy, SimpleITK)
"""
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "peers"))
sys.path.insert(0, os.path.dirname(__file__))
import plain_png  # noqa: E402
import realistic_peer  # noqa: E402


def main(folder, seed):
    process = realistic_peer.processed(np.random.default_rng(seed))
    # The line-integral TIFFs only (a --drr-noise folder holds nothing else).
    plain_png.write_plain(folder, lambda name, a: process(a), "peer")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
