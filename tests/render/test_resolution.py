"""Foveated resolution on llvmpipe at 256x144: the inset matches the reference, the periphery is coarser."""

from __future__ import annotations

import math

import numpy as np
import pytest

from foveated.vision.display import get_display
from foveated.vision.layout import FoveationLayout

pytestmark = pytest.mark.gl

SIZE = (256, 144)
LAYOUT = FoveationLayout((100.4, 60.2), 44.0, 12.0, SIZE)
# Tolerance of the fovea against the reference. The inset's off-axis sub-frustum sees the same
# rays, but its clip coordinates are computed with another matrix, so float rounding can flip
# the coverage of a pixel on a triangle edge, and the procedural textures amplify last-bit
# differences of the world position. Measured (llvmpipe, 256x144 and 1280x720): mean 2e-6 to
# 7e-6, 97.6 % of fovea pixels within 1e-5, 99.99 % within 1e-3 (a quarter of an 8-bit step).
FOVEA_MEAN_ABS_TOL = 2e-5
FOVEA_CLOSE_ABS = 1e-3
FOVEA_CLOSE_SHARE = 0.999


@pytest.fixture(scope="module")
def method():
    from foveated.render.context import get_context
    from foveated.render.resolution import ResolutionMethod

    get_context()
    m = ResolutionMethod(SIZE, get_display("acer-cb280hk").resized(*SIZE))
    yield m
    m.release()


@pytest.fixture(scope="module")
def frames(method):
    return {v: method.render(LAYOUT, v, "low") for v in ("reference", "foveated", "peripheral")}


def test_fovea_matches_reference_within_tolerance(gl, frames):
    ref, fov = frames["reference"], frames["foveated"]
    fovea = LAYOUT.weight_map() >= 1.0
    d = np.abs(fov - ref)[fovea]
    assert d.mean() < FOVEA_MEAN_ABS_TOL, d.mean()
    assert (d.max(axis=-1) < FOVEA_CLOSE_ABS).mean() >= FOVEA_CLOSE_SHARE


def test_low_quality_periphery_differs_measurably(gl, frames):
    ref, fov, per = frames["reference"], frames["foveated"], frames["peripheral"]
    far = LAYOUT.weight_map() <= 0.0
    assert np.abs(fov - ref)[far].mean() > 5e-3
    np.testing.assert_array_equal(fov[far], per[far])  # same low-resolution pass outside the window


def test_peripheral_differs_in_every_region(gl, frames):
    ref, per = frames["reference"], frames["peripheral"]
    region = LAYOUT.region_map()
    for code in (0, 1, 2):
        assert np.abs(per - ref)[region == code].mean() > 2e-3, code


def test_higher_quality_is_closer(gl, method, frames):
    far = LAYOUT.weight_map() <= 0.0
    err = {q: np.abs(method.render(LAYOUT, "peripheral", q) - frames["reference"])[far].mean()
           for q in ("low", "medium", "high")}
    assert err["low"] > err["medium"] > err["high"] > 0


def test_reference_quality_foveated_is_near_the_reference(gl, method, frames):
    f = method.render(LAYOUT, "foveated", "reference")
    assert np.abs(f - frames["reference"]).mean() < FOVEA_MEAN_ABS_TOL


def test_two_renders_are_identical(gl, method, frames):
    np.testing.assert_array_equal(method.render(LAYOUT, "foveated", "low"), frames["foveated"])


def test_inset_rect_by_hand():
    from foveated.render.resolution import inset_rect

    # fixation (100.4, 60.2), R + 1 = 45: columns floor(55.4) = 55 .. ceil(145.4) = 146 (exclusive 147),
    # rows from the top floor(15.2) = 15 .. ceil(105.2) = 106 (exclusive 107); GL y = 144 - 107 .. 144 - 15
    assert inset_rect(LAYOUT) == (55, 37, 147, 129)
    assert inset_rect(FoveationLayout((-500.0, 60.0), 44.0, 12.0, SIZE)) is None
    assert inset_rect(FoveationLayout((0.0, 0.0), 44.0, 12.0, SIZE)) == (0, 144 - 46, 46, 144)


def test_work_model_counts_the_circle(method):
    wm = method.work_model(LAYOUT, "medium")
    assert wm["periphery_px"] == 128 * 72
    assert wm["inset_px"] == pytest.approx(math.pi * 45 ** 2, rel=0.02)
    s = LAYOUT.shares()
    assert method.ideal_work_ratio(LAYOUT, "medium") == pytest.approx(s["fovea"] + s["border"] + 0.25 * s["periphery"])


