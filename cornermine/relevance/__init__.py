"""Relevance: which pixels count, beyond the paper's hard mask.

``maps`` is the pure maths (soft, temporally consistent and static-pixel maps); ``video``
carries one video's relevance across chunks; ``keyframes`` is ``--seg-every K``;
``ignore`` reads ignore masks and estimates the static pixels (ego vehicle, overlays);
``preview`` is ``cornermine segment`` (class-map previews, ignored pixels outlined).
"""
