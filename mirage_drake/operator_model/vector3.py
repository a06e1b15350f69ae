"""Small 3-vector helpers for the operator model's per-sample geometry.

``np.cross`` handles arrays of any shape and costs about 20 us per call; the operator calls it
several times per headset sample. ``Cross3`` computes the same products in the same order
(bit for bit the same result) for one pair of 3-vectors.
"""

from __future__ import annotations

import numpy as np


def Cross3(a, b) -> np.ndarray:
    """a x b for two 3-vectors (sequences or arrays), as ``np.cross`` computes it."""
    a0, a1, a2 = (float(v) for v in a)
    b0, b1, b2 = (float(v) for v in b)
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
