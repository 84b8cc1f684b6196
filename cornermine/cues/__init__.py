"""What objects and the camera do, beyond the pixel error: per-frame cues computed from the class
maps and the optical flow the scan already has.

``objects`` tracks the connected components of the relevant mask with the flow and scores how
far each object departs from its own recent track (pure maths on arrays, no I/O);
``semantic`` and ``features`` compare frame t with frame t-1 carried by the flow, on the
class maps and on the segmenter's own features.
"""
