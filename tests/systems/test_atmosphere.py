"""Sky and haze: the gradient by view elevation, the sun's glow, haze growing with distance, and
a still frame that stays still."""

import numpy as np

from relief.engine.app import build_world, core_schedule
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve
from relief.systems.atmosphere import sky_colors

# Level with the terrain's middle, looking across it: the horizon runs through the frame.
LEVEL = ["camera.position=[-200, 20, 128]", "camera.target=[128, 20, 128]", "camera.up=[0, 1, 0]",
         "camera.fov_y=60", "render.width=80", "render.height=60"]


def _frame(*overrides):
    world = build_world(apply_overrides(resolve("default"), [*LEVEL, *overrides], "test"))
    schedule = core_schedule()
    schedule.run(world)
    return world, schedule


def test_the_sky_pales_from_the_zenith_to_the_horizon():
    world, _ = _frame("light.direction=[1, -1, 0]")  # the sun behind the camera
    fb = world.resource("framebuffer").astype(np.float64)
    depth = world.resource("depth")
    zenith, horizon = sky_colors(world.resource("settings").background)
    top = fb[0, np.isinf(depth[0])].mean(axis=0)
    row = 29  # the horizon is between rows 29 and 30 of 60, where the terrain hides it
    col = np.flatnonzero(np.isinf(depth[row]))
    assert len(col) == 0 or np.abs(fb[row, col].mean(axis=0) - horizon).max() < 12
    # 30° above the horizon (the frame's top edge) the sky is most of the way to the zenith colour
    assert np.abs(top - zenith).sum() < np.abs(top - horizon).sum()
    assert fb[0, 0, 2] != fb[20, 0, 2] or np.isfinite(depth[20, 0])  # a gradient, not one colour


def test_no_sky_keeps_the_flat_background():
    world, _ = _frame("render.sky=false", "render.fog=0")
    fb, depth = world.resource("framebuffer"), world.resource("depth")
    assert (fb[np.isinf(depth)] == np.asarray(world.resource("settings").background, np.uint8)).all()


def test_the_sun_glows_where_it_stands():
    world, _ = _frame("light.direction=[-1, -0.35, 0]")  # the sun ahead of the camera, 19° up
    fb = world.resource("framebuffer").astype(np.int64)
    depth = world.resource("depth")
    sky = np.isinf(depth)
    brightness = fb.sum(axis=-1)
    glow = np.where(sky, brightness, -1)
    js, is_ = np.nonzero(glow >= glow.max() - 3)
    j, i = int(round(js.mean())), int(round(is_.mean()))
    # The brightest sky is around the sun: tan(elevation) 0.35, in the middle of the frame.
    assert abs(i + 0.5 - 40) <= 1.5 and abs(j + 0.5 - (1 - 0.35 / np.tan(np.radians(30))) * 30) <= 1.5
    plain, _ = _frame("light.direction=[1, -0.35, 0]")  # the same sun behind the camera
    assert brightness[j, i] > plain.resource("framebuffer").astype(np.int64)[j, i].sum() + 60


def test_haze_grows_with_distance_and_fog_zero_is_none():
    clear, _ = _frame("render.fog=0", "render.sky=false")
    hazy, _ = _frame("render.fog=1.0", "render.sky=false")
    a = clear.resource("framebuffer").astype(np.float64)
    b = hazy.resource("framebuffer").astype(np.float64)
    depth = clear.resource("depth")
    terrain = np.isfinite(depth)
    target = np.asarray(clear.resource("settings").background, np.float64)
    # haze moves each pixel towards the haze colour by 1 - exp(-(d / W)^2), W = 256, d the
    # distance along the pixel's ray: its view depth times the ray's length per unit of depth
    t = np.tan(np.radians(30))
    j, i = np.mgrid[0:60, 0:80]
    n = np.sqrt(1.0 + (((i + 0.5) / 40 - 1) * t * 4 / 3) ** 2 + ((1 - (j + 0.5) / 30) * t) ** 2)
    want = np.where(terrain, 1 - np.exp(-(np.where(terrain, depth, 0) * n / 256.0) ** 2), np.nan)
    got = np.where(terrain[..., None], (b - a) / np.where(np.abs(target - a) > 20, target - a, np.nan), np.nan)
    ok = terrain & np.isfinite(got).all(axis=-1)
    assert ok.sum() > 100
    assert np.abs(got[ok].mean(axis=-1) - want[ok]).max() < 0.05
    near, far = np.percentile(depth[terrain], [10, 90])
    assert want[terrain & (depth > far)].mean() > want[terrain & (depth < near)].mean() + 0.2


