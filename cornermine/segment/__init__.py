"""Segmentation: RGB frames -> per-pixel Cityscapes trainIds (0..18, 255 = void).

``base`` holds the segmenter protocol, the relevant-class mask and the colours; ``net``
runs a network over a chunk; ``build`` turns a ``--segmenter`` spec into a ready
segmenter (the runner itself comes from :mod:`cornermine.models`); ``preview`` is
``cornermine segment``.
"""