def test_upsampling_blur_kernel_by_hand(gl, method):
    # One low-resolution texel (i, j) lit (scale 0.5: 128x72 -> 256x144). The blur (blur.frag): a
    # bilinear tap at the corner of texels k, k+1, i.e. A[k] = (f[k] + f[k+1]) / 2, so 1/2 in
    # A[i-1] and A[i] per axis (1/4 each in 2-D). The upsampling taps A bilinearly at
    # low-resolution coordinate u - 1/2, u = (x + 0.5) / 2 - 0.5 for target pixel x; per axis that
    # is the mean of two bilinear taps of f at u -+ 1/2, for x = 2i-2 .. 2i+3:
    #   x = 2i-2: u = i-1.25, taps i-1.75 (0), i-0.75 (0.25)        -> 0.125
    #   x = 2i-1: u = i-0.75, taps i-1.25 (0), i-0.25 (0.75)        -> 0.375
    #   x = 2i:   u = i-0.25, taps i-0.75 (0.25), i+0.25 (0.75)     -> 0.5   (and mirrored)
    # and 0 elsewhere; the 2-D kernel is the outer product (sum 4 = 1/s^2: energy kept).
    ctx = gl
    lw, lh = method.low_size(0.5)
    i, j = 40, 30
    img = np.zeros((lh, lw, 4), np.float32)
    img[j, i, :3] = 1.0
    img[..., 3] = 1.0
    low = ctx.texture((lw, lh), 4, data=img.tobytes(), dtype="f4")
    low.filter = (ctx.LINEAR, ctx.LINEAR)
    low.repeat_x = low.repeat_y = False
    try:
        blurred = method._blur(low)
        b = np.frombuffer(blurred.read(), np.float32).reshape(lh, lw, 4)[:, :, 0]  # GL rows (j from the bottom)
        out = method._upsample(blurred)
        got = np.frombuffer(out.read(), np.float32).reshape(SIZE[1], SIZE[0], 4)[:, :, 0]
    finally:
        low.release()
    want_b = np.zeros((lh, lw))
    want_b[j - 1: j + 1, i - 1: i + 1] = 0.25
    np.testing.assert_allclose(b, want_b, atol=1e-7)  # weights 1/2: exact in 8-bit bilinear weights
    k = np.array([0.125, 0.375, 0.5, 0.5, 0.375, 0.125])
    want = np.zeros((SIZE[1], SIZE[0]))
    want[2 * j - 2: 2 * j + 4, 2 * i - 2: 2 * i + 4] = np.outer(k, k)
    np.testing.assert_allclose(got, want, atol=2e-3)  # llvmpipe quantises bilinear weights to 8 bits
    assert got.sum() == pytest.approx(4.0, rel=1e-3)


def test_inset_blend_follows_the_layout_weight(gl, method):
    # The inset is drawn over the upsampled periphery with alpha = weight: in the border the
    # foveated image is mix(peripheral, reference-like inset, w); check it against the two
    # stored frames (the inset equals the reference there within the fovea tolerance).
    ref = method.render(LAYOUT, "reference", "low")
    per = method.render(LAYOUT, "peripheral", "low")
    fov = method.render(LAYOUT, "foveated", "low")
    w = LAYOUT.weight_map()[..., None]
    border = (w[..., 0] > 0.05) & (w[..., 0] < 0.95)
    assert border.sum() > 500
    want = per + w * (ref - per)
    d = np.abs(fov - want)[border]
    assert d.mean() < 1e-4, d.mean()


def test_inset_mask_keeps_the_circle_and_rejects_the_corners(gl, method):
    # The mask pass (inset.vert + mask.frag) lets the G-buffer pass write only inside the
    # 16-gon circumscribing radius R + 1: every pixel centre within R + 1 of the fixation gets
    # geometry (the nave is closed), none beyond the polygon's corners.
    from foveated.render.resolution import INSET_SIDES, MASK_MARGIN_PX, inset_rect

    rect = inset_rect(LAYOUT)
    method._fovea_gbuffer(LAYOUT, rect)
    x0, y0, x1, y1 = rect
    gb = method.renderer.gbuffer(method._inset_capacity(LAYOUT))
    cw, ch = gb.size
    w = np.frombuffer(gb.position.read(), np.float32).reshape(ch, cw, 4)[: y1 - y0, : x1 - x0, 3]
    cols = np.arange(x0, x1)[None, :]
    rows = SIZE[1] - 1 - np.arange(y0, y1)[:, None]  # GL rows -> rows from the top
    r = np.hypot(cols - LAYOUT.fixation_px[0], rows - LAYOUT.fixation_px[1])
    radius = LAYOUT.foveal_radius_px + MASK_MARGIN_PX
    assert np.all(w[r < radius] == 1.0)
    outside = r > radius / math.cos(math.pi / INSET_SIDES) + 0.5
    assert outside.sum() > 500 and np.all(w[outside] == 0.0)


def test_inset_mask_writes_depth_only(gl, method):
    # The mask pass has no colour outputs: drawn into the G-buffer's colour targets it left
    # undefined values there (0 and NaN on llvmpipe), which a pixel without geometry inside the
    # window would then have shown. It must leave position and normal as they were.
    from foveated.render.resolution import inset_rect

    rect = inset_rect(LAYOUT)
    x0, y0, x1, y1 = rect
    gb = method.renderer.gbuffer(method._inset_capacity(LAYOUT))
    vp = (0, 0, x1 - x0, y1 - y0)
    gb.fbo.use()
    gb.fbo.clear(7.0, 7.0, 7.0, 7.0, depth=0.0, viewport=vp)
    method._fovea_mask(LAYOUT, rect, gb)
    cw, ch = gb.size
    for tex in (gb.position, gb.normal):
        a = np.frombuffer(tex.read(), np.float32).reshape(ch, cw, 4)[: y1 - y0, : x1 - x0]
        assert np.all(a == 7.0)
    d = np.frombuffer(gb.depth.read(), np.float32).reshape(ch, cw)[: y1 - y0, : x1 - x0]
    assert d.min() == 0.0 and d.max() == 1.0        # the polygon at depth 1, the corners still 0
