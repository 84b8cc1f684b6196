"""Scenes and events of the synthetic corner-case bench (``synthetic_corner_cases.py``).

A clip is a background (a stretch of a real video, or a procedural road scene
with its own brightness, texture, sensor noise and speed, optionally seen past
a hood with a wiper) with one car of ordinary traffic ahead for its whole length
and a sequence of inserted events, one per kind, in random order:

* ``relevant`` (the only positive): a car appears suddenly low in the image and
  moves erratically, then vanishes;
* ``constvel``: a car enters from one side and crosses at constant velocity;
* ``occlusion``: a large vehicle passes close by at constant velocity;
* ``shake``: the camera jitters for 3-5 frames;
* ``shadow``: a vehicle-shaped shadow flickers on the road (no object in view);
* ``exposure``: the brightness ramps over 2-4 frames, then snaps back;
* ``wiper`` (hood clips only): the wiper bar sweeps over the image.

Frames are RGB uint8 (H, W, 3). Every random choice comes from the generator
passed in, so a seed fixes every clip.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from cornermine.video.decode import iter_chunks
from cornermine.video.discover import discover

NEGATIVE_KINDS = ("constvel", "occlusion", "shake", "shadow", "exposure", "wiper")
KINDS = ("relevant",) + NEGATIVE_KINDS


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


def scaled(sprite: np.ndarray, alpha: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """The sprite resized to ``width`` pixels (aspect kept)."""
    h = max(2, int(round(width * alpha.shape[0] / alpha.shape[1])))
    return (cv2.resize(sprite, (width, h), interpolation=cv2.INTER_AREA),
            cv2.resize(alpha, (width, h), interpolation=cv2.INTER_AREA))


def paste(frame: np.ndarray, sprite: np.ndarray, alpha: np.ndarray, cx: float, cy: float) -> np.ndarray:
    """Alpha-blend ``sprite`` centred at (cx, cy) pixels into a copy of ``frame`` (clipped)."""
    out = frame.astype(np.float32)
    h, w = alpha.shape
    x0, y0 = int(round(cx - w / 2)), int(round(cy - h / 2))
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
    """One inserted event: clip frames ``start..end`` (both included) show it."""

    clip: str
    kind: str
    start: int
    end: int


def event_length(kind: str, rng: np.random.Generator) -> int:
    """Frames an event of ``kind`` lasts (crossing vehicles: until they are out of view)."""
    lo_hi = {"relevant": (6, 11), "constvel": (14, 20), "occlusion": (15, 21), "shake": (3, 6),
             "shadow": (3, 7), "exposure": (2, 5), "wiper": (5, 9)}[kind]
    return int(rng.integers(*lo_hi))


def plan_events(clip: str, kinds: list[str], history: int, rng: np.random.Generator,
                gap: int = 3) -> tuple[list[Inserted], int]:
    """``kinds`` in random order, one after the other after the history, each followed
    by ``gap`` event-free frames (so the frame after an event belongs to no other).
    Returns (events, frames the clip needs)."""
    f = history + 2
    events = []
    for kind in rng.permutation(kinds):
        n = event_length(str(kind), rng)
        events.append(Inserted(clip, str(kind), f, f + n - 1))
        f += n + gap
    return events, f


@dataclass
class FramePlan:
    """What to do to each clip frame. pastes: frame -> [(event index, sprite, alpha,
    cx, cy)]; shadows: frame -> [(event index, mask (H, W) float32, darkening
    factor)]; shakes: frame -> 2x3 affine; gains: frame -> (gain, offset); wipers:
    frame -> angle (degrees); checks: the middle frame of each event -> (event
    index, kind)."""

    pastes: dict = field(default_factory=dict)
    shadows: dict = field(default_factory=dict)
    shakes: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    wipers: dict = field(default_factory=dict)
    checks: dict = field(default_factory=dict)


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
    x0, y0 = int(round(cx - w / 2)), int(round(cy - h / 2))
    fx0, fy0, fx1, fy1 = max(0, x0), max(0, y0), min(out.shape[1], x0 + w), min(out.shape[0], y0 + h)
    if fx1 > fx0 and fy1 > fy0:
        out[fy0:fy1, fx0:fx1] = np.maximum(out[fy0:fy1, fx0:fx1], alpha[fy0 - y0:fy1 - y0, fx0 - x0:fx1 - x0])
    return out


def plan_frames(events: list[Inserted], wh: tuple[int, int], sprite, alpha, floor: float,
                rng: np.random.Generator) -> FramePlan:
    """The per-frame plan of a clip's events. wh: frame (width, height); floor: the
    lowest usable row as a fraction of the height (above a hood)."""
    W, H = wh
    plan = FramePlan()
    for k, ev in enumerate(events):
        n = ev.end - ev.start + 1
        frames = range(ev.start, ev.end + 1)
        plan.checks[(ev.start + ev.end) // 2] = (k, ev.kind)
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
