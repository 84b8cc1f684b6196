"""Scene planning of the synthetic bench (bench/corner_scenes.py): the object-behaviour kinds."""

import importlib.util
import itertools
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]


def _load(name):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, REPO / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


cs = _load("corner_scenes")
W, H = 320, 180


def person_sprites():
    """Car, and the pedestrian as both rider and person: a fall then always turns a tall shape."""
    return cs.Sprites(cs.drawn_sprite(), cs.drawn_person(), cs.drawn_person(), "test")


def planned(kind, seed=0, sprites=None):
    rng = np.random.default_rng(seed)
    events, need = cs.plan_events("c.mp4", [kind], 8, rng)
    ahead = cs.traffic(need, (W, H), *cs.drawn_sprite(), rng)
    plan = cs.plan_frames(events, (W, H), sprites or cs.drawn_sprites(), 0.98, rng, ahead=ahead)
    return events[0], plan, need


def centres(plan, f):
    return [(cx, cy, alp.shape[1], alp.shape[0]) for _, _, alp, cx, cy in plan.pastes[f]]


def test_exit_scale_and_approach_by_hand():
    # right edge out at s = 160 / (160 - 20) = 8/7; the top row below at (180 - 81) / (150 - 81 - 30) = 99/39
    assert cs.exit_scale(320, 150, 40, 30, (320, 180), 81) == pytest.approx(8 / 7)
    assert cs.exit_scale(160, 150, 40, 30, (320, 180), 81) == pytest.approx(99 / 39)  # on the centre column
    assert cs.exit_scale(160, 100, 40, 30, (320, 180), 81) == float("inf")  # reaches above the horizon
    # s_exit 2, 3 frames from t = 1: q = (1 - 1/2) / 3.5 = 1/7, s_t = 7 / (7 - t)
    assert cs.approach_scales(2.0, 3, first=1) == pytest.approx([7 / 6, 7 / 5, 7 / 4])
    assert 7 / 3 > 2.0  # t = 4, the frame after: out
    with pytest.raises(ValueError):
        cs.approach_scales(float("inf"), 3)


def test_class_cutout_takes_the_component_in_the_box():
    labels = np.full((40, 60), 0, np.uint8)
    labels[5:15, 5:10] = 11  # a person, outside the box
    labels[20:36, 30:38] = 11  # the person in the box
    labels[20:36, 38:45] = 13  # a car touching it: another class
    rgb = np.zeros((40, 60, 3), np.uint8)
    rgb[..., 0] = np.arange(60, dtype=np.uint8)[None, :]  # colour = column
    spr, alpha = cs.class_cutout(rgb, labels, (11, 12), (28, 18, 40, 38))
    solid = alpha > 0.5
    # the 16 x 8 person (its 4 corners blurred under 0.5), not the car beside it nor the other one
    assert solid.any(axis=1).sum() == 16 and solid.any(axis=0).sum() == 8 and solid.sum() == 16 * 8 - 4
    assert spr[solid, 0].min() == 30 and spr[solid, 0].max() == 37
    with pytest.raises(ValueError):
        cs.class_cutout(rgb, labels, (17, 18), (28, 18, 40, 38))


def test_rotated_by_90_degrees_swaps_the_sides():
    spr = np.full((10, 30, 3), 200, np.uint8)
    _spr2, alpha = cs.rotated(spr, np.ones((10, 30), np.float32), 90)
    assert abs(alpha.shape[0] - 30) <= 2 and abs(alpha.shape[1] - 10) <= 2


@pytest.mark.parametrize("kind", cs.BEHAVIOUR_KINDS)
def test_every_behaviour_is_planned_over_its_frames_only(kind):
    for seed in range(4):
        ev, plan, _need = planned(kind, seed)
        span = cs.label_span(ev)
        if kind in cs.POSITIVE_KINDS:
            # labelled from the first abnormal frame, not the first visible one; inside the event
            assert ev.start < span[0] <= span[1] <= ev.end
            assert span[1] - span[0] + 1 > cs.LABEL_AFTER
            assert plan.checks[span[0]] == (0, kind)
        else:
            assert span is None and ev.label_start is None
        frames = set(range(ev.start, ev.end + 1))
        assert set(plan.pastes) == frames, kind  # an object in view on every event frame, none outside
        for f in frames:
            mask = np.zeros((H, W), np.float32)
            for _, _, alp, cx, cy in plan.pastes[f]:
                mask = cs.paste_alpha(mask, alp, cx, cy)
            assert (mask > 0.1).sum() >= 4, (kind, seed, f)  # (overtake fades in: alpha 0.25 first)


def test_stop_is_constant_velocity_then_dead_still():
    for seed in range(4):
        ev, plan, _ = planned("stop", seed)
        x = [centres(plan, f)[0][0] for f in range(ev.start, ev.label_start + 1)]
        steps = np.diff(x)
        assert np.allclose(steps[:-1], steps[0]) and abs(steps[0]) > 2  # moving evenly
        assert x[-1] == pytest.approx(x[-2])  # the onset frame: where it was
        sizes = [centres(plan, f)[0][2] for f in range(ev.label_start, ev.end + 1)]
        assert sizes == sorted(sizes) and sizes[-1] > sizes[0]  # then approached: growing


