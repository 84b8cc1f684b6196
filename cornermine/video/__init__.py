"""Videos: discovery in an archive, content identity, streaming decode.

``discover`` walks roots into :class:`~cornermine.video.discover.VideoRef` s; ``identity``
fingerprints a video by content; ``decode`` probes and decodes one video in chunks, so
memory stays flat however long it is.
"""
