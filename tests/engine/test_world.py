import numpy as np
import pytest

from relief.engine.schedule import FrameStats, Schedule
from relief.engine.world import World

POSE = np.dtype([("x", np.float64), ("v", np.float32, 3)])


def make_world() -> World:
    w = World()
    w.register_table("pose", POSE)
    w.register_array("blob")
    w.insert_resource("frame_stats", FrameStats())
    return w


def test_entities_and_table_rows():
    w = make_world()
    a, b, c = w.spawn(), w.spawn(), w.spawn()
    assert len({a, b, c}) == 3
    for e, x in ((a, 1.0), (b, 2.0), (c, 3.0)):
        w.insert(e, "pose", x=x, v=[x, x, x])
    assert w.get(b, "pose", "x") == 2.0
    w.despawn(a)  # the last row moves into the hole; lookups still find every entity
    assert w.get(c, "pose", "x") == 3.0
    assert w.get(b, "pose", "x") == 2.0
    assert sorted(w.query("pose")) == [b, c]
    assert w.table("pose").column("x").tolist() == [3.0, 2.0]
    with pytest.raises(KeyError):
        w.get(a, "pose", "x")


def test_table_grows_past_capacity():
    w = make_world()
    es = [w.spawn() for _ in range(50)]
    for i, e in enumerate(es):
        w.insert(e, "pose", x=float(i))
    assert [w.get(e, "pose", "x") for e in es] == [float(i) for i in range(50)]


def test_array_components_and_duplicate_registration():
    w = make_world()
    e = w.spawn()
    arr = np.arange(4, dtype=np.float32)
    w.insert(e, "blob", arr)
    assert w.get(e, "blob") is arr
    assert w.has(e, "blob") and not w.has(e, "pose")
    with pytest.raises(KeyError):
        w.register_array("blob")
    with pytest.raises(KeyError):
        w.insert(99, "blob", arr)
    tick = w.changed_tick("blob")
    w.tick += 1
    other = np.ones(2)
    w.put(e, "blob", other)  # replaces, and records the change
    assert w.get(e, "blob") is other and w.changed_tick("blob") == tick + 1
    f = w.spawn()
    w.put(f, "blob", arr)  # or attaches
    assert w.get(f, "blob") is arr
    with pytest.raises(KeyError):
        w.put(99, "blob", arr)


def test_change_detection_is_relative_to_each_systems_last_run():
    w = make_world()
    e = w.spawn()
    w.insert(e, "pose", x=0.0)
    seen: list[bool] = []
    writes = {"n": 0}

    def reader(world):
        seen.append(world.changed("pose"))

    def writer(world):
        if writes["n"] < 1:
            world.set(e, "pose", "x", 5.0)
            writes["n"] += 1

    s = Schedule().add("update", reader).add("raster", writer)
    s.run(w)  # reader: inserted before its first run -> changed; writer then writes
    s.run(w)  # reader sees the writer's change from the previous frame
    s.run(w)  # nothing changed since
    assert seen == [True, True, False]


def test_schedule_runs_stages_in_order_and_times_each_system():
    w = make_world()
    order = []

    def present_system(world):
        order.append("present")

    def input_system(world):
        order.append("input")

    s = Schedule().add("present", present_system).add("input", input_system)
    stats = s.run(w)
    assert order == ["input", "present"]
    assert set(stats.systems_ms) == {"input", "present"}
    assert stats.frame == 1 and stats.frame_ms >= 0.0
    with pytest.raises(KeyError):
        s.add("nonsense", input_system)


def test_a_system_sees_when_its_own_frame_began():
    """frame_ms is the last whole frame's; ``started`` lets the present time the frame it is in
    (the HUD's mean frame time took the previous frame's, so a slow first frame skewed it)."""
    import time

    w = make_world()
    seen = []

    def setup_system(world):
        if world.resource("frame_stats").frame == 0:
            time.sleep(0.2)  # a first frame that generates and compiles

    def present_system(world):
        stats = world.resource("frame_stats")
        seen.append(((time.perf_counter() - stats.started) * 1e3, stats.frame_ms))

    s = Schedule().add("update", setup_system).add("present", present_system)
    s.run(w)
    s.run(w)
    assert seen[0][0] >= 200.0 and seen[1][0] < 100.0  # each frame's own time
    assert seen[1][1] >= 200.0  # while frame_ms still holds the first frame's


def test_mark_changed_and_resources():
    w = make_world()
    w.insert_resource("fb", np.zeros(3))
    tick = w.changed_tick("fb")
    w.tick += 5
    w.mark_changed("fb")
    assert w.changed_tick("fb") == tick + 5
    with pytest.raises(KeyError):
        w.resource("missing")


def test_single_and_row_views():
    import numpy as np

    from relief.engine.world import World

    world = World()
    world.register_table("camera", np.dtype([("position", np.float64, 3), ("fov_y", np.float64)]))
    world.register_array("mesh")
    with pytest.raises(KeyError, match="0 entities"):
        world.single("camera")
    cam = world.spawn()
    world.insert(cam, "camera", fov_y=60.0)
    world.insert(cam, "mesh", "m")
    assert world.single("camera") == cam and world.single("mesh") == cam
    row = world.row("camera")
    tick = world.changed_tick("camera")
    world.tick += 1
    world.set(cam, "camera", "position", [1.0, 2.0, 3.0])
    assert row["position"].tolist() == [1.0, 2.0, 3.0] and row["fov_y"] == 60.0  # a live view
    assert world.changed_tick("camera") > tick
    other = world.spawn()
    world.insert(other, "camera")
    with pytest.raises(KeyError, match="2 entities"):
        world.single("camera")
    assert world.row("camera", other)["fov_y"] == 0.0