def test_fall_turns_a_standing_road_user_onto_the_ground():
    for seed in range(4):
        ev, plan, _ = planned("fall", seed, person_sprites())
        drop = ev.label_end - ev.label_start + 1 - cs.LABEL_AFTER
        assert drop in (1, 2)
        _, cy0, w0, h0 = centres(plan, ev.label_start - 1)[0]
        _, cy1, w1, h1 = centres(plan, ev.label_start + drop - 1)[0]  # the last falling frame
        assert h0 > 2 * w0 and w1 > 1.5 * h1  # standing, then lying
        assert cy1 + h1 / 2 == pytest.approx(cy0 + h0 / 2, abs=1.5)  # its lowest point on the ground row
        xs = [centres(plan, f)[0][0] for f in range(ev.start, ev.label_start)]
        assert np.allclose(np.diff(xs), np.diff(xs)[0])  # it walked at constant velocity before


def test_touch_meets_edge_to_edge_then_one_jolts_back():
    for seed in range(4):
        ev, plan, _ = planned("touch", seed)
        m = ev.label_start
        (xa, _, wa, _), (xb, _, wb, _) = centres(plan, m)
        assert min(abs((xa + wa / 2) - (xb - wb / 2)), abs((xa - wa / 2) - (xb + wb / 2))) < 1.5
        before = [centres(plan, f)[0][0] for f in (m - 2, m - 1, m)]
        after = centres(plan, m + 1)[0][0]
        v = before[2] - before[1]
        assert before[1] - before[0] == pytest.approx(v)
        assert np.sign(after - before[2]) == -np.sign(v) and abs(after - before[2]) > 2 * abs(v)


def test_cutin_is_sharp_and_overtake_grows_smoothly():
    for seed in range(4):
        ev, plan, _ = planned("cutin", seed)
        x = np.array([centres(plan, f)[0][0] for f in range(ev.start, ev.end + 1)])
        lead = ev.label_start - ev.start
        cut = ev.label_end - ev.label_start + 1 - cs.LABEL_AFTER
        lead_step = abs(x[1] - x[0])
        cut_steps = np.abs(np.diff(x[lead - 1:lead + cut]))
        assert cut_steps.min() > 2 * lead_step
        ev, plan, _ = planned("overtake", seed)
        w = [centres(plan, f)[0][2] for f in range(ev.start, ev.end + 1)]
        assert all(b >= a for a, b in itertools.pairwise(w)) and w[-1] > 4 * w[0]
        first_alpha = plan.pastes[ev.start][0][2].max()
        assert first_alpha == pytest.approx(0.25, abs=0.01)  # fades in


def test_turn_moves_the_car_ahead_and_dense_holds_several():
    ev, plan, _need = planned("turn", 1)
    assert all(plan.ahead[f] is None for f in range(ev.start, ev.end + 1))
    widths = [centres(plan, f)[0][2] for f in range(ev.start, ev.end + 1)]
    mid = len(widths) // 2
    assert widths[mid] > 1.25 * widths[-1] and widths[-1] == plan.ahead[ev.end + 1][1].shape[1]
    assert plan.ahead[ev.end + 1][2] == pytest.approx(centres(plan, ev.end)[0][0], abs=3)  # no jump after
    for seed in range(4):
        ev, plan, _ = planned("dense", seed)
        assert max(len(plan.pastes[f]) for f in plan.pastes) >= 3
        assert max(w for f in plan.pastes for _, _, w, _ in centres(plan, f)) >= 0.17 * W  # one near


def test_frame_kinds_label_only_the_abnormal_part():
    bench = _load("synthetic_corner_cases")
    ev = cs.Inserted("c.mp4", "fall", 10, 25, 16, 20)
    rel = cs.Inserted("c.mp4", "relevant", 30, 36, 30, 37)
    neg = cs.Inserted("c.mp4", "dense", 40, 50)
    frames = np.arange(0, 55)
    kinds = bench.frame_kinds(np.array(["c.mp4"] * len(frames), dtype=object), frames, [ev, rel, neg])
    assert list(kinds[9:27]) == ["background"] + ["context"] * 6 + ["fall"] * 5 + ["context"] * 6
    assert list(kinds[29:39]) == ["background"] + ["relevant"] * 8 + ["background"]
    assert list(kinds[39:53]) == ["background"] + ["dense"] * 12 + ["background"]
    old = cs.Inserted("c.mp4", "relevant", 30, 36)  # an older run's result.json: no label stored
    assert cs.label_span(old) == (30, 37)


def test_fit_and_deal_kinds():
    bench = _load("synthetic_corner_cases")
    rng = np.random.default_rng(0)
    kinds = ["relevant", "fall", "constvel", "shake", "dense"]
    for available in (20, 30, 45, 400):
        events, need = bench.fit_kinds("c.mp4", kinds, available, 8, rng)
        assert sum(e.kind in cs.POSITIVE_KINDS for e in events) >= 1
        assert need <= available or len(events) == 1
    assert len(bench.fit_kinds("c.mp4", kinds, 400, 8, rng)[0]) == 5
    hands = bench.deal_kinds(5, cs.BEHAVIOUR_KINDS, 2, rng)
    flat = [k for h in hands for k in h]
    assert sorted(flat) == sorted(list(cs.BEHAVIOUR_KINDS) * 2)
    assert all(len(h) == len(set(h)) for h in hands) and max(map(len, hands)) - min(map(len, hands)) <= 1
