"""render.aa: fxaa — the post pass smooths stair-stepped edges towards their true coverage and
leaves everything else alone."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule, render_frame
from relief.engine.sources import resolve
from relief.systems.antialias import fxaa

SMALL = ["render.width=128", "render.height=96"]


def _edge(slope, width=64, height=48, dark=20, light=230, supersample=16):
    """A straight edge y = height/2 + slope * (x - width/2) between a dark and a light half:
    the aliased picture (each pixel by its centre) and the true one (each pixel by the share of
    its area on the light side)."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float64)

    def light_side(x, y):
        return y > height / 2 + slope * (x - width / 2)

    aliased = light_side(xs + 0.5, ys + 0.5).astype(np.float64)
    offsets = (np.arange(supersample) + 0.5) / supersample
    cover = np.zeros_like(xs)
    for oy in offsets:
        for ox in offsets:
            cover += light_side(xs + ox, ys + oy)
    cover /= supersample * supersample

    def rgb(f):
        return np.repeat((dark + f * (light - dark))[..., None], 3, axis=2)

    return np.rint(rgb(aliased)).astype(np.uint8), rgb(cover)


@pytest.mark.parametrize("slope", [0.1, 0.3, -0.45, 2.5, -6.0])
def test_fxaa_brings_an_aliased_edge_towards_its_true_coverage(slope):
    frame, truth = _edge(slope)
    before = np.abs(frame.astype(np.float64) - truth).mean()
    after_frame = frame.copy()
    fxaa(after_frame)
    after = np.abs(after_frame.astype(np.float64) - truth).mean()
    assert after < 0.6 * before, f"slope {slope}: error {before:.2f} -> {after:.2f}"
    # only pixels next to the edge change
    changed = np.any(after_frame != frame, axis=2)
    rows_from_edge = np.abs(np.arange(48)[:, None] + 0.5 - (24 + slope * (np.arange(64)[None, :] + 0.5 - 32)))
    far = rows_from_edge > 3 * max(1.0, abs(slope))
    assert changed.any() and not changed[far].any()


def test_a_picture_without_edges_is_left_exactly_as_it_is():
    flat = np.full((32, 40, 3), (90, 140, 200), np.uint8)
    ramp = np.repeat(np.linspace(60, 90, 40).astype(np.uint8)[None, :, None], 32, axis=0).repeat(3, axis=2)
    for picture in (flat, ramp):
        out = picture.copy()
        fxaa(out)
        assert np.array_equal(out, picture)


def test_fxaa_in_a_frame_touches_only_edges_and_runs_once_per_new_frame():
    plain = render_frame(resolve(None, SMALL))
    world = build_world(resolve(None, [*SMALL, "render.aa=fxaa"]))
    schedule = core_schedule()
    schedule.run(world)
    smooth = world.resource("framebuffer").copy()
    changed = np.any(smooth != plain, axis=2)
    assert 0.005 < changed.mean() < 0.3
    # a changed pixel has a neighbour that differs from it in the plain frame: it was on an edge
    p = plain.astype(int)
    contrast = np.zeros(changed.shape, bool)
    for dy, dx in ((0, 1), (0, -1), (1, 0), (-1, 0)):
        shifted = np.roll(p, (dy, dx), axis=(0, 1))
        contrast |= np.abs(shifted - p).max(axis=2) > 8
    assert contrast[changed].mean() > 0.95
    # a still frame is not smoothed a second time
    schedule.run(world)
    assert np.array_equal(world.resource("framebuffer"), smooth)


def test_an_unknown_aa_mode_is_refused_with_the_choices():
    from relief.engine.errors import ReliefError

    with pytest.raises(ReliefError, match=r"render\.aa.*one of none, fxaa"):
        resolve(None, ["render.aa=msaa"])
