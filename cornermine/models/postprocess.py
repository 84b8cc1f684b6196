"""The segmenter's post-processing as part of its network, so that an exported runtime
(OpenVINO, ONNX Runtime) computes it inside the compiled graph and hands over small maps.

:class:`LabelsAndRelevance` wraps a network that returns (N, C, H, W) float32 logits (or
(logits, features)) and returns, from the same forward pass:

* ``labels``: (N, H, W) uint8, the index of the largest logit (first one on ties, as
  ``torch.argmax`` and :func:`cornermine.segment.scores.labels_and_relevant_probability`);
* ``relevant``: (N, H, W) float32, the softmax mass of the relevant outputs (a 0/1 weight per
  output, baked into the graph);
* the features unchanged, where the network gives them.

So instead of 20 channels of float32 logits (10 MiB a 512x256 frame) Python receives 0.6 MiB.
The probability stays float32: as float16 it would save another 0.25 MiB a frame but round
by up to 2.4e-4, which moves the soft-relevance columns; the relevant mask is the class map
through a 256-entry table, cheaper in Python than as a third output.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class LabelsAndRelevance(nn.Module):
    """(N, 3, h, w) -> (labels (N, H, W) uint8, relevant probability (N, H, W) float32[,
    features]) of ``net``, whose logits have C <= 256 outputs; ``relevant[c]``: whether output
    c counts as relevant; ``features``: ``net`` returns (logits, features)."""

    def __init__(self, net: nn.Module, relevant: Sequence[bool], features: bool = False) -> None:
        super().__init__()
        if len(relevant) > 256:
            raise ValueError(f"{len(relevant)} outputs do not fit uint8 labels")
        self.net, self.features = net, features
        weight = torch.tensor([1.0 if r else 0.0 for r in relevant], dtype=torch.float32)
        self.register_buffer("weight", weight.reshape(1, -1, 1, 1))

    def forward(self, x: torch.Tensor):
        out = self.net(x)
        logits = out[0] if self.features else out
        labels = torch.argmax(logits, dim=1).to(torch.uint8)
        # the softmax's mass as the numpy path sums it: exp(logit - max), largest term 1
        terms = torch.exp(logits - logits.amax(dim=1, keepdim=True))
        relevant = (terms * self.weight).sum(dim=1) / terms.sum(dim=1)
        return (labels, relevant, out[1]) if self.features else (labels, relevant)