def test_a_still_frame_is_hazed_once():
    world, schedule = _frame("render.fog=1.0")
    first = world.resource("framebuffer").copy()
    schedule.run(world)
    schedule.run(world)
    assert np.array_equal(world.resource("framebuffer"), first)


def _sky_reference(depth, world_from_view, ndc_scale, gradient, to_sun, sun, color):
    """Slow reference: every empty pixel's view ray, its gradient entry and the sun's glow."""
    f = np.float32
    height, width = depth.shape
    m = world_from_view.astype(np.float32)
    out = color.copy()
    for j in range(height):
        vy = f((1.0 - (j + 0.5) * 2.0 / height) * ndc_scale[1])
        for i in range(width):
            if np.isfinite(depth[j, i]):
                continue
            vx = f(-ndc_scale[0]) + f(0.5) * f(2.0 * ndc_scale[0] / width) + f(i) * f(2.0 * ndc_scale[0] / width)
            ray = m @ np.array([vx, vy, -1.0], np.float32)
            ray = ray / np.sqrt(np.float32(ray @ ray))
            k = int((ray[1] + 1.0) * 0.5 * (len(gradient) - 1) + 0.5)
            c = float(ray @ to_sun)
            w = 0.2 * c ** 16 + 0.8 * c ** 1024 if c > 0.5 else 0.0
            out[j, i] = np.minimum(gradient[k] + w * sun, 255.0) + 0.5
    return out


def test_the_sky_kernel_paints_every_empty_pixel_as_its_ray_sees_the_sky_and_sun():
    # the sun ahead, at the side and behind; the lower rows and part of one left to the terrain,
    # and a pixel here and there
    from relief.engine.transform import look_at
    from relief.systems.atmosphere import sky_gradient, sky_kernel

    rng = np.random.default_rng(3)
    height, width = 48, 200
    zenith, horizon = sky_colors([90, 140, 210])
    gradient = sky_gradient(zenith, horizon)
    sun = np.array([255.0, 230.0, 190.0], np.float32)
    for sun_dir in ([0.2, 0.25, -1.0], [0.9, 0.1, -0.3], [0.0, 0.3, 1.0]):  # ahead, at the side, behind
        to_sun = np.asarray(sun_dir) / np.linalg.norm(sun_dir)
        view = look_at([0.0, 0.0, 0.0], [0.0, 0.05, -1.0], [0.0, 1.0, 0.0])
        world_from_view = np.ascontiguousarray(view[:3, :3].T)
        ndc_scale = np.array([np.tan(np.radians(35)) * width / height, np.tan(np.radians(35))])
        depth = np.where(rng.random((height, width)) < 0.2, np.float32(5.0), np.float32(np.inf)).astype(np.float32)
        depth[30:, :] = 7.0  # terrain below the horizon: whole runs covered
        depth[10, 96:] = 7.0
        color = rng.integers(0, 256, (height, width, 3)).astype(np.uint8)
        want = _sky_reference(depth, world_from_view, ndc_scale, gradient, to_sun, sun, color)
        got = color.copy()
        sky_kernel(got, depth, world_from_view, ndc_scale, gradient, to_sun, sun, True)
        assert np.array_equal(got[np.isfinite(depth)], color[np.isfinite(depth)])  # the terrain's pixels kept
        diff = np.abs(got.astype(np.int64) - want)
        assert diff.max() <= 1 and (diff == 0).mean() > 0.99, sun_dir
