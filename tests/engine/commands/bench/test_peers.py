"""The benchmark peers: OpenGL on llvmpipe draws the same picture; the noise comparison runs.

The peers are optional for users but installed by CI (moderngl through the dev extra, Mesa's
EGL packages and pyfastnoisesimd by .ci/run), which sets RELIEF_REQUIRE_PEERS=1 so that a
missing peer fails there instead of skipping.
"""

import builtins
import os

import numpy as np
import pytest

from relief.engine.errors import ReliefError
from relief.engine.preset import apply_overrides
from relief.engine.sources import resolve

REQUIRED = os.environ.get("RELIEF_REQUIRE_PEERS") == "1"


def _skip_or_fail(why: str):
    if REQUIRED:
        pytest.fail(why)
    pytest.skip(why)


@pytest.fixture(scope="module")
def gl():
    from relief.engine.commands.bench.peers import gl_context

    try:
        ctx = gl_context()
    except ReliefError as exc:
        _skip_or_fail(str(exc))
    ctx.release()


# what the peer draws: one band per vertex (the default bands blend and follow the slope)
HARD = [f"materials.{i}.{k}" for i in range(5) for k in ("blend=0", "max_slope_deg=90")]


def _scene(*overrides):
    return apply_overrides(resolve(None, [], (160, 120)), ["render.shadows=true", "render.shadow_method=map",
                                                                "render.sky=false", "render.fog=0",
                                                                "materials.0.clear_depth=0", *HARD, *overrides],
                           "test")


@pytest.mark.slow
@pytest.mark.parametrize(("overrides", "mean", "close"), [
    ((), 0.5, 0.99),
    (("render.shadow_filter=pcf3",), 0.5, 0.99),
    (("render.shadows=false",), 0.5, 0.99),
    # A point light's shadow map is a perspective one, where OpenGL's polygon offset (in depth
    # buffer units) and Relief's slope-scaled offset (in NDC depth) part more along shadow edges.
    (("light.type=point", "light.position=[40, 90, 40]"), 2.5, 0.9),
])
def test_the_gl_peer_draws_the_same_picture(gl, overrides, mean, close):
    from relief.engine.commands.bench import BenchScene
    from relief.engine.commands.bench.peers import GLPeer

    relief = BenchScene(_scene(*overrides))
    relief.frame()
    peer = GLPeer(relief.world)
    try:
        peer.frame()
        theirs = peer.image().astype(np.int16)
    finally:
        peer.release()
    ours = relief.world.resource("framebuffer").astype(np.int16)
    diff = np.abs(theirs - ours).max(axis=2)
    # Same mesh, camera, light, shadow map and formula: the pictures agree but for rounding,
    # and for a few pixels on silhouettes and shadow edges where the two rasterizers' sample
    # positions or depth offsets decide differently.
    assert diff.mean() < mean
    assert (diff <= 8).mean() > close


def test_block_ratios_pair_each_block_with_the_peers_next():
    from relief.engine.commands.bench.peers import BLOCK, block_ratios

    ours = [1.0] * BLOCK + [3.0] * BLOCK  # the machine slowed by 3 for the second pair of blocks
    theirs = [4.0] * BLOCK + [12.0] * BLOCK
    assert block_ratios(ours, theirs) == [0.25, 0.25]
    assert block_ratios([2.0, 2.0], [8.0, 8.0, 8.0]) == [0.25]  # fewer frames than a block


@pytest.mark.slow
def test_peer_bench_reports_both_renderers(gl):
    from relief.engine.commands.bench.peers import peer_bench

    r = peer_bench(_scene(), frames=4, moving_light=True)
    assert r["relief_ms"] > 0 and r["peer_ms"] > 0
    assert r["ratio"] == pytest.approx(r["relief_ms"] / r["peer_ms"])
    assert r["paired_ratio"] == pytest.approx(r["relief_ms"] / r["peer_ms"])  # 4 frames: one short block
    assert "llvmpipe" in r["peer"] and r["moving_light"] and r["triangles"] > 0
    assert r["mean_abs_difference"] < 3  # the light turned alike in both


@pytest.mark.slow
def test_the_moving_light_turns_the_peers_shadows(gl):
    from relief.engine.commands.bench import BenchScene
    from relief.engine.commands.bench.peers import GLPeer

    scene = BenchScene(_scene("light.direction=[-1, -0.3, -0.2]"), moving_light=True)
    peer = GLPeer(scene.world, moving_light=True)
    try:
        peer.frame()
        first = peer.image().copy()
        for _ in range(30):
            peer.frame()
        assert not np.array_equal(first, peer.image())
    finally:
        peer.release()


@pytest.mark.slow
def test_noise_bench_times_both_libraries():
    from relief.engine.commands.bench.peers import noise_bench

    try:
        r = noise_bench(size=128, repeats=2)
    except ReliefError as exc:
        _skip_or_fail(str(exc))
    assert r["relief_s"] > 0 and r["peer_s"] > 0 and r["relief_heightmap_s"] >= r["relief_s"]
    assert r["ratio"] == pytest.approx(r["relief_s"] / r["peer_s"])
    assert r["size"] == 128 and r["octaves"] == 6


def test_a_missing_peer_is_one_clear_error(monkeypatch, capsys):
    from relief.engine.commands.cli import main

    real_import = builtins.__import__

    def no_peers(name, *args, **kwargs):
        if name in ("pyfastnoisesimd", "moderngl"):
            raise ImportError(f"No module named {name!r}")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_peers)
    assert main(["bench", "--noise", "64"]) == 2
    err = capsys.readouterr().err
    assert "pyfastnoisesimd" in err and "--no-build-isolation" in err and err.count("\n") == 1
    assert main(["bench", "--set", "terrain.size=33", "--size", "64x48", "--peer", "gl", "--frames", "2"]) == 2
    err = capsys.readouterr().err
    assert "moderngl" in err and ".[bench]" in err and err.count("\n") == 1


def test_the_gl_peer_refuses_what_it_cannot_draw_alike(capsys):
    from relief.engine.commands.cli import main

    args = ["bench", "--set", "terrain.size=33", "--size", "64x48", "--peer", "gl", "--frames", "2"]
    assert main([*args, "--set", "render.shading=flat"]) == 2
    err = capsys.readouterr().err
    assert "Gouraud shading only" in err and "render.shading: flat" in err and err.count("\n") == 1


def test_the_gl_peer_refuses_blended_or_slope_bands_before_it_opens_a_context():
    from relief.engine.app import build_world, core_schedule
    from relief.engine.commands.bench.peers import GLPeer
    from relief.engine.errors import ReliefError

    for extra in ("materials.2.blend=0.1", "materials.2.max_slope_deg=40"):
        world = build_world(_scene("terrain.size=17", extra))  # the override comes after HARD's
        core_schedule().run(world)
        with pytest.raises(ReliefError, match="one band per vertex"):
            GLPeer(world)
