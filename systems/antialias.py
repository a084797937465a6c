"""Anti-aliasing: FXAA over the finished frame (``render.aa: fxaa``).

Fast approximate anti-aliasing (Lottes, 2009; the "quality" variant of FXAA 3.11) works on the
picture alone, so it smooths every edge the frame has — the terrain's silhouette against the
sky, shorelines and band edges, shadow edges — for one pass over the pixels, whatever the
mesh. Per pixel, from the luma of it and its eight neighbours:

1. if the local contrast (max - min of the cross) is under ``max(EDGE_MIN, EDGE_MAX * max)``
   the pixel is left exactly as it is (flat regions and fine texture keep their sharpness);
2. otherwise the edge is horizontal or vertical by which second differences are larger, and
   the pixel's steeper neighbour across it is the side the edge lies on;
3. the edge is followed both ways along its length, half a pixel off the centre towards that
   side, until the luma there leaves the edge's local average by a quarter of its gradient
   (at most len(STEPS) steps, growing); the pixel's place between the two ends gives how far
   the true edge passes from its centre, and so how much of the neighbour to blend in;
4. a sub-pixel term (how far the pixel's luma stands from its neighbourhood's average) blends
   one-pixel features such as specks, at most SUBPIX;
5. the output is the frame sampled that far towards the neighbour (a linear blend of the two
   pixels).

The pass reads a copy of the frame (kept between frames) and writes the frame's edge pixels
(not its outermost rows and columns, which have no neighbours all round); it runs after
the sky (so the horizon is smoothed too) and, like the sky, only when a new frame was drawn.
"""

from __future__ import annotations

import numpy as np
from numba import prange

from relief.engine.jit import chunk_size, inline_kernel, parallel_kernel, row_chunk
from relief.engine.world import World

# FXAA 3.11's default thresholds and its quality preset 12 (five search steps each way): the
# 12-step preset 39 cost a third more on the default scene for no edge that looked different.
EDGE_MIN = 0.0833  # contrast below which an edge is not touched (luma in [0, 1]) ...
EDGE_MAX = 0.166  # ... or below this share of the local maximum
SUBPIX = 0.75  # how much the sub-pixel term may blend
STEPS = np.array([1.0, 1.5, 2.0, 4.0, 12.0], np.float32)  # the edge search's steps, each way


@parallel_kernel
def luma_kernel(color, luma):
    """Each pixel's luma (Rec. 601 weights on the stored, gamma-encoded values) in [0, 1]."""
    k = np.float32(1.0 / 255.0)
    old = chunk_size(row_chunk(color.shape[0]))  # rows go to whichever thread is free
    for j in prange(color.shape[0]):
        for i in range(color.shape[1]):
            luma[j, i] = (np.float32(0.299) * np.float32(color[j, i, 0]) + np.float32(0.587) * np.float32(color[j, i, 1])
                          + np.float32(0.114) * np.float32(color[j, i, 2])) * k
    chunk_size(old)


@inline_kernel
def _at(luma, x, y):
    """``luma`` at pixel (column x, row y), clamped to the frame."""
    return luma[min(max(y, 0), luma.shape[0] - 1), min(max(x, 0), luma.shape[1] - 1)]


@inline_kernel
def _sample(luma, x, y):
    """``luma`` linearly interpolated at (x, y) in pixel units (pixel centres at integers)."""
    x0 = np.int64(np.floor(x))
    y0 = np.int64(np.floor(y))
    fx = x - np.float32(x0)
    fy = y - np.float32(y0)
    top = _at(luma, x0, y0) + fx * (_at(luma, x0 + 1, y0) - _at(luma, x0, y0))
    bottom = _at(luma, x0, y0 + 1) + fx * (_at(luma, x0 + 1, y0 + 1) - _at(luma, x0, y0 + 1))
    return top + fy * (bottom - top)


