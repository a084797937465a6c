"""Triangle light classes (ShadowMap.classify): the triangles whose every pixel gets the same
shadow test result, found once the light stops, so the main pass skips their pixels' tests —
exact (the same picture to the bit), found a budget at a time, dropped when the light moves."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve


def scene(*extra, size=(96, 72)):
    return apply_overrides(resolve(None, [], size),
                           ["terrain.size=97", "terrain.max_height=40", "render.shadows=true", "render.shadow_method=map",
                            "render.shadow_map=256", "render.shadow_filter=none", "render.sky=false", "render.fog=0",
                            "light.type=directional", "light.direction=[1.0, -0.55, 0.35]", *extra], "classes test")


def still_frames(world, schedule, n):
    for _ in range(n):
        world.mark_changed("camera")  # the camera "moves": the main pass draws again
        schedule.run(world)


def test_classes_are_exact_where_they_are_given():
    """Every point of a triangle classed lit (hidden) passes (fails) the main pass's test against
    the map, every PCF tap; sampled densely, vertices and edges included."""
    for filt, radius in (("none", 0), ("pcf3", 1)):
        world = build_world(scene(f"render.shadow_filter={filt}"))
        schedule = core_schedule()
        schedule.run(world)
        still_frames(world, schedule, 40)
        mesh = world.get(world.resource("scene").terrain, "mesh")
        shadow = world.get(world.resource("scene").light, "shadow")
        assert shadow.classes_done(mesh)
        classes = shadow.classes_for(mesh)
        lit, hidden = classes == 1, classes == 0
        assert lit.mean() > 0.1 and hidden.mean() > 0.1, (filt, lit.mean(), hidden.mean())  # the scene has both
        rng = np.random.default_rng(radius)
        w = np.concatenate([np.eye(3), [[0.5, 0.5, 0], [0, 0.5, 0.5], [0.5, 0, 0.5]], rng.dirichlet((1, 1, 1), 40)])
        tex = shadow.receiver_tex[:, :3].astype(np.float64)
        size = shadow.size
        for want, sel in ((1.0, lit), (0.0, hidden)):
            tris = mesh.triangles[sel]
            pts = np.einsum("sk,tkc->tsc", w, tex[tris])  # (T, samples, (u, v, d))
            iu = np.floor(pts[..., 0]).astype(np.int64)
            iv = np.floor(pts[..., 1]).astype(np.int64)
            d = pts[..., 2]
            passed = np.zeros(d.shape)
            for dy in range(-radius, radius + 1):
                for dx in range(-radius, radius + 1):
                    x, y = iu + dx, iv + dy
                    inside = (x >= 0) & (y >= 0) & (x < size) & (y < size)
                    texel = np.where(inside, shadow.depth[np.clip(y, 0, size - 1), np.clip(x, 0, size - 1)], np.inf)
                    passed += d <= texel
            fraction = passed / (2 * radius + 1) ** 2
            assert (fraction == want).all(), (filt, want, int((fraction != want).any(axis=1).sum()))


@pytest.mark.parametrize("extra", [(), ("render.shadow_filter=pcf3",), ("render.shading=flat",),
                                   ("render.shading=phong",)])
def test_pictures_with_classes_are_the_pictures_without(extra, monkeypatch):
    """The first frame has no classes (the light has just been set); once they are all found,
    the same view draws the same picture to the bit, the classes skipping most pixels' tests,
    by numba's loop over the bands (cells in pairs); a first launch's driver (one by one), which
    does not read them, draws it too."""
    from relief.systems.raster.kernels import DISPATCH

    world = build_world(scene(*extra))
    schedule = core_schedule()
    schedule.run(world)
    mesh = world.get(world.resource("scene").terrain, "mesh")
    shadow = world.get(world.resource("scene").light, "shadow")
    assert shadow.classes_for(mesh) is None
    first = world.resource("framebuffer").copy()
    still_frames(world, schedule, 40)
    assert shadow.classes_done(mesh) and (shadow.classes >= 0).mean() > 0.3
    np.testing.assert_array_equal(world.resource("framebuffer"), first)
    if not extra:
        monkeypatch.setitem(DISPATCH, "threads", True)
        still_frames(world, schedule, 1)
        np.testing.assert_array_equal(world.resource("framebuffer"), first)


def test_classes_are_found_a_budget_at_a_time_and_start_over_when_the_map_changes():
    world = build_world(scene())
    schedule = core_schedule()
    schedule.run(world)
    mesh = world.get(world.resource("scene").terrain, "mesh")
    shadow = world.get(world.resource("scene").light, "shadow")
    radius = world.resource("settings").pcf_radius
    shadow.classify(mesh, radius, budget=10 ** 9)
    whole = shadow.classes.copy()
    shadow.placements += 1  # as a new pass or new receivers would
    assert shadow.classes_for(mesh) is None and not shadow.classes_done(mesh)
    shadow.classify(mesh, radius, budget=1)  # at least one chunk
    assert shadow.classes_next == 1 and not shadow.classes_done(mesh)
    first = slice(mesh.chunk_start[0], mesh.chunk_end[0])
    np.testing.assert_array_equal(shadow.classes[first], whole[first])
    assert (shadow.classes[mesh.chunk_end[0]:] == -1).all()  # not classed yet: tested pixel by pixel
    steps = 1
    while not shadow.classes_done(mesh):
        shadow.classify(mesh, radius, budget=3 * int(mesh.chunk_end[0] - mesh.chunk_start[0]))
        steps += 1
    assert steps > 2
    np.testing.assert_array_equal(shadow.classes, whole)


def test_a_moving_light_gets_no_classes_and_a_stopped_one_gets_them():
    world = build_world(scene())
    schedule = core_schedule()
    schedule.run(world)
    lt = world.resource("scene").light
    mesh = world.get(world.resource("scene").terrain, "mesh")
    for k in range(4):  # the light moves every frame: the map is redrawn, no frame classes
        world.set(lt, "light", "direction", [1.0, -0.55 - 0.01 * (k + 1), 0.35])
        schedule.run(world)
        assert world.get(lt, "shadow").classes_for(mesh) is None
    still_frames(world, schedule, 1)
    shadow = world.get(lt, "shadow")
    assert shadow.classes_for(mesh) is not None  # started on the first frame the light held still
    still_frames(world, schedule, 40)
    assert shadow.classes_done(mesh)


def test_point_lights_and_frame_meshes_are_not_classed():
    world = build_world(scene("light.type=point", "light.position=[48, 90, 30]"))
    schedule = core_schedule()
    schedule.run(world)
    still_frames(world, schedule, 3)
    mesh = world.get(world.resource("scene").terrain, "mesh")
    assert world.get(world.resource("scene").light, "shadow").classes_for(mesh) is None
    world = build_world(scene("render.lod.max_error_px=1"))
    schedule = core_schedule()
    schedule.run(world)
    still_frames(world, schedule, 3)
    mesh = world.get(world.resource("scene").terrain, "mesh")
    assert mesh.vertex_group  # the level of detail's frame mesh
    assert world.get(world.resource("scene").light, "shadow").classes_for(mesh) is None


def test_a_first_launch_leaves_the_classes_to_its_helper_unless_they_are_cached(monkeypatch):
    import relief.engine.jit as jit
    from relief.systems.raster.kernels import DISPATCH, may_compile
    from relief.systems.shadow.kernels import light_classes_kernel

    for threads, warm, want in ((False, False, True), (True, False, False), (True, True, True), (True, None, True)):
        monkeypatch.setitem(DISPATCH, "threads", threads)
        monkeypatch.setattr(jit, "cache_is_warm", lambda dispatcher, warm=warm: warm)
        assert may_compile(light_classes_kernel) is want, (threads, warm)
