"""The command line: outputs, help, and every user mistake as status 2 with one clear line."""

import json
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from relief.engine.commands.cli import COMMANDS, main

SMALL = ["--set", "terrain.size=33", "--size", "64x48"]


def run(args, capsys):
    code = main(args)
    out, err = capsys.readouterr()
    return code, out, err


def test_render_writes_a_png(tmp_path, capsys):
    out = tmp_path / "frame.png"
    code, stdout, _ = run(["render", *SMALL, "-o", str(out)], capsys)
    assert code == 0 and str(out) in stdout
    with Image.open(out) as im:
        assert im.size == (64, 48) and im.mode == "RGB"


def test_render_a_heightmap_png_source(tmp_path, capsys):
    src = tmp_path / "h.png"
    Image.fromarray((np.add.outer(np.arange(40), np.arange(40)) * 3).astype(np.uint8), "L").save(src)
    code, _, _ = run(["render", str(src), "--size", "40x30", "-o", str(tmp_path / "f.png")], capsys)
    assert code == 0 and (tmp_path / "f.png").exists()


@pytest.mark.parametrize("bits", [8, 16])
def test_heightmap_command(tmp_path, capsys, bits):
    out = tmp_path / "h.png"
    code, _, err = run(["heightmap", "--set", "terrain.size=33", "-o", str(out), "--bits", str(bits)], capsys)
    assert code == 0
    with Image.open(out) as im:
        assert im.size == (33, 33)
        assert im.mode == ("L" if bits == 8 else "I;16")
    assert ("warning" in err) == (bits == 8)


def test_presets_lists_builtins(capsys):
    code, out, _ = run(["presets"], capsys)
    assert code == 0
    assert "default" in out and "usgs-real1" in out


def test_bench_says_the_triangles_a_level_of_detail_draws(capsys):
    from relief.engine.commands.bench import print_bench

    code, out, _ = run(["bench", *SMALL, "--frames", "1"], capsys)
    assert code == 0 and f"{2 * 32 * 32:,} triangles ({2 * 32 * 32:,} in view)" in out.splitlines()[0]
    code, out, _ = run(["bench", *SMALL, "--set", "terrain.size=65", "--set", "render.lod.max_error_px=1", "--frames", "1",
                        "--json"], capsys)
    assert code == 0
    report = json.loads(out)
    # the frame mesh's triangles are its nodes' (grids, and skirts where levels meet), not its
    # spare slots too: here 16 nodes of one level, no skirts
    from relief.systems.lod.kernels import NODE

    assert report["lod_nodes"] == 16
    assert report["triangles"] == 2 * NODE * NODE * 16 >= report["triangles_considered"] > 0
    print_bench(report)  # what the same run prints without --json
    line = capsys.readouterr().out.splitlines()[0]
    assert f"{report['triangles_considered']:,} triangles in view ({report['lod_nodes']} LOD nodes)" in line


