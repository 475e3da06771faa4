#!/usr/bin/env python3
"""Case K's true pose and start (TX,TY,TZ,RX,RY,RZ; mm, degrees) for bench/intensity/detect.sh:
a true pose within 10 mm and 5 degrees of the isocentre placement, a start 13-19 mm and 2-4
degrees away from it in a random direction (about 15-25 mm mTRE), seeded by K."""
import math
import random
import sys

rng = random.Random(1000 + int(sys.argv[1]))


def direction():
    while True:
        v = [rng.uniform(-1, 1) for _ in range(3)]
        n = math.sqrt(sum(x * x for x in v))
        if 0.1 < n <= 1:
            return [x / n for x in v]


truth = [rng.uniform(-10, 10) for _ in range(3)] + [rng.uniform(-5, 5) for _ in range(3)]
t, r = rng.uniform(13, 19), rng.uniform(2, 4)
start = [a + t * d for a, d in zip(truth[:3], direction())] + [
    a + r * d for a, d in zip(truth[3:], direction())
]
print(",".join(f"{v:.2f}" for v in truth), ",".join(f"{v:.2f}" for v in start))
