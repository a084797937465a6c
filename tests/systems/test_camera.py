"""The camera: automatic framing, orbit and zoom from the input resource."""

import numpy as np
import pytest

from relief.engine.app import build_world, core_schedule
from relief.engine.preset import apply_overrides, defaults
from relief.engine.transform import orbit_angles


def small(*overrides):
    return apply_overrides(defaults(), ["terrain.size=65", "render.width=96", "render.height=72", *overrides], "test")


def test_auto_framing_shows_the_whole_terrain():
    world = build_world(small())
    core_schedule().run(world)
    cam = world.resource("scene").camera
    m = world.get(cam, "camera", "clip_from_view") @ world.get(cam, "camera", "view_from_world")
    mesh = world.get(world.resource("scene").terrain, "mesh")
    clip = np.c_[mesh.world_pos, np.ones(mesh.n_vertices)] @ m.T
    ndc = clip[:, :3] / clip[:, 3:]
    assert (clip[:, 3] > 0).all() and (np.abs(ndc[:, :2]) < 1).all()
    assert np.abs(ndc[:, 0]).max() > 0.6  # and fills a good part of the frame


def test_orbit_and_zoom_control():
    world = build_world(small())
    schedule = core_schedule()
    schedule.run(world)
    cam = world.resource("scene").camera
    target = world.get(cam, "camera", "target").copy()
    d0, yaw0, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    inp = world.resource("input")
    inp.orbit_dx = 100.0
    schedule.run(world)
    d1, yaw1, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    assert d1 == pytest.approx(d0) and yaw1 != pytest.approx(yaw0)
    inp.orbit_dx, inp.orbit_dy = 0.0, 1e5  # drag far past the pole: pitch stays below it
    schedule.run(world)
    _, _, pitch = orbit_angles(world.get(cam, "camera", "position"), target)
    assert np.degrees(pitch) <= 89.0 + 1e-9
    inp.orbit_dy, inp.zoom_steps = 0.0, 3.0
    schedule.run(world)
    d2, _, _ = orbit_angles(world.get(cam, "camera", "position"), target)
    assert d2 < d0


def test_the_readout_says_where_the_camera_is_and_where_it_looks():
    from relief.engine.app import build_world, core_schedule
    from relief.engine.sources import resolve
    from relief.systems.camera import ground_height, readout, surface

    world = build_world(resolve(None, ["terrain.size=33", "camera.position=[10, 30, 20]",
                                       "camera.target=[20, 30, 20]"]))
    core_schedule().run(world)
    ground = ground_height(surface(world), 10.0, 20.0)
    text = readout(world)
    assert text.startswith("x 10.0  z 20.0  altitude 30.0") and f"({30 - ground:,.1f} above ground)" in text
    assert text.endswith("heading 090° E")  # looking along +x
    c = world.resource("scene").camera
    world.set(c, "camera", "target", [10.0, 30.0, 10.0])  # along -z: north, heightmap row 0
    assert readout(world).endswith("heading 000° N")
    world.set(c, "camera", "position", [-50.0, 30.0, 20.0])
    assert "(off the map)" in readout(world)