@parallel_kernel
def fxaa_kernel(src, luma, steps, dst):
    """FXAA of ``src`` (H, W, 3) uint8, whose luma (H, W) float32 is ``luma``, into ``dst``
    (H, W, 3) uint8, which holds a copy of ``src``: only pixels on an edge are written, and the
    frame's outermost rows and columns are left as they are. ``steps`` are the edge search's
    step lengths."""
    height, width = luma.shape
    zero = np.float32(0.0)
    one = np.float32(1.0)
    half = np.float32(0.5)
    quarter = np.float32(0.25)
    old = chunk_size(row_chunk(height - 2))  # rows go to whichever thread is free
    for row in prange(1, height - 1):
        j = np.int64(row)  # a signed row: j - 1 must not turn into a float
        for i in range(1, width - 1):
            m = luma[j, i]
            n = luma[j - 1, i]
            s = luma[j + 1, i]
            w = luma[j, i - 1]
            e = luma[j, i + 1]
            lo = min(m, min(min(n, s), min(w, e)))
            hi = max(m, max(max(n, s), max(w, e)))
            contrast = hi - lo
            if contrast < max(np.float32(EDGE_MIN), hi * np.float32(EDGE_MAX)):
                continue  # no edge here: dst already holds the pixel
            nw = luma[j - 1, i - 1]
            ne = luma[j - 1, i + 1]
            sw = luma[j + 1, i - 1]
            se = luma[j + 1, i + 1]
            # An edge between rows (horizontal) has large second differences down the columns.
            horizontal = (abs(nw - np.float32(2.0) * w + sw) + np.float32(2.0) * abs(n - np.float32(2.0) * m + s)
                          + abs(ne - np.float32(2.0) * e + se)) >= \
                         (abs(nw - np.float32(2.0) * n + ne) + np.float32(2.0) * abs(w - np.float32(2.0) * m + e)
                          + abs(sw - np.float32(2.0) * s + se))
            l1 = n if horizontal else w  # the two neighbours across the edge
            l2 = s if horizontal else e
            g1 = l1 - m
            g2 = l2 - m
            gradient = quarter * max(abs(g1), abs(g2))
            side = -one if abs(g1) >= abs(g2) else one  # towards the steeper neighbour
            average = half * ((l1 if side < zero else l2) + m)
            # Walk along the edge, half a pixel towards its side.
            x = np.float32(i)
            y = np.float32(j)
            dx = one if horizontal else zero
            dy = zero if horizontal else one
            if horizontal:
                y += side * half
            else:
                x += side * half
            x1 = x - dx
            y1 = y - dy
            x2 = x + dx
            y2 = y + dy
            end1 = _sample(luma, x1, y1) - average
            end2 = _sample(luma, x2, y2) - average
            done1 = abs(end1) >= gradient
            done2 = abs(end2) >= gradient
            for k in range(1, steps.shape[0]):
                if done1 and done2:
                    break
                if not done1:
                    x1 -= dx * steps[k]
                    y1 -= dy * steps[k]
                    end1 = _sample(luma, x1, y1) - average
                    done1 = abs(end1) >= gradient
                if not done2:
                    x2 += dx * steps[k]
                    y2 += dy * steps[k]
                    end2 = _sample(luma, x2, y2) - average
                    done2 = abs(end2) >= gradient
            d1 = (np.float32(i) - x1) if horizontal else (np.float32(j) - y1)
            d2 = (x2 - np.float32(i)) if horizontal else (y2 - np.float32(j))
            nearer1 = d1 < d2
            offset = zero
            if ((end1 if nearer1 else end2) < zero) != (m < average):  # the edge passes on this side
                offset = half - min(d1, d2) / (d1 + d2)
            # Sub-pixel aliasing: a pixel far from its neighbourhood's mean is blended more.
            mean = (np.float32(2.0) * (n + s + w + e) + nw + ne + sw + se) / np.float32(12.0)
            f = min(max(abs(mean - m) / contrast, zero), one)
            f = (np.float32(3.0) - np.float32(2.0) * f) * f * f
            offset = max(offset, f * f * np.float32(SUBPIX))
            # Sample the frame that far towards the side: a blend of the pixel and its neighbour.
            oi = i
            oj = j
            if horizontal:
                oj = j + np.int64(side)
            else:
                oi = i + np.int64(side)
            for ch in range(3):
                a = np.float32(src[j, i, ch])
                dst[j, i, ch] = np.uint8(a + offset * (np.float32(src[oj, oi, ch]) - a) + half)
    chunk_size(old)


class Scratch:
    """The pass's buffers, kept from frame to frame: a copy of the frame and its luma."""

    def __init__(self) -> None:
        self.src: np.ndarray | None = None
        self.luma: np.ndarray | None = None

    def fit(self, shape: tuple[int, ...]) -> None:
        if self.src is None or self.src.shape != shape:
            self.src = np.empty(shape, np.uint8)
            self.luma = np.empty(shape[:2], np.float32)


def fxaa(frame: np.ndarray, scratch: Scratch | None = None) -> None:
    """Anti-alias ``frame`` (H, W, 3) uint8 in place."""
    scratch = scratch or Scratch()
    scratch.fit(frame.shape)
    np.copyto(scratch.src, frame)
    luma_kernel(scratch.src, scratch.luma)
    fxaa_kernel(scratch.src, scratch.luma, STEPS, frame)


def antialias_system(world: World) -> None:
    """FXAA over the frame the raster stage just finished (``render.aa: fxaa``)."""
    settings = world.resource("settings")
    if settings.aa != "fxaa" or not world.changed("framebuffer") or not world.has_resource("framebuffer"):
        return
    fxaa(world.resource("framebuffer"), world.resource("aa_scratch"))


def install(world: World) -> None:
    """The anti-aliasing plugin: its scratch buffers."""
    world.insert_resource("aa_scratch", Scratch())


SYSTEMS = (("raster", antialias_system),)
