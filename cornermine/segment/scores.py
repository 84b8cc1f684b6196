"""Class scores -> labels and the probability of a relevant class, as pure functions on arrays.

Shapes: N frames, C model outputs, H x W the analysis grid.
"""

from __future__ import annotations

import numpy as np


def labels_and_relevant_probability(scores: np.ndarray, relevant_outputs: np.ndarray | None,
                                    *, logits: bool = True, n_summed: int = 1
                                    ) -> tuple[np.ndarray, np.ndarray | None]:
    """((N, H, W) argmax output index, (N, H, W) float32 relevant probability or None).

    One pass over the C outputs gives both the argmax (the first maximum wins, as in
    ``torch.argmax``; uint8 when C <= 256) and the softmax's running maximum, which a second
    pass reuses; :func:`relevant_probability` documents the probability. It works channel by
    channel on (N, H, W) planes because a reduction over axis 1 of an (N, C, H, W) array is a
    strided walk (torch's argmax takes about 4x as long at 19 x 256 x 512 on a 2-core CPU).
    relevant_outputs None: the argmax only.
    """
    s = np.asarray(scores, dtype=np.float32)
    best = s[:, 0].copy()
    idx = np.zeros(best.shape, dtype=np.uint8 if s.shape[1] <= 256 else np.int32)
    for c in range(1, s.shape[1]):
        idx[s[:, c] > best] = c
        np.maximum(best, s[:, c], out=best)
    if relevant_outputs is None:
        return idx, None
    rel = np.asarray(relevant_outputs, dtype=bool)
    mass = np.zeros(best.shape, dtype=np.float32)
    if not logits:
        for c in np.flatnonzero(rel):
            mass += s[:, c]
        return idx, mass / np.float32(n_summed)
    total, term = np.zeros_like(mass), np.empty_like(mass)
    for c in range(s.shape[1]):  # stable: the largest term is exp(0) = 1
        np.exp(np.subtract(s[:, c], best, out=term), out=term)
        total += term
        if rel[c]:
            mass += term
    return idx, np.divide(mass, total, out=mass)
