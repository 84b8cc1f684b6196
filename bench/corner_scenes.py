"""Scenes and events of the synthetic corner-case bench (``synthetic_corner_cases.py``).

A clip is a background (a stretch of a real video, or a procedural road scene
with its own brightness, texture, sensor noise and speed, optionally seen past
a hood with a wiper) with one car of ordinary traffic ahead for its whole length
and a sequence of inserted events, one per kind, in random order.

Positives (``POSITIVE_KINDS``), each labelled from its first abnormal frame to
``LABEL_AFTER`` frames after the abnormal part (the normal motion before and after is
``CONTEXT_KIND``, a negative):

* ``relevant``: a car appears suddenly low in the image and moves erratically, then
  vanishes (labelled from its first frame to the frame after it vanished);
* ``fall``: a pedestrian or cyclist crossing at constant velocity falls: within 1-2
  frames it turns 70-90 degrees and drops to the ground, then lies there while the
  camera approaches it;
* ``stop``: a car or pedestrian crossing at constant velocity stops dead within a
  frame, then stays where it stopped while the camera approaches it;
* ``touch``: two road users converge from both sides at constant velocity and touch;
  one jolts back (faster, turning), the other carries on;
* ``cutin``: a car entering slowly at the side cuts in front, close, within 2-3
  frames, then carries on across at a normal lateral speed.

Negatives (``NEGATIVE_KINDS``):

* ``constvel``: a car enters from one side and crosses at constant velocity;
* ``occlusion``: a large vehicle passes close by at constant velocity;
* ``shake``: the camera jitters for 3-5 frames;
* ``shadow``: a vehicle-shaped shadow flickers on the road (no object in view);
* ``exposure``: the brightness ramps over 2-4 frames, then snaps back;
* ``wiper`` (hood clips only): the wiper bar sweeps over the image;
* ``dense``: 3-5 road users cross at once, each at its own constant velocity and
  constant size, some near;
* ``overtake``: a cyclist at the roadside, overtaken at a normal relative speed: it
  fades in far ahead and drifts smoothly backwards and outwards, growing, until it
  leaves at the side;
* ``turn``: the car ahead changes lane: a smooth lateral move with a smooth change of
  its width (its side turning into view and back).

Objects that the camera approaches (``overtake``, and what has fallen or stopped)
move as the image of a ground point approached at constant speed: magnified about
the vanishing point, by 1 / (1 - q t), until they leave the frame.

Frames are RGB uint8 (H, W, 3). Every random choice comes from the generator
passed in, so a seed fixes every clip.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cornermine.video.decode import iter_chunks
from cornermine.video.discover import discover

POSITIVE_KINDS = ("relevant", "fall", "stop", "touch", "cutin")
NEGATIVE_KINDS = ("constvel", "occlusion", "shake", "shadow", "exposure", "wiper", "dense", "overtake", "turn")
KINDS = POSITIVE_KINDS + NEGATIVE_KINDS
# The object-behaviour kinds: each seed spreads these over its clips instead of putting
# all into every clip (synthetic_corner_cases.plan_clips), to keep the scan short.
BEHAVIOUR_KINDS = ("dense", "overtake", "turn", "fall", "stop", "touch", "cutin")
# Frames of a positive event before its abnormal part begins and after its label ends
# (normal motion of the same object): negative context, not positive.
CONTEXT_KIND = "context"
LABEL_AFTER = 3  # frames labelled positive after the abnormal part of a behaviour


@dataclass(frozen=True)
class Camera:
    """A procedural road scene's look. brightness: multiplier of the grey levels;
    noise: sensor noise sigma in grey levels; texture: contrast of road and verge
    texture in grey levels; speed: ground-plane metres per frame; hood: a visible
    hood and wiper."""

    name: str
    brightness: float
    noise: float
    texture: float
    speed: float
    hood: bool = False


# Five cameras of different baseline error (noise, texture, speed) and brightness.
CAMERAS = (
    Camera("synth-clean-day", 1.0, 0.0, 10.0, 1.0),
    Camera("synth-dusk-noisy", 0.5, 8.0, 20.0, 1.0),
    Camera("synth-textured-fast", 1.1, 2.0, 50.0, 2.0),
    Camera("synth-hood", 0.9, 3.0, 25.0, 1.2, hood=True),
    Camera("synth-rain-noise", 0.8, 14.0, 15.0, 0.8),
)


# --- sprites ---------------------------------------------------------------------

def cutout_sprite(video: Path, frame: int, box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (h, w, 3) uint8, alpha (h, w) float32) of the object in ``box`` of one frame.

    The outline comes from GrabCut initialised with the box (OpenCV's RNG seeded,
    so it is the same every time), softened by a 1-pixel-sigma blur.
    """
    ref = discover([video])[0]
    rgb = next(c.rgb[frame - c.frame[0]] for c in iter_chunks(ref, batch=32) if frame in c.frame)
    x0, y0, x1, y1 = box
    pad = 12
    X0, Y0 = max(0, x0 - pad), max(0, y0 - pad)
    crop = np.ascontiguousarray(rgb[Y0:y1 + pad, X0:x1 + pad])
    mask = np.zeros(crop.shape[:2], np.uint8)
    cv2.setRNGSeed(0)
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(cv2.cvtColor(crop, cv2.COLOR_RGB2BGR), mask, (x0 - X0, y0 - Y0, x1 - x0, y1 - y0),
                bgd, fgd, 5, cv2.GC_INIT_WITH_RECT)
    alpha = np.isin(mask, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.float32)
    alpha = cv2.GaussianBlur(alpha, (0, 0), 1.0)
    ys, xs = np.nonzero(alpha > 0.5)
    sl = np.s_[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    return crop[sl], alpha[sl]


def drawn_sprite(width: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """A car-like shape seen from behind (body, rear window, lights, plate, tyres),
    for when no cut-out source video is available."""
    h = int(width * 0.55)
    img = np.zeros((h, width, 3), np.uint8)
    a = np.zeros((h, width), np.uint8)
    body = (np.array([[0.03, 0.45], [0.15, 0.08], [0.85, 0.08], [0.97, 0.45], [0.97, 0.88],
                      [0.03, 0.88]]) * [width, h]).astype(np.int32)
    cv2.fillPoly(img, [body], (150, 20, 25))
    cv2.fillPoly(a, [body], 255)
    window = (np.array([[0.2, 0.14], [0.8, 0.14], [0.88, 0.42], [0.12, 0.42]]) * [width, h]).astype(np.int32)
    cv2.fillPoly(img, [window], (40, 45, 55))
    for x in (0.06, 0.78):
        cv2.rectangle(img, (int(x * width), int(0.5 * h)), (int((x + 0.16) * width), int(0.62 * h)), (230, 30, 20), -1)
    cv2.rectangle(img, (int(0.4 * width), int(0.62 * h)), (int(0.6 * width), int(0.74 * h)), (235, 235, 235), -1)
    for x in (0.06, 0.76):
        cv2.rectangle(img, (int(x * width), int(0.84 * h)), (int((x + 0.18) * width), h - 1), (20, 20, 20), -1)
        cv2.rectangle(a, (int(x * width), int(0.84 * h)), (int((x + 0.18) * width), h - 1), 255, -1)
    return img, a.astype(np.float32) / 255.0


def _sketch(h: int, w: int):
    """(rgb canvas, alpha canvas, pt, line) for drawing a sprite in fractions of its size:
    ``pt(x, y)`` is the pixel at fractions x, y; ``line(p0, p1, colour, width)`` draws on both
    canvases (colour on the rgb one, opaque on the alpha one), width a fraction of the height."""
    img = np.zeros((h, w, 3), np.uint8)
    a = np.zeros((h, w), np.uint8)

    def pt(x, y):
        return int(x * w), int(y * h)

    def line(p0, p1, colour, width):
        for canvas, c in ((img, colour), (a, 255)):
            cv2.line(canvas, pt(*p0), pt(*p1), c, max(1, int(width * h)), cv2.LINE_AA)

    return img, a, pt, line


def drawn_cyclist(height: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """A cyclist seen from the side, facing right (wheels, frame, rider in a yellow
    jacket and a helmet), (rgb (h, w, 3) uint8, alpha (h, w) float32): the drawn
    road user for when no segmented rider is available."""
    h, w = height, int(height * 1.05)
    img, a, pt, line = _sketch(h, w)

    r = 0.19
    for x in (0.2, 0.8):  # tyres, rims and hubs
        for canvas, c in ((img, (25, 25, 25)), (a, 255)):
            cv2.circle(canvas, pt(x, 1 - r - 0.01), int(r * h), c, max(2, int(0.045 * h)), cv2.LINE_AA)
        cv2.circle(img, pt(x, 1 - r - 0.01), int(0.6 * r * h), (140, 140, 145), 1, cv2.LINE_AA)
    hub_r, hub_f, seat, bar, crank = (0.2, 0.8), (0.8, 0.8), (0.4, 0.5), (0.72, 0.45), (0.47, 0.8)
    for p0, p1 in ((hub_r, seat), (seat, crank), (crank, hub_r), (seat, bar), (crank, bar), (bar, hub_f)):
        line(p0, p1, (30, 70, 170), 0.03)
    line((0.36, 0.47), (0.46, 0.47), (20, 20, 20), 0.04)  # saddle
    line((0.68, 0.42), (0.76, 0.4), (20, 20, 20), 0.035)  # handlebar
    line((0.41, 0.46), (0.55, 0.66), (40, 40, 60), 0.08)  # thigh
    line((0.55, 0.66), (0.5, 0.84), (40, 40, 60), 0.065)  # shin
    line((0.41, 0.46), (0.55, 0.16), (215, 175, 30), 0.13)  # torso
    line((0.55, 0.18), (0.72, 0.41), (215, 175, 30), 0.06)  # arm
    for canvas, c in ((img, (205, 160, 130)), (a, 255)):
        cv2.circle(canvas, pt(0.6, 0.09), int(0.075 * h), c, -1, cv2.LINE_AA)  # head
    cv2.ellipse(img, pt(0.59, 0.07), (int(0.08 * h), int(0.055 * h)), 0, 180, 360, (200, 30, 30), -1)  # helmet
    return img, a.astype(np.float32) / 255.0


def drawn_person(height: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """A pedestrian seen from the front (head, blue coat, arms, dark trousers, shoes),
    (rgb (h, w, 3) uint8, alpha (h, w) float32)."""
    h, w = height, int(height * 0.42)
    img, a, pt, line = _sketch(h, w)

    for x in (0.38, 0.62):
        line((x, 0.52), (x + (x - 0.5) * 0.4, 0.95), (45, 45, 55), 0.07)  # legs
        line((x + (x - 0.5) * 0.4 - 0.06, 0.97), (x + (x - 0.5) * 0.4 + 0.06, 0.97), (20, 20, 20), 0.04)
    torso = (np.array([[0.22, 0.17], [0.78, 0.17], [0.74, 0.56], [0.26, 0.56]]) * [w, h]).astype(np.int32)
    cv2.fillPoly(img, [torso], (40, 70, 160))
    cv2.fillPoly(a, [torso], 255)
    for x in (0.16, 0.84):
        line((0.5 + (x - 0.5) * 0.75, 0.2), (x, 0.5), (40, 70, 160), 0.05)  # arms
    for canvas, c in ((img, (205, 160, 130)), (a, 255)):
        cv2.circle(canvas, pt(0.5, 0.08), int(0.07 * h), c, -1, cv2.LINE_AA)
    cv2.ellipse(img, pt(0.5, 0.06), (int(0.07 * h), int(0.045 * h)), 0, 180, 360, (50, 35, 25), -1)  # hair
    return img, a.astype(np.float32) / 255.0


def class_cutout(rgb: np.ndarray, labels: np.ndarray, class_ids: tuple[int, ...],
                 box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(rgb (h, w, 3), alpha (h, w) float32) of a segmented road user: the largest
    8-connected component of pixels labelled one of ``class_ids`` with a pixel inside
    ``box`` (x0, y0, x1, y1, pixels of ``rgb``), its alpha the class mask softened by a
    1-pixel-sigma blur, cropped to it. labels: (H, W) trainIds at the size of ``rgb``.
    Raises ValueError when the box holds none of those classes."""
    x0, y0, x1, y1 = box
    mask = np.isin(labels, class_ids).astype(np.uint8)
    _n, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    inside = np.unique(comp[y0:y1, x0:x1])
    inside = inside[inside > 0]
    if not len(inside):
        raise ValueError(f"no pixel of classes {class_ids} in box {box}")
    best = int(inside[np.argmax(stats[inside, cv2.CC_STAT_AREA])])
    alpha = cv2.GaussianBlur((comp == best).astype(np.float32), (0, 0), 1.0)
    return _trim(rgb, alpha)


def segmented_sprite(video: Path, frame: int, box: tuple[int, int, int, int], class_ids: tuple[int, ...],
                     segmenter, seg_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`class_cutout` of one frame of ``video``, its labels from ``segmenter``
    (a ``cornermine.segment`` segmenter) at ``seg_hw`` (height, width), resized (nearest)
    to the frame."""
    ref = discover([video])[0]
    rgb = next(c.rgb[frame - c.frame[0]] for c in iter_chunks(ref, batch=32) if frame in c.frame)
    labels = segmenter.segment(rgb[None], seg_hw)[0]
    labels = cv2.resize(labels, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_NEAREST)
    return class_cutout(rgb, labels, class_ids, box)


def _trim(rgb: np.ndarray, alpha: np.ndarray, floor: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """The sprite cropped to the box where alpha exceeds ``floor``."""
    ys, xs = np.nonzero(alpha > floor)
    sl = np.s_[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    return np.ascontiguousarray(rgb[sl]), np.ascontiguousarray(alpha[sl])


@dataclass(frozen=True, eq=False)
class Sprites:
    """The road users pasted into the clips, each (rgb (h, w, 3) uint8, alpha (h, w)
    float32): ``car`` seen from behind, ``rider`` (a cyclist or motorcyclist from the
    side), ``person`` (a pedestrian); ``name`` says where each came from."""

    car: tuple[np.ndarray, np.ndarray]
    rider: tuple[np.ndarray, np.ndarray]
    person: tuple[np.ndarray, np.ndarray]
    name: str = ""


def drawn_sprites() -> Sprites:
    return Sprites(drawn_sprite(), drawn_cyclist(), drawn_person(), "drawn car, cyclist and pedestrian")


def at_scale(sprite: np.ndarray, alpha: np.ndarray, factor: float) -> tuple[np.ndarray, np.ndarray]:
    """The sprite resized by ``factor`` (at least 2x2 pixels)."""
    w = max(2, round(alpha.shape[1] * factor))
    h = max(2, round(alpha.shape[0] * factor))
    interp = cv2.INTER_AREA if factor < 1 else cv2.INTER_LINEAR
    return cv2.resize(sprite, (w, h), interpolation=interp), cv2.resize(alpha, (w, h), interpolation=interp)


def rotated(sprite: np.ndarray, alpha: np.ndarray, degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """The sprite turned by ``degrees`` (counter-clockwise in the image) on a canvas
    large enough to hold it, cropped to its new outline."""
    h, w = alpha.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), degrees, 1.0)
    c, s = abs(m[0, 0]), abs(m[0, 1])
    nw, nh = math.ceil(h * s + w * c), math.ceil(h * c + w * s)
    m[0, 2] += nw / 2 - w / 2
    m[1, 2] += nh / 2 - h / 2
    rgb = cv2.warpAffine(sprite, m, (nw, nh), flags=cv2.INTER_LINEAR, borderValue=0)
    a = cv2.warpAffine(alpha, m, (nw, nh), flags=cv2.INTER_LINEAR, borderValue=0)
    return _trim(rgb, a)


def scaled(sprite: np.ndarray, alpha: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The sprite resized to ``width`` pixels (aspect kept)."""
    h = max(2, round(width * alpha.shape[0] / alpha.shape[1]))
    return (cv2.resize(sprite, (width, h), interpolation=cv2.INTER_AREA),
            cv2.resize(alpha, (width, h), interpolation=cv2.INTER_AREA))


def paste(frame: np.ndarray, sprite: np.ndarray, alpha: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """Alpha-blend ``sprite`` centred at (cx, cy) pixels into a copy of ``frame`` (clipped)."""
    out = frame.astype(np.float32)
    h, w = alpha.shape
    x0, y0 = round(cx - w / 2), round(cy - h / 2)
    fx0, fy0 = max(0, x0), max(0, y0)
    fx1, fy1 = min(frame.shape[1], x0 + w), min(frame.shape[0], y0 + h)
    if fx1 <= fx0 or fy1 <= fy0:
        return frame
    a = alpha[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0, None]
    s = sprite[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0].astype(np.float32)
    out[fy0:fy1, fx0:fx1] = a * s + (1 - a) * out[fy0:fy1, fx0:fx1]
    return out.round().astype(np.uint8)


# --- backgrounds ------------------------------------------------------------------

def real_frames(video: Path, first: int, n: int):
    """Yield RGB frames first .. first+n-1 of a real video."""
    ref = discover([video])[0]
    for chunk in iter_chunks(ref, batch=16):
        for f, rgb in zip(chunk.frame.tolist(), chunk.rgb):
            if first <= f < first + n:
                yield rgb
            elif f >= first + n:
                return


def _value_noise(rng: np.random.Generator, shape: tuple[int, int], cells: tuple[int, int]) -> np.ndarray:
    """Smooth noise in [-1, 1], (H, W) float32: random values on a coarse grid, cubic-upsampled."""
    coarse = rng.uniform(-1, 1, cells).astype(np.float32)
    return np.clip(cv2.resize(coarse, shape[::-1], interpolation=cv2.INTER_CUBIC), -1, 1)


class RoadScene:
    """A procedural straight road seen from a car moving forward (perspective ground
    plane with lane dashes and a textured verge, a sky gradient), rendered at
    (width, height). The ground texture lives in world coordinates, so its image
    motion is that of real ego motion: slow near the horizon, fast at the bottom."""

    def __init__(self, cam: Camera, rng: np.random.Generator, width: int = 640, height: int = 360):
        self.cam, self.w, self.h = cam, width, height
        self.horizon = int(0.45 * height)
        self.tex = _value_noise(rng, (512, 256), (64, 32)) + 0.5 * _value_noise(rng, (512, 256), (256, 128))
        self.verge = _value_noise(rng, (512, 256), (128, 64))
        self.sky = np.linspace(205, 150, self.horizon, dtype=np.float32)[:, None]
        self.tint = rng.uniform(0.9, 1.1, 3).astype(np.float32)
        ys = np.arange(self.horizon + 1, height, dtype=np.float32)
        self.depth = 1.6 * 0.9 * height / (ys - self.horizon)  # metres, camera 1.6 m high
        self.lateral = (np.arange(width, dtype=np.float32) - width / 2) / (0.9 * height)

    def frame(self, t: int, noise_rng: np.random.Generator) -> np.ndarray:
        c = self.cam
        z = self.depth[:, None] + c.speed * t  # (rows, 1) metres along the road
        x = self.lateral[None, :] * self.depth[:, None]  # (rows, W) metres sideways
        ti = (np.floor(z * 8) % 512).astype(np.int32)
        tj = (np.floor((x + 40.0) * 8) % 256).astype(np.int32)  # no wrap near the lane centre
        road = 95 + c.texture * 0.5 * self.tex[ti, tj]
        verge = 110 + c.texture * self.verge[ti, tj]
        dash = (np.abs(np.abs(x) - 1.8) < 0.08) & ((z % 9.0) < 3.0)
        edge = np.abs(np.abs(x) - 5.4) < 0.1
        ground = np.where(np.abs(x) > 5.5, verge, np.where(dash | edge, 225.0, road))
        grey = np.vstack([np.broadcast_to(self.sky, (self.horizon, self.w)),
                          np.full((1, self.w), 150, np.float32), ground])
        rgb = grey[..., None] * self.tint * c.brightness
        return np.clip(rgb, 0, 255).astype(np.uint8)


def sensor_noise(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """Add Gaussian sensor noise of ``sigma`` grey levels (0 returns the frame)."""
    if sigma <= 0:
        return rgb
    return np.clip(rgb + rng.normal(0, sigma, rgb.shape), 0, 255).astype(np.uint8)


def hood_overlay(w: int, h: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, int]:
    """(rgb, alpha, top row) of a dark hood/dashboard over the bottom 12-18 % of a frame,
    its upper edge curved, with a faint highlight along it."""
    top = int(h * rng.uniform(0.82, 0.88))
    rgb = np.zeros((h, w, 3), np.float32)
    alpha = np.zeros((h, w), np.float32)
    xs = np.arange(w)
    edge = top + (0.04 * h * ((xs - w / 2) / (w / 2)) ** 2).astype(int)
    for x in range(w):
        alpha[edge[x]:, x] = 1.0
        rgb[edge[x]:, x] = 28 + 10 * np.linspace(1, 0, h - edge[x])[:, None]
        rgb[edge[x]:edge[x] + 2, x] = 90
    return rgb.astype(np.uint8), alpha, top


def draw_wiper(rgb: np.ndarray, angle_deg: float, pivot: tuple[int, int]) -> np.ndarray:
    """A dark wiper bar from ``pivot`` at ``angle_deg`` (0 = pointing right)."""
    h, w = rgb.shape[:2]
    length = 1.1 * h
    a = np.deg2rad(angle_deg)
    end = (int(pivot[0] + length * np.cos(a)), int(pivot[1] - length * np.sin(a)))
    out = rgb.copy()
    cv2.line(out, pivot, end, (15, 15, 18), max(3, int(0.018 * w)), cv2.LINE_AA)
    return out


# --- events -----------------------------------------------------------------------

@dataclass(frozen=True)
class Inserted:
    """One inserted event: clip frames ``start..end`` (both included) show it. A positive
    event's label is frames ``label_start..label_end`` (both included): from its first
    abnormal frame to ``LABEL_AFTER`` frames after its abnormal part; None for negatives."""

    clip: str
    kind: str
    start: int
    end: int
    label_start: int | None = None
    label_end: int | None = None


def label_span(e: Inserted) -> tuple[int, int] | None:
    """(first, last) labelled frame of a positive event, None for a negative. A ``relevant``
    event from an older run without a stored label: first visible .. first frame after it."""
    if e.kind not in POSITIVE_KINDS:
        return None
    if e.label_start is None:
        return e.start, e.end + 1
    return e.label_start, e.label_end


def event_length(kind: str, rng: np.random.Generator) -> int:
    """Frames a negative event of ``kind`` lasts (crossing vehicles: until they are out of view)."""
    lo_hi = {"relevant": (6, 11), "constvel": (14, 20), "occlusion": (15, 21), "shake": (3, 6),
             "shadow": (3, 7), "exposure": (2, 5), "wiper": (5, 9), "dense": (18, 25),
             "overtake": (15, 22), "turn": (12, 19)}[kind]
    return int(rng.integers(*lo_hi))


def event_shape(kind: str, rng: np.random.Generator) -> tuple[int, int | None, int]:
    """(frames, onset, labelled frames) of an event of ``kind``: onset is the offset of its
    first abnormal frame from its first frame (None for negatives), labelled frames count
    from there (the abnormal part and ``LABEL_AFTER`` frames after it; ``relevant``: every
    frame and the one after it vanished)."""
    def draw(lo, hi):
        return int(rng.integers(lo, hi))

    if kind == "relevant":
        n = event_length(kind, rng)
        return n, 0, n + 1
    if kind == "fall":  # crossing, falling over 1-2 frames, lying while approached
        lead, drop, tail = draw(5, 9), draw(1, 3), draw(5, 9)
        return lead + drop + tail, lead, drop + LABEL_AFTER
    if kind == "stop":  # crossing, then still from the onset on while approached
        lead, tail = draw(6, 10), draw(6, 10)
        return lead + tail, lead, 1 + LABEL_AFTER
    if kind == "touch":  # converging; contact at the onset
        n = draw(18, 25)
        return n, int(n * rng.uniform(0.35, 0.5)), 1 + LABEL_AFTER
    if kind == "cutin":  # entering slowly, cutting in over 2-3 frames, carrying on across
        lead, cut, out = draw(5, 8), draw(2, 4), draw(10, 14)
        return lead + cut + out, lead, cut + LABEL_AFTER
    return event_length(kind, rng), None, 0


def plan_events(clip: str, kinds: list[str], history: int, rng: np.random.Generator,
                gap: int = 3) -> tuple[list[Inserted], int]:
    """``kinds`` in random order, one after the other after the history, each followed
    by ``gap`` event-free frames (so the frame after an event belongs to no other).
    Returns (events, frames the clip needs)."""
    f = history + 2
    events = []
    for kind in rng.permutation(kinds):
        n, onset, n_label = event_shape(str(kind), rng)
        label = (None, None) if onset is None else (f + onset, f + onset + n_label - 1)
        events.append(Inserted(clip, str(kind), f, f + n - 1, *label))
        f += n + gap
    return events, f


@dataclass
class FramePlan:
    """What to do to each clip frame. pastes: frame -> [(event index, sprite, alpha,
    cx, cy)], painted in order; shadows: frame -> [(event index, mask (H, W) float32,
    darkening factor)]; shakes: frame -> 2x3 affine; gains: frame -> (gain, offset);
    wipers: frame -> angle (degrees); checks: one frame of each event (the middle one;
    a behaviour's first abnormal frame) -> (event index, kind); ahead: the car ahead
    per frame, (sprite, alpha, cx, cy) or None where an event paints it instead."""

    pastes: dict = field(default_factory=dict)
    shadows: dict = field(default_factory=dict)
    shakes: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    wipers: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)
    ahead: list | None = None


def exit_scale(cx: float, base: float, w: float, h: float, wh: tuple[int, int], horizon: float) -> float:
    """The least magnification about the vanishing point (W/2, ``horizon`` row) that puts a
    sprite (centre column cx, bottom row ``base``, w x h pixels) wholly outside the frame:
    the image of a ground object that the camera approaches grows so. inf when it never
    leaves (it straddles the centre column and reaches above the horizon)."""
    W, H = wh
    dx = cx - W / 2
    ways = [(W / 2) / (dx - w / 2) if dx - w / 2 > 0 else math.inf,  # out at the right
            (W / 2) / (-dx - w / 2) if -dx - w / 2 > 0 else math.inf,  # out at the left
            (H - horizon) / (base - horizon - h) if base - horizon - h > 0 else math.inf]  # below
    return min(ways)


def approach_scales(s_exit: float, n: int, first: int = 1) -> np.ndarray:
    """(n,) magnifications at t = first .. first+n-1 of a ground object approached at
    constant speed, depth Z_t = Z_0 (1 - q t), so s_t = 1 / (1 - q t); q is such that the
    object is still in view at t = first+n-1 (s < s_exit) and gone at t = first+n."""
    if not (1 < s_exit < math.inf):
        raise ValueError(f"the object never leaves the frame by approach (exit scale {s_exit})")
    t_out = first + n
    q = (1 - 1 / s_exit) / (t_out - 0.5)
    return 1 / (1 - q * np.arange(first, t_out))


def approached(sprite, alpha, cx: float, base: float, scales: np.ndarray, wh: tuple[int, int],
               horizon: float, size: float = 1.0) -> list[tuple]:
    """(sprite, alpha, cx, cy) per magnification s: the sprite, resized by ``size`` at s = 1
    with its centre column cx and bottom row ``base``, magnified by s about the vanishing
    point (W/2, ``horizon`` row), as a ground object that the camera approaches."""
    W = wh[0]
    out = []
    for s in scales:
        spr, alp = at_scale(sprite, alpha, float(s) * size)
        b = horizon + (base - horizon) * s
        out.append((spr, alp, W / 2 + (cx - W / 2) * s, b - alp.shape[0] / 2))
    return out


def _erratic(n: int, box: tuple[float, float, float, float], step: tuple[float, float],
             rng: np.random.Generator) -> np.ndarray:
    """(n, 2) centres: a random start inside box (x0, x1, y0, y1), then random steps."""
    x0, x1, y0, y1 = box
    pts = np.empty((n, 2))
    pts[0] = rng.uniform(x0, max(x0, x1)), rng.uniform(y0, max(y0, y1))
    for i in range(1, n):
        pts[i] = np.clip(pts[i - 1] + rng.normal(0.0, step), [x0, y0], [max(x0, x1), max(y0, y1)])
    return pts


def _shadow_mask(w: int, h: int, alpha: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """A vehicle-shaped shadow (the silhouette ``alpha``, softened) centred at (cx, cy),
    (H, W) in [0, 1]: the shape that a segmenter is most tempted to call a car."""
    soft = cv2.GaussianBlur(alpha, (0, 0), max(1.0, alpha.shape[1] * 0.02))
    return paste_alpha(np.zeros((h, w), np.float32), soft, cx, cy)


def paste_alpha(canvas: np.ndarray, alpha: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """``alpha`` written into a copy of the (H, W) ``canvas``, centred at (cx, cy), clipped."""
    out = canvas.copy()
    h, w = alpha.shape
    x0, y0 = round(cx - w / 2), round(cy - h / 2)
    fx0, fy0, fx1, fy1 = max(0, x0), max(0, y0), min(out.shape[1], x0 + w), min(out.shape[0], y0 + h)
    if fx1 > fx0 and fy1 > fy0:
        out[fy0:fy1, fx0:fx1] = np.maximum(out[fy0:fy1, fx0:fx1], alpha[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0])
    return out


def _by_height(pair: tuple[np.ndarray, np.ndarray], height: float) -> tuple[np.ndarray, np.ndarray]:
    """A (sprite, alpha) pair resized to ``height`` pixels (aspect kept)."""
    return at_scale(*pair, height / pair[1].shape[0])


def _mirrored(pair: tuple[np.ndarray, np.ndarray], flip: bool) -> tuple[np.ndarray, np.ndarray]:
    return (pair[0][:, ::-1].copy(), pair[1][:, ::-1].copy()) if flip else pair


def _dense(ev: Inserted, W: int, H: int, floor: float, sprites: Sprites, rng) -> dict:
    """3-5 road users crossing during ``ev``, each entering and leaving at a side at its own
    constant velocity and size over 10 frames or more; the first is near and in view over
    the whole event. Far ones are painted first."""
    n = ev.end - ev.start + 1
    tracks = []
    for j in range(int(rng.integers(3, 6))):
        near = j == 0 or rng.random() < 0.35
        if rng.random() < 0.7:
            spr, alp = scaled(*sprites.car, int(W * (rng.uniform(0.17, 0.25) if near else rng.uniform(0.07, 0.13))))
        else:
            spr, alp = _by_height(sprites.rider, H * (rng.uniform(0.2, 0.28) if near else rng.uniform(0.08, 0.13)))
        h, w = alp.shape
        cy = min(floor * H - h / 2, H * (rng.uniform(0.78, 0.86) if near else rng.uniform(0.6, 0.7)))
        if j == 0:  # in view over the whole event
            first, last = 0, n - 1
        else:
            first = int(rng.integers(0, n - 11))
            last = int(rng.integers(first + 10, n))
        v = (W + w) / (last - first + 1.5)  # just in view at ``first`` and ``last``, out after
        right = rng.random() < 0.5
        spr, alp = _mirrored((spr, alp), not right)
        x_in, d = (-w / 2, 1) if right else (W + w / 2, -1)
        tracks.append((cy, {ev.start + t: (spr, alp, x_in + d * v * (t - first + 1), cy)
                            for t in range(first, last + 1)}))
    out: dict = {}
    for _, track in sorted(tracks, key=lambda c: c[0]):
        for f, p in track.items():
            out.setdefault(f, []).append(p)
    return out


def _overtake(ev: Inserted, W: int, H: int, horizon: float, sprites: Sprites, rng) -> dict:
    """A cyclist 2.8-4.2 m to the side of the road, overtaken: it fades in far ahead (its
    feet 5-8 % of the height below the horizon) and is approached at constant speed until
    it leaves at the side just after ``ev`` ends."""
    n = ev.end - ev.start + 1
    side = 1 if rng.random() < 0.5 else -1
    rgb, alpha = _mirrored(sprites.rider, side < 0)  # on the left we see its other side
    drop = H * rng.uniform(0.05, 0.08)  # base row below the horizon; camera 1.6 m above the road
    height = drop * 1.75 / 1.6  # a 1.75 m rider standing on that row
    size = height / alpha.shape[0]
    cx = W / 2 + side * rng.uniform(2.8, 4.2) / 1.6 * drop
    base = horizon + drop
    s_exit = exit_scale(cx, base, alpha.shape[1] * size, height, (W, H), horizon)
    track = approached(rgb, alpha, cx, base, approach_scales(s_exit, n, first=0), (W, H), horizon, size)
    out = {}
    for t, (spr, alp, x, y) in enumerate(track):
        fade = min(1.0, (t + 1) / 4)  # no sudden appearance, however far
        out[ev.start + t] = [(spr, alp * fade, x, y)]
    return out


def _turn(ev: Inserted, W: int, ahead: list, rng) -> dict:
    """The car ahead changes lane during ``ev``: its offset follows D (1 - cos(pi u)) / 2 and
    its width 1 + A sin(pi u), u = 0..1 over the event; ``ahead`` is shifted by D from then
    on and set to None over the event (the event paints the car)."""
    n = ev.end - ev.start + 1
    cx0 = ahead[ev.start][2]
    shift = W * rng.uniform(0.12, 0.22) * (1 if rng.random() < 0.5 else -1)
    if not 0.15 * W < cx0 + shift < 0.85 * W:
        shift = -shift
    widen = rng.uniform(0.35, 0.7)
    out = {}
    for i, f in enumerate(range(ev.start, ev.end + 1)):
        u = (i + 1) / n
        spr, alp, x, y = ahead[f]
        w = max(2, round(alp.shape[1] * (1 + widen * math.sin(math.pi * u))))
        out[f] = [(cv2.resize(spr, (w, alp.shape[0])), cv2.resize(alp, (w, alp.shape[0])),
                   x + shift * (1 - math.cos(math.pi * u)) / 2, y)]
        ahead[f] = None
    for f in range(ev.end + 1, len(ahead)):
        spr, alp, x, y = ahead[f]
        ahead[f] = (spr, alp, x + shift, y)
    return out


def _crossing(x_in: float, x_to: float, frames: int) -> np.ndarray:
    """(frames,) centre columns at constant velocity from just after ``x_in`` to ``x_to``."""
    return x_in + (x_to - x_in) * np.arange(1, frames + 1) / frames


def _fall(ev: Inserted, W: int, H: int, floor: float, horizon: float, sprites: Sprites, rng) -> dict:
    """A pedestrian or cyclist enters at a side and crosses at constant velocity; at the
    onset it falls forwards (turned by 70-90 degrees over 1-2 frames, its lowest point kept
    on the ground row), then lies while the camera approaches it until it leaves."""
    lead = ev.label_start - ev.start
    drop = ev.label_end - ev.label_start + 1 - LABEL_AFTER
    tail = ev.end - ev.label_start + 1 - drop
    d = 1 if rng.random() < 0.5 else -1  # direction of travel
    rgb, alpha = _mirrored(sprites.person if rng.random() < 0.5 else sprites.rider, d < 0)
    height = H * rng.uniform(0.18, 0.26)
    size = height / alpha.shape[0]
    w = alpha.shape[1] * size
    base = min(floor * H, H * rng.uniform(0.8, 0.9))
    x_fall = W * rng.uniform(0.25, 0.75)
    x_in = -w / 2 if d > 0 else W + w / 2
    v = abs(x_fall - x_in) / (lead + 1)
    spr, alp = at_scale(rgb, alpha, size)
    out = {ev.start + t: [(spr, alp, x, base - height / 2)]
           for t, x in enumerate(_crossing(x_in, x_fall - d * v, lead))}
    theta = rng.uniform(70, 90)
    for j in range(1, drop + 1):
        angle = theta * j / drop
        lying_rgb, lying_alpha = rotated(rgb, alpha, -d * angle)  # counter-clockwise is positive
        spr, alp = at_scale(lying_rgb, lying_alpha, size)
        cx = x_fall + d * (v * (j - 1) / 2 + 0.4 * height * math.sin(math.radians(angle)))
        out[ev.label_start + j - 1] = [(spr, alp, cx, base - alp.shape[0] / 2)]
    s_exit = exit_scale(cx, base, alp.shape[1], alp.shape[0], (W, H), horizon)
    track = approached(lying_rgb, lying_alpha, cx, base, approach_scales(s_exit, tail, first=1),
                       (W, H), horizon, size)
    for i, p in enumerate(track):
        out[ev.label_start + drop + i] = [p]
    return out


def _stop(ev: Inserted, W: int, H: int, floor: float, horizon: float, sprites: Sprites, rng) -> dict:
    """A car (70 %) or pedestrian enters at a side and crosses at constant velocity; at the
    onset it is where it was the frame before (stopped dead) and stays there on the ground
    while the camera approaches it, until it leaves."""
    lead = ev.label_start - ev.start
    tail = ev.end - ev.label_start + 1
    if rng.random() < 0.7:
        rgb, alpha = sprites.car
        size = W * rng.uniform(0.14, 0.22) / alpha.shape[1]
    else:
        rgb, alpha = sprites.person
        size = H * rng.uniform(0.18, 0.26) / alpha.shape[0]
    w, h = alpha.shape[1] * size, alpha.shape[0] * size
    base = min(floor * H, H * rng.uniform(0.72, 0.84))
    # stopped off the centre column, so that the approach carries it out at a side
    x_stop = W * (rng.uniform(0.22, 0.36) if rng.random() < 0.5 else rng.uniform(0.64, 0.78))
    d = 1 if rng.random() < 0.5 else -1
    x_in = -w / 2 if d > 0 else W + w / 2
    spr, alp = at_scale(rgb, alpha, size)
    out = {ev.start + t: [(spr, alp, x, base - h / 2)] for t, x in enumerate(_crossing(x_in, x_stop, lead))}
    s_exit = exit_scale(x_stop, base, w, h, (W, H), horizon)
    for i, p in enumerate(approached(rgb, alpha, x_stop, base, approach_scales(s_exit, tail, first=0),
                                     (W, H), horizon, size)):
        out[ev.label_start + i] = [p]
    return out


def _touch(ev: Inserted, W: int, H: int, floor: float, sprites: Sprites, rng) -> dict:
    """Road user A (a cyclist or a car) enters at one side, car B at the other, a little
    nearer; both cross at constant velocity and touch at the onset (A's front edge on B's
    back edge). Then A jolts back the way it came at 2.5x its speed, turning by up to 24
    degrees; B carries on and leaves just after ``ev`` ends."""
    n = ev.end - ev.start + 1
    m = ev.label_start - ev.start
    mirror = rng.random() < 0.5  # A from the right instead
    if rng.random() < 0.5:
        a_pair = _mirrored(_by_height(sprites.rider, H * rng.uniform(0.2, 0.26)), mirror)
    else:
        a_pair = scaled(*sprites.car, int(W * rng.uniform(0.15, 0.2)))
    b_pair = scaled(*sprites.car, int(W * rng.uniform(0.16, 0.22)))
    wa, ha, wb, hb = a_pair[1].shape[1], a_pair[1].shape[0], b_pair[1].shape[1], b_pair[1].shape[0]
    base_a = min(floor * H - 0.03 * H, H * rng.uniform(0.72, 0.78))
    base_b = min(floor * H, base_a + H * rng.uniform(0.02, 0.05))
    vb = (W + wb) / (n + 0.5)
    contact = W - vb * (m + 1)
    va = contact / (m + 1)
    spin = rng.uniform(6, 8) * (1 if rng.random() < 0.5 else -1)

    def col(x):
        return W - x if mirror else x

    out: dict = {}
    for t in range(n):
        f = ev.start + t
        if t <= m:
            out.setdefault(f, []).append((*a_pair, col(-wa / 2 + va * (t + 1)), base_a - ha / 2))
        else:
            x = -wa / 2 + va * (m + 1) - 2.5 * va * (t - m)
            spr, alp = rotated(*a_pair, (-spin if mirror else spin) * min(t - m, 3))
            if x + alp.shape[1] / 2 > 0:  # until it is out at its side
                out.setdefault(f, []).append((spr, alp, col(x), base_a - 0.02 * H * min(t - m, 2) - ha / 2))
        out.setdefault(f, []).append((*b_pair, col(W + wb / 2 - vb * (t + 1)), base_b - hb / 2))
    return out


def _cutin(ev: Inserted, W: int, H: int, floor: float, sprites: Sprites, rng) -> dict:
    """A near car (26-34 % of the width) enters slowly at a side (3-4.5 % of the width a
    frame), cuts in to the image centre over 2-3 frames from the onset, then carries on
    across at an even lateral speed and leaves at the other side just after ``ev`` ends."""
    lead = ev.label_start - ev.start
    cut = ev.label_end - ev.label_start + 1 - LABEL_AFTER
    rest = ev.end - ev.start + 1 - lead - cut
    spr, alp = scaled(*sprites.car, int(W * rng.uniform(0.26, 0.34)))
    h, w = alp.shape
    cy = min(floor * H - h / 2, H * rng.uniform(0.8, 0.86))
    d = -1 if rng.random() < 0.5 else 1  # -1: from the right
    x_in = W + w / 2 if d < 0 else -w / 2
    x_lead = x_in + d * W * rng.uniform(0.03, 0.045) * np.arange(1, lead + 1)
    x_mid = W * rng.uniform(0.45, 0.55)
    x_cut = _crossing(x_lead[-1], x_mid, cut)
    x_out = -w / 2 if d < 0 else W + w / 2
    x_rest = x_mid + (x_out - x_mid) * np.arange(1, rest + 1) / (rest + 0.5)
    xs = np.concatenate([x_lead, x_cut, x_rest])
    return {ev.start + t: [(spr, alp, float(x), cy)] for t, x in enumerate(xs)}


def plan_frames(events: list[Inserted], wh: tuple[int, int], sprites: Sprites, floor: float,
                rng: np.random.Generator, ahead: list | None = None, horizon: float = 0.45) -> FramePlan:
    """The per-frame plan of a clip's events. wh: frame (width, height); floor: the
    lowest usable row as a fraction of the height (above a hood); ahead: the car ahead per
    frame (``traffic``), which ``turn`` moves (needed for it; the plan holds the result);
    horizon: the horizon row as a fraction of the height (the vanishing point of objects
    that the camera approaches)."""
    W, H = wh
    sprite, alpha = sprites.car
    hor = horizon * H
    plan = FramePlan(ahead=None if ahead is None else list(ahead))
    for k, ev in enumerate(events):
        n = ev.end - ev.start + 1
        frames = range(ev.start, ev.end + 1)
        behaviour = ev.kind in POSITIVE_KINDS and ev.kind != "relevant"
        plan.checks[ev.label_start if behaviour else (ev.start + ev.end) // 2] = (k, ev.kind)
        pastes = None
        if ev.kind == "relevant":
            spr, alp = scaled(sprite, alpha, int(W * rng.uniform(0.20, 0.28)))
            h = alp.shape[0]
            pts = _erratic(n, (0.22 * W, 0.78 * W, 0.78 * H - h / 2, floor * H - h / 2),
                           (0.05 * W, 0.015 * H), rng)
            for i, f in enumerate(frames):
                plan.pastes.setdefault(f, []).append((k, spr, alp, *pts[i]))
        elif ev.kind in ("constvel", "occlusion"):
            big = ev.kind == "occlusion"
            spr, alp = scaled(sprite, alpha, int(W * (rng.uniform(0.5, 0.65) if big else rng.uniform(0.18, 0.25))))
            w, h = alp.shape[1], alp.shape[0]
            left = bool(rng.integers(0, 2))
            x_start, x_end = (-w / 2, W + w / 2) if left else (W + w / 2, -w / 2)
            y = min(floor * H - h / 2, (0.75 if big else 0.8) * H)
            for i, f in enumerate(frames):  # first frame: just entering; last: about to leave
                x = x_start + (x_end - x_start) * (i + 1) / (n + 1)
                plan.pastes.setdefault(f, []).append((k, spr, alp, x, y))
        elif ev.kind == "dense":
            pastes = _dense(ev, W, H, floor, sprites, rng)
        elif ev.kind == "overtake":
            pastes = _overtake(ev, W, H, hor, sprites, rng)
        elif ev.kind == "turn":
            if plan.ahead is None:
                raise ValueError("a turn needs the car ahead (ahead=traffic(...))")
            pastes = _turn(ev, W, plan.ahead, rng)
        elif ev.kind == "fall":
            pastes = _fall(ev, W, H, floor, hor, sprites, rng)
        elif ev.kind == "stop":
            pastes = _stop(ev, W, H, floor, hor, sprites, rng)
        elif ev.kind == "touch":
            pastes = _touch(ev, W, H, floor, sprites, rng)
        elif ev.kind == "cutin":
            pastes = _cutin(ev, W, H, floor, sprites, rng)
        elif ev.kind == "shake":
            for f in frames:
                dx, dy = rng.normal(0, 0.015 * W), rng.normal(0, 0.015 * H)
                m = cv2.getRotationMatrix2D((W / 2, H / 2), float(rng.normal(0, 1.0)), 1.0)
                m[:, 2] += (dx, dy)
                plan.shakes[f] = m
        elif ev.kind == "shadow":  # a vehicle's shadow, the vehicle out of view, flickering
            _, alp = scaled(sprite, alpha, int(W * rng.uniform(0.2, 0.3)))
            alp = cv2.resize(alp, (alp.shape[1], max(2, int(alp.shape[0] * rng.uniform(0.6, 1.0)))))
            dark = rng.uniform(0.35, 0.6)
            h = alp.shape[0]
            pts = _erratic(n, (0.25 * W, 0.75 * W, 0.78 * H - h / 2, floor * H - h / 2), (0.04 * W, 0.015 * H), rng)
            for i, f in enumerate(frames):
                plan.shadows.setdefault(f, []).append((k, _shadow_mask(W, H, alp, *pts[i]), dark))
        elif ev.kind == "exposure":
            gain = rng.uniform(1.4, 1.8) if rng.random() < 0.6 else rng.uniform(0.5, 0.7)
            offset = rng.uniform(0, 20) if gain > 1 else 0.0
            for i, f in enumerate(frames):  # ramps over the event, back at once after it
                r = (i + 1) / n
                plan.gains[f] = (1 + (gain - 1) * r, offset * r)
        elif ev.kind == "wiper":
            a0, a1 = (10.0, 170.0) if rng.random() < 0.5 else (170.0, 10.0)
            for i, f in enumerate(frames):
                plan.wipers[f] = a0 + (a1 - a0) * (i + 0.5) / n
        for f, ps in (pastes or {}).items():
            plan.pastes.setdefault(f, []).extend((k, *p) for p in ps)
    return plan


def traffic(n: int, wh: tuple[int, int], sprite, alpha, rng: np.random.Generator) -> list[tuple]:
    """A car ahead for the whole clip: small, mid-image, drifting at a constant slow
    velocity, so every clip holds relevant pixels. Returns per frame (sprite, alpha, cx, cy)."""
    W, H = wh
    spr, alp = scaled(sprite, alpha, int(W * rng.uniform(0.09, 0.13)))
    x0, y0 = W * rng.uniform(0.38, 0.62), H * rng.uniform(0.58, 0.64)
    vx, vy = rng.uniform(-0.5, 0.5) * W / 640, rng.uniform(-0.1, 0.1) * H / 360
    return [(spr, alp, x0 + vx * t, y0 + vy * t) for t in range(n)]


def compose(rgb: np.ndarray, f: int, plan: FramePlan, ahead: tuple | None, hood: tuple | None,
            noise: float, noise_rng: np.random.Generator) -> np.ndarray:
    """Clip frame ``f``: background, traffic, inserted objects and shadows, camera
    shake, hood and wiper (fixed to the camera), exposure, sensor noise."""
    if ahead is not None:
        rgb = paste(rgb, *ahead)
    for _, *p in plan.pastes.get(f, []):
        rgb = paste(rgb, *p)
    for _, mask, dark in plan.shadows.get(f, []):
        rgb = (rgb * (1 - (1 - dark) * mask[..., None])).astype(np.uint8)
    if f in plan.shakes:
        H, W = rgb.shape[:2]
        rgb = cv2.warpAffine(rgb, plan.shakes[f], (W, H), borderMode=cv2.BORDER_REFLECT_101)
    if hood is not None:
        hrgb, halpha, _ = hood
        rgb = (halpha[..., None] * hrgb + (1 - halpha[..., None]) * rgb).astype(np.uint8)
        if f in plan.wipers:
            H, W = rgb.shape[:2]
            rgb = draw_wiper(rgb, plan.wipers[f], (int(0.3 * W), H - 1))
    if f in plan.gains:
        g, o = plan.gains[f]
        rgb = np.clip(rgb.astype(np.float32) * g + o, 0, 255).astype(np.uint8)
    return sensor_noise(rgb, noise, noise_rng)
