"""Segmentation: RGB frames -> per-pixel Cityscapes trainIds (0..18, 255 = void).

``base`` holds the segmenter protocol, the relevant-class mask and the colours; ``scores``
turns class scores into labels and the relevant probability; ``net`` runs a network over a
chunk; ``registry`` names the ``--segmenter`` kinds (nothing heavy imported); ``build`` turns
a spec into a ready segmenter (the runner itself comes from :mod:`cornermine.models.builder`).
"""