def test_bench_json_has_the_contract_keys(capsys):
    code, out, _ = run(["bench", *SMALL, "--frames", "3", "--json"], capsys)
    assert code == 0
    report = json.loads(out)
    for key in ("frame_ms", "systems", "triangles", "width", "height"):
        assert key in report
    assert report["triangles"] == 2 * 32 * 32 and (report["width"], report["height"]) == (64, 48)
    assert {"raster", "shading", "vertex", "present"} <= set(report["systems"])
    assert report["frame_ms"] > 0


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["render", "--set", "camera.fov_y=500", "-o", "{tmp}/x.png"], "camera.fov_y: expected a number in [1, 179], got 500"),
        (["render", "--set", "terrain.sizee=3", "-o", "{tmp}/x.png"], "did you mean 'size'"),
        (["render", "--set", "nonsense", "-o", "{tmp}/x.png"], "expected KEY=VALUE"),
        (["render", "--size", "0x0", "-o", "{tmp}/x.png"], "--size: expected WIDTHxHEIGHT"),
        (["render", "--size", "big", "-o", "{tmp}/x.png"], "--size: expected WIDTHxHEIGHT"),
        (["render", "{tmp}/missing.yaml", "-o", "{tmp}/x.png"], "missing.yaml: cannot read preset"),
        (["render", "{tmp}/missing.png", "-o", "{tmp}/x.png"], "no such heightmap file"),
        (["render", "{tmp}/notes.txt", "-o", "{tmp}/x.png"], "expected a preset .yaml, a heightmap (.png, .tif"),
        (["render", "-o", "{tmp}/no/such/dir/x.png"], "does not exist"),
        (["render", "-o", "{tmp}"], "is a directory"),
        (["render", "{tmp}/bad.yaml", "-o", "{tmp}/x.png"], "bad.yaml: terrain.octaves: expected an integer in [1, 16], got 0"),
        (["render", "{tmp}/fake.png", "-o", "{tmp}/x.png"], "fake.png: not an image file"),
        (["bench", "--frames", "0"], "--frames: expected a positive integer"),
        (["bench", "--noise", "8"], "--noise: expected a map size from 16 to 8192, got 8"),
        (["bench", "--noise", "100000"], "--noise: expected a map size from 16 to 8192, got 100000"),
        (["render", "{tmp}/one.png", "-o", "{tmp}/x.png"], "one.png: heightmap is 1x1 pixels; it needs at least 2x2"),
        (["render", "{tmp}/nomap.yaml", "-o", "{tmp}/x.png"], "gone.png: cannot read heightmap"),
        (["render", "{tmp}/colour.yaml", "-o", "{tmp}/x.png"], "terrain.luminance: true uses its brightness"),
    ],
)
def test_user_errors_exit_2_with_one_line(tmp_path, capsys, args, fragment):
    (tmp_path / "bad.yaml").write_text("terrain:\n  octaves: 0\n")
    (tmp_path / "fake.png").write_text("this is not a png")
    (tmp_path / "notes.txt").write_text("hi")
    Image.fromarray(np.zeros((1, 1), np.uint8)).save(tmp_path / "one.png")
    (tmp_path / "nomap.yaml").write_text("terrain: {heightmap: gone.png}\n")
    rgb = np.zeros((4, 4, 3), np.uint8)
    rgb[..., 0] = 255
    Image.fromarray(rgb, "RGB").save(tmp_path / "red.png")
    (tmp_path / "colour.yaml").write_text("terrain: {heightmap: red.png}\n")
    code, _, err = run([a.replace("{tmp}", str(tmp_path)) for a in args], capsys)
    assert code == 2
    assert fragment in err
    assert err.startswith("relief: error: ") and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_failed_render_keeps_the_previous_output(tmp_path, capsys):
    out = tmp_path / "x.png"
    out.write_bytes(b"the previous frame")
    code, _, _ = run(["render", "--set", "terrain.octaves=99", "-o", str(out)], capsys)
    assert code == 2 and out.read_bytes() == b"the previous frame"


def test_help_for_every_command(capsys):
    for command in [[], *[[c] for c in COMMANDS]]:
        with pytest.raises(SystemExit) as info:
            main([*command, "--help"])
        assert info.value.code == 0
        out = capsys.readouterr().out
        assert "usage: relief" in out


def test_bad_option_is_status_2_from_argparse(capsys):
    with pytest.raises(SystemExit) as info:
        main(["render", "--bogus"])
    assert info.value.code == 2


def test_installed_entry_point_no_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", "render", "--set", "light.type=laser", "-o",
                           str(tmp_path / "x.png")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "light.type: expected one of directional, point, got 'laser'" in proc.stderr


