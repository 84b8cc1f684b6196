"""The object detector and its tracker: YOLOX-nano boxes per frame, tracked through the video.

``boxes`` (pure maths: letterbox, YOLOX decoding, IoU, NMS), ``kalman`` (pure maths: the
constant-velocity Kalman filter on box centre and size, the ego-motion warp of its prediction,
the innovation's Mahalanobis distance), ``tracker`` (a ByteTrack-style tracker over them, its
state as plain data so that a resumed scan continues it exactly), ``runner`` (the detector
network under OpenVINO: batch inference, decoding, NMS) and ``registry`` (the ``--detector``
names, nothing heavy imported).
"""