def test_explore_without_a_display_says_so_instead_of_running_unseen():
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("SDL_VIDEODRIVER", "DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", "explore", "--set", "terrain.size=17"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == 2
    assert "relief: error: no display to open a window on" in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_compare_generators_table_and_grid(tmp_path, capsys):
    out = tmp_path / "grid.png"
    assert main(["compare-generators", "--set", "terrain.size=33", "-o", str(out)]) == 0
    text = capsys.readouterr().out
    for name in ("perlin fbm", "perlin ridged", "perlin billow", "perlin warped", "diamond-square", "hills (dome)"):
        assert name in text
    with Image.open(out) as im:
        assert im.size == (4 * 320, 2 * 240)


@pytest.mark.slow
def test_bench_erosion_json(capsys):
    assert main(["bench", "--erosion", "--frames", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["droplets"] == 10_000 and [m["size"] for m in report["maps"]] == [513, 1025, 2049]
    assert all(m["droplets_per_s"] > 0 for m in report["maps"])


def test_render_writes_the_format_its_extension_names(tmp_path, capsys):
    from PIL import Image

    for name, fmt in (("x.jpg", "JPEG"), ("x.webp", "WEBP"), ("x.tiff", "TIFF"), ("x.png", "PNG")):
        assert main(["render", "--set", "terrain.size=17", "--size", "32x24", "-o", str(tmp_path / name)]) == 0
        with Image.open(tmp_path / name) as image:
            assert image.format == fmt and image.size == (32, 24)
    capsys.readouterr()
    for name in ("x.txt", "noextension", "folder/"):
        assert main(["render", "-o", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "expected an image name ending in .png, .jpg" in err, err
        assert not (tmp_path / name).exists()


def test_a_misspelt_command_is_named_not_taken_as_a_source(capsys):
    for word, near in (("rendr", "render"), ("explor", "explore"), ("benhc", "bench")):
        assert main([word, "-o", "x.png"]) == 2
        err = capsys.readouterr().err
        assert err == f"relief: error: {word!r} is not a command; did you mean {near}? (see relief --help)\n"
    assert main(["alpne"]) == 2  # no command is near: the SOURCE error, as before
    assert "expected a preset .yaml" in capsys.readouterr().err


def test_a_closed_pipe_is_no_traceback():
    import subprocess
    import sys

    out = subprocess.run(f"{sys.executable} -m relief presets | head -1", shell=True, capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.startswith("alpine") and out.stdout.count("\n") == 1
    assert out.stderr == ""


@pytest.mark.slow
def test_bench_scale_and_flight(tmp_path, capsys):
    import json

    from relief.systems.lod.kernels import NODE, NODE_TRIANGLES

    assert main(["bench", "--scale", "--sizes", "65,129", "--frames", "2", "--size", "96x64", "--json", "--rounds", "2",
                 "--set", "render.shadow_map=128", "-o", str(tmp_path)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [r["size"] for r in report["sizes"]] == [65, 129] and report["sizes"][0]["vs_smallest"] == 1.0
    # two rounds: the ratio is the median of each round's, the frame the median of the rounds'
    big = report["sizes"][1]
    assert report["rounds"] == 2 and len(big["vs_smallest_rounds"]) == len(big["frame_ms_rounds"]) == 2
    assert big["vs_smallest"] == pytest.approx(sum(big["vs_smallest_rounds"]) / 2)
    assert big["vs_smallest_rounds"][0] == pytest.approx(big["frame_ms_rounds"][0] / report["sizes"][0]["frame_ms_rounds"][0])
    assert all(r["lod_nodes"] > 0 and r["peak_mb"] > 50 and r["frame_ms"] > 0 for r in report["sizes"])
    # the triangles drawn: every node in view (framed whole) with its grid and skirts where
    # levels meet, not the frame mesh's slots (which keep room for more)
    assert all(2 * NODE * NODE * r["lod_nodes"] <= r["triangles"] <= NODE_TRIANGLES * r["lod_nodes"]
               for r in report["sizes"])
    assert (tmp_path / "scale.png").stat().st_size > 1000
    assert main(["bench", "--flight", "--frames", "12", "--size", "96x64", "--json", "--set", "terrain.size=129",
                 "--set", "render.lod.max_error_px=1", "--set", "render.shadow_map=128"]) == 0
    flight = json.loads(capsys.readouterr().out)
    assert flight["frames"] == 12 and flight["frame_ms_max"] >= flight["frame_ms"] > 0 and flight["lod_nodes_median"] > 0


def test_bench_scale_refuses_bad_sizes(capsys):
    assert main(["bench", "--scale", "--rounds", "0"]) == 2
    assert "--rounds: expected at least 1, got 0" in capsys.readouterr().err
    assert main(["bench", "--scale", "--sizes", "8,abc"]) == 2
    assert "--sizes: expected map sizes from 17 to 16385" in capsys.readouterr().err


def test_bench_scale_refuses_a_missing_plot_folder_before_it_runs(tmp_path, capsys, monkeypatch):
    import relief.engine.commands.bench.scale as scale

    monkeypatch.setattr(scale, "scale_bench", lambda *a, **k: pytest.fail("ran the sizes first"))
    assert main(["bench", "--scale", "--sizes", "65", "-o", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert "nowhere: no such folder" in err and "Traceback" not in err


def test_a_first_launch_says_it_compiles(monkeypatch, capsys, tmp_path):
    from relief.engine.app import warmup

    monkeypatch.setattr(warmup, "cache_warm", lambda: False)
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: False)
    assert main(["render", "--set", "terrain.size=17", "--size", "16x12", "-o", str(tmp_path / "a.png")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("relief: compiling the renderer (the first launch only: about 13-20 s")
    assert main(["heightmap", "--set", "terrain.size=17", "-o", str(tmp_path / "h.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # a small map's noise is numpy's: nothing compiles
    warped = ["--set", "terrain.size=17", "--set", "terrain.warp.strength=0.3"]
    assert main(["heightmap", *warped, "-o", str(tmp_path / "w.png")]) == 0
    assert "relief: compiling the terrain generator (" in capsys.readouterr().err
    assert main(["export", "--set", "terrain.size=17", "-o", str(tmp_path / "m.obj")]) == 0
    assert "relief: compiling the mesh builder (" in capsys.readouterr().err
    assert main(["export", "--set", "terrain.size=17", "-o", str(tmp_path / "e.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # a heightmap file: no mesh, nothing to compile
    monkeypatch.setattr(warmup, "cache_warm", lambda: True)
    assert main(["render", "--set", "terrain.size=17", "--size", "16x12", "-o", str(tmp_path / "b.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # a later launch says nothing


def test_a_first_use_of_the_level_of_detail_says_it_compiles(monkeypatch, capsys, tmp_path):
    from relief.engine.app import warmup
    from relief.systems.lod.kernels import select_kernel

    monkeypatch.setattr(warmup, "cache_warm", lambda: True)  # the renderer was compiled before
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: kernel is not select_kernel)
    small = ["--set", "terrain.size=65", "--size", "16x12"]
    assert main(["render", *small, "--set", "render.lod.max_error_px=1", "-o", str(tmp_path / "a.png")]) == 0
    assert capsys.readouterr().err.startswith("relief: compiling the level of detail (its first use only")
    assert main(["render", *small, "-o", str(tmp_path / "b.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # no level of detail: nothing to say


def test_a_first_use_of_the_shadow_map_says_it_compiles(monkeypatch, capsys, tmp_path):
    from relief.engine.app import warmup
    from relief.systems.shadow.kernels import shadow_raster_kernel

    monkeypatch.setattr(warmup, "cache_warm", lambda: True)  # the renderer was compiled before
    monkeypatch.setattr("relief.engine.jit.cache_is_warm", lambda kernel: kernel is not shadow_raster_kernel)
    small = ["--set", "terrain.size=17", "--size", "16x12"]
    assert main(["render", *small, "--set", "render.shadow_method=map", "-o", str(tmp_path / "a.png")]) == 0
    assert capsys.readouterr().err.startswith("relief: compiling the shadow map (its first use only: about 10-14 s")
    assert main(["render", *small, "-o", str(tmp_path / "b.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # heightfield shadows: nothing to say
    assert main(["render", *small, "--set", "render.shadow_method=map", "--set", "render.shadows=false",
                 "-o", str(tmp_path / "c.png")]) == 0
    assert "compiling" not in capsys.readouterr().err  # no shadows at all
    monkeypatch.setattr(warmup, "cache_warm", lambda: False)  # a first launch: the renderer's notice alone
    assert main(["render", *small, "--set", "render.shadow_method=map", "-o", str(tmp_path / "d.png")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("relief: compiling the renderer") and "shadow map" not in err


def test_the_bench_table_lines_up_whatever_the_system_names(capsys):
    assert main(["bench", "--set", "terrain.size=17", "--size", "32x24", "--frames", "2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines()
            if line.startswith("  ") and not line.startswith("  first frame")]
    assert len(rows) > 5 and any("light_controls" in line for line in rows)
    columns = {line.index(" ms") for line in rows}
    assert len(columns) == 1, rows  # every figure ends in the same column
