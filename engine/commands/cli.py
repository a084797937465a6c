"""The ``relief`` command line.

Errors a user can cause exit with status 2 and one message on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import difflib
import json
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path

from relief.engine.errors import ReliefError

COMMANDS = ("explore", "render", "demo", "heightmap", "export", "bench", "presets", "preset", "compare-generators",
            "world")

SOURCE_HELP = ("a preset .yaml, a heightmap (.png, .tif, .r16, .raw, .npy), a world .zarr, or the name of a "
               "built-in preset (see `relief presets`); default: the built-in default")


def _add_scene_options(p: argparse.ArgumentParser, size: bool = True) -> None:
    p.add_argument("source", nargs="?", metavar="SOURCE", help=SOURCE_HELP)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a preset key with a YAML value, e.g. --set terrain.seed=7 (repeatable)")
    if size:
        p.add_argument("--size", metavar="WxH", help="frame size in pixels, e.g. 1280x720")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="relief",
        description="Generate 3D terrain and explore it, drawn by Relief's own CPU renderer. "
                    "With no command, explores the built-in default preset in a window.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("explore", help="explore a scene in a window (H in the window lists the controls)",
                       description="Open a resizable window on the scene. Left-drag orbits the camera, right-drag "
                                   "pans, the wheel zooms, F flies, P opens the parameter panel, H lists every "
                                   "control; Esc or closing the window quits. A preset file is reloaded when it "
                                   "changes on disk.")
    _add_scene_options(p)
    p.add_argument("--frames", type=int, default=None, help=argparse.SUPPRESS)  # tests: stop after N frames

    p = sub.add_parser("render", help="render one frame to an image (PNG, JPEG, WebP, TIFF), headless",
                       description="Render one frame of the scene without a window and write it in the format "
                                   "the output's extension names: .png, .jpg/.jpeg, .webp, .tif/.tiff.")
    _add_scene_options(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT.png", help="the image to write (.png, .jpg, .webp, .tif)")

    p = sub.add_parser("demo", help="render a light-orbit animation to an MP4, WebM, GIF, APNG or a folder of PNGs",
                       description="Render the light circling the terrain (and the camera too, if the preset "
                                   "sets animation.camera_orbit), headless, on a simulated clock: the same "
                                   "preset gives the same frames. The output's name picks the format: "
                                   "OUT.mp4 (H.264) or OUT.webm (VP9) video, OUT.gif, OUT.png / OUT.apng "
                                   "(animated PNG), or a folder name for numbered PNGs.")
    _add_scene_options(p)
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="OUT.mp4, OUT.webm, OUT.gif, OUT.png, OUT.apng or a folder")
    p.add_argument("--frames", type=int, default=None,
                   help="frames to render (default: one full light orbit, light.orbit.period_s x fps)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of the animation (default 20)")

    for name, what in (("heightmap", "the scene's heightmap"), ("export", "the scene's heightmap or mesh")):
        kinds = ".png, .tif, .r16/.raw, .npy" + (", a mesh as .obj (with an .mtl) or .glb, or with --map a "
                                                 "splat or normal map" if name == "export" else "")
        p = sub.add_parser(name, help=f"write {what} ({kinds})",
                           description=f"Write {what} (generated or loaded) in the format the output's "
                                       f"extension names: {kinds}. PNG and TIFF are 16-bit grayscale, "
                                       ".r16/.raw 16-bit little-endian samples without a header (as Unity and "
                                       "Unreal import them), .npy float32.")
        _add_scene_options(p, size=False)
        p.add_argument("-o", "--output", required=True, metavar="OUT", help="the file to write")
        p.add_argument("--bits", type=int, choices=(8, 16), default=16,
                       help="PNG only: 16 bits per sample (default, exact) or 8 (bands visibly)")
        p.add_argument("--flip-y", action="store_true",
                       help="reverse the rows (for engines that put heightmap row 0 at the bottom)")
        if name == "export":
            p.add_argument("--tile", type=int, metavar="N",
                           help="instead of one file: a grid of N x N heightmaps sharing their borders "
                                "(N = 2**k + 1, as Unity and Unreal tile terrain) into the folder OUT, named "
                                "tile_xX_yY.FORMAT")
            p.add_argument("--format", default="r16", choices=("r16", "raw", "png", "tif", "npy"),
                           help="with --tile: the tiles' format (default r16)")
            p.add_argument("--max-error", type=float, metavar="E",
                           help="with .glb or .obj: an adaptive mesh whose surface stands at most E world units "
                                "from the heightmap (coarse where the ground is flat), instead of the full grid")
            p.add_argument("--map", choices=("height", "splat", "normal"), default="height",
                           help="with a .png output: the heightmap (default), a material splat map "
                                "(RGBA, one channel per band, weights summing to 255) or a normal map")

    p = sub.add_parser("bench", help="time the systems of a scene, headless",
                       description="Render the scene headless --frames times (after one warm-up frame "
                                   "that includes JIT compilation or cache loading) and report median "
                                   "per-frame and per-system milliseconds.")
    _add_scene_options(p)
    p.add_argument("--frames", type=int, default=None,
                   help="frames to time (default 50; with --noise, maps per library, default 5)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    p.add_argument("--moving-light", action="store_true",
                   help="turn the light a little every frame, so the shadow pass runs every frame")
    p.add_argument("--experiment", metavar="DIR", nargs="?", const="experiment",
                   help="instead: the source document's experiment (frame time vs polygons, 3 projection sizes, "
                        "2 resolutions) into DIR (default ./experiment): JSON, and plots with matplotlib")
    p.add_argument("--erosion", action="store_true",
                   help="instead: time hydraulic erosion (--frames x 10 000 droplets) on 513², 1025² and 2049² maps")
    p.add_argument("--peer", choices=("gl",),
                   help="also render the scene with OpenGL on Mesa's llvmpipe (moderngl, headless EGL; "
                        "pip install -e '.[bench]') in the same process and print both median frame times "
                        "and their ratio")
    p.add_argument("--scale", action="store_true",
                   help="instead: frame time, triangles, LOD nodes and peak memory for generated maps of each --sizes "
                        "(default 257,1025,4097,8193), framed whole, with render.lod.max_error_px (default 1), each in "
                        "its own process; with -o DIR also a plot, DIR/scale.png")
    p.add_argument("--sizes", metavar="N,N,...", help="with --scale: the map sizes")
    p.add_argument("--rounds", type=int, default=1, metavar="N",
                   help="with --scale: run the sizes N times round robin and report medians (and each round's ratio)")
    p.add_argument("--flight", action="store_true",
                   help="instead: a scripted flight low across the map, --frames steps (default 600): median and "
                        "worst frame")
    p.add_argument("--load", metavar="N", type=int,
                   help="instead: time the scene with N busy processes beside it (and without), frames alternating "
                        "the default thread count and one thread, and print their ratio")
    p.add_argument("--seams", metavar="TILES", nargs="?", type=int, const=4,
                   help="instead: build an eroded world of TILESxTILES tiles (default 4) of --tile-size and erode the "
                        "same world in one piece; print their differences in the tiles' overlap bands and inside "
                        "them (with -o DIR also DIR/seams.png)")
    p.add_argument("--world", action="store_true",
                   help="instead: time world builds of --sizes tiles a side (default 4,8,16) of --tile-size on "
                        "1 process x 1 thread, 2 processes x 1 thread and 1 process x 2 threads: tiles per second")
    p.add_argument("--tile-size", type=int, default=513, metavar="N", help="with --seams or --world: samples a tile side")
    p.add_argument("-o", "--output", metavar="DIR", help="with --scale, --seams or --world: the folder for the plot")
    p.add_argument("--noise", metavar="N", nargs="?", type=int, const=4096,
                   help="instead: time an N x N (16 to 8192, default 4096) 6-octave fBm map against pyfastnoisesimd "
                        "(see the README to install it), --frames runs each, and print the ratio")

    p = sub.add_parser("compare-generators", help="time and render every heightmap generator and mode",
                       description="Generate the scene's terrain with every generator and fractal mode at the "
                                   "same size and seed; print each one's generation time (median of 5 runs, JIT "
                                   "excluded) and, with -o, write a grid of labelled thumbnails.")
    _add_scene_options(p, size=False)
    p.add_argument("-o", "--output", metavar="GRID.png", help="the grid image to write")

    sub.add_parser("presets", help="list the built-in presets",
                   description="List the built-in presets with their descriptions.")

    p = sub.add_parser("world", help="build a tiled world on dask into a zarr store, or describe one",
                       description="Worlds bigger than one map: `relief world build SOURCE -o WORLD.zarr --tiles 4x4 "
                                   "--tile-size 513` generates (and erodes) the preset's terrain in tiles on dask "
                                   "(this machine's cores, or a cluster with --scheduler) into a zarr store; "
                                   "`relief world info WORLD.zarr` describes one. Every command opens a WORLD.zarr "
                                   "as a SOURCE.")
    world = p.add_subparsers(dest="world_command", metavar="ACTION", required=True)
    w = world.add_parser("build", help="generate a world in tiles into WORLD.zarr",
                         description="Generate the preset's terrain at the world's size, tile by tile, as dask "
                                     "tasks: tiles share their border samples (4x4 tiles of 513 make a 2049x2049 "
                                     "world). Without erosion the world equals `relief heightmap` of the preset at "
                                     "that size; with erosion, each tile erodes with a halo and neighbours blend "
                                     "across it. The world keeps the preset's proportions (its height grows with "
                                     "its side) and erosion.droplets its density per sample.")
    _add_scene_options(w, size=False)
    w.add_argument("-o", "--output", required=True, metavar="WORLD.zarr", help="the store to write")
    w.add_argument("--tiles", required=True, metavar="COLSxROWS", help="tiles across and down, e.g. 8x8")
    w.add_argument("--tile-size", required=True, type=int, metavar="N",
                   help="samples on a tile's side, 2**k + 1 (513, 1025, 2049, ...)")
    w.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running dask scheduler, e.g. tcp://10.0.0.5:8786 (default: worker processes on this "
                        "machine); its workers need Relief installed and the store's folder at the same path")
    w.add_argument("--workers", type=int, metavar="N", help="without --scheduler: worker processes (default: one per core)")
    w.add_argument("--resume", action="store_true",
                   help="finish an interrupted build of the same settings, skipping the tiles already written")
    w = world.add_parser("info", help="describe a world: size, tiles, levels, how it was built, how far",
                         description="Describe WORLD.zarr: its size, tiling, mip levels, generator and erosion, "
                                     "and how many tiles its build has written.")
    w.add_argument("store", metavar="WORLD.zarr")

    p = sub.add_parser("preset", help="show a preset with every default filled in",
                       description="Print the effective preset of SOURCE (defaults filled in, --set applied) "
                                   "as YAML that loads back to the same scene.")
    p.add_argument("action", choices=("show",), help="show: print the effective preset")
    _add_scene_options(p, size=False)
    return parser


def _loaded_note(preset: dict) -> str:
    """A YAML comment for a preset whose terrain is loaded from a file: the generator's keys are
    in it (they apply again if terrain.heightmap is set to null) but draw nothing now."""
    from relief.engine.heightmaps import heightmap_size

    path = preset["terrain"]["heightmap"]
    if path is None:
        return ""
    try:
        w, h = heightmap_size(path)
        size = f" ({w}x{h} samples)"
    except ReliefError:
        size = ""
    from relief.engine.preset import portable_path

    return (f"# The terrain is loaded from {portable_path(path)}{size}: terrain.size, terrain.generator and its noise\n"
            "# keys (grid, octaves, fractal, warp, ...) are not used while terrain.heightmap is set.\n")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in COMMANDS and not argv[0].startswith("-")):
        if argv and (near := _misspelt_command(argv[0])):
            print(f"relief: error: {argv[0]!r} is not a command; did you mean {near}? (see relief --help)", file=sys.stderr)
            return 2
        argv.insert(0, "explore")  # `relief` and `relief SOURCE` explore
    args = build_parser().parse_args(argv)
    try:
        return _run(args)
    except ReliefError as exc:
        print(f"relief: error: {exc}", file=sys.stderr)
        # A damaged world store fails inside zarr's event loop, whose other reads are then left
        # pending: at exit asyncio would log each of them under the one line above.
        logging.getLogger("asyncio").disabled = True
        return 2
    except KeyboardInterrupt:
        print("relief: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (`relief presets | head -1`): not an error of ours. Point stdout
        # at /dev/null so that the interpreter's final flush does not raise again.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


def _misspelt_command(word: str) -> str | None:
    """The command ``word`` is a slip of, unless it is something to explore (a file, a
    built-in preset, a name with a preset or heightmap extension)."""

    from relief.engine.heightmaps import is_heightmap
    from relief.engine.sources import builtin_presets

    path = Path(word)
    if path.exists() or word in builtin_presets() or is_heightmap(path) or path.suffix.lower() in (".yaml", ".yml"):
        return None
    near = difflib.get_close_matches(word, COMMANDS, n=1, cutoff=0.6)
    return near[0] if near else None


def _scene(args: argparse.Namespace):
    from relief.engine.sources import parse_size, resolve

    size = parse_size(args.size) if getattr(args, "size", None) else None
    return resolve(args.source, args.overrides, size)


# What a first launch (numba's disk cache empty) takes on the project's two-core machines.
COLD_RENDER_S = "13-20 s"
COLD_GENERATION_S = "5-10 s"
COLD_LOD_S = "5-15 s"  # measured 15 s from an empty cache with the machine five times slow
# topdown-300 rendered after the default scene had filled the cache: 10.6 s on a quiet host (7.6-7.9 s
# before the batched setups of the shadow pass, whose kernels compile 3 s longer)
COLD_SHADOW_MAP_S = "10-14 s"


def _generation_kernel(args: argparse.Namespace):
    """The kernel generating the scene's heightmap (None: a heightmap file, or numpy's noise)."""
    from relief.systems.generation import generator_kernel

    terrain = _scene(args)["terrain"]
    if terrain["heightmap"] is not None:
        return None
    return generator_kernel(terrain["generator"], terrain["size"], float(terrain["warp"]["strength"]))


def _say_if_compiling(args: argparse.Namespace) -> None:
    """On a first launch, say at once (on stderr) that the kernels compile and for how long,
    rather than stay silent until the first frame."""
    from relief.engine.jit import cache_is_warm

    command = args.command
    if command in ("heightmap", "export"):
        from relief.engine.commands.export import MESH_SUFFIXES
        from relief.systems.generation.mesh import _positions_normals_kernel

        parts = [("the terrain generator", _generation_kernel(args))]
        if command == "export" and (Path(args.output).suffix.lower() in MESH_SUFFIXES or args.map != "height"):
            parts.append(("the mesh builder", _positions_normals_kernel))  # a heightmap file needs no mesh
        names = [name for name, k in parts if k is not None and cache_is_warm(k) is False]
        cold, what, seconds = bool(names), " and ".join(names), COLD_GENERATION_S
        them = "them" if len(names) > 1 else "it"
    else:
        from relief.engine.app import warmup

        cold, what, seconds, them = warmup.cache_warm() is False, "the renderer", COLD_RENDER_S, "it"
    if cold:
        print(f"relief: compiling {what} (the first launch only: about {seconds}; later launches load {them} "
              "from the cache)", file=sys.stderr, flush=True)


def _say_if_compiling_lod(args: argparse.Namespace) -> None:
    """The level of detail's kernels compile on its first use, which may come long after the
    renderer's (a first big map): say so then too."""
    from relief.engine.jit import cache_is_warm
    from relief.systems.lod.kernels import select_kernel

    if cache_is_warm(select_kernel) is not False or not getattr(args, "source", None) and not args.overrides:
        return
    if _scene(args)["render"]["lod"]["max_error_px"] > 0:
        print(f"relief: compiling the level of detail (its first use only: about {COLD_LOD_S}; later launches "
              "load it from the cache)", file=sys.stderr, flush=True)


def _say_if_compiling_shadow_map(args: argparse.Namespace) -> None:
    """A scene with ``render.shadow_method: map`` compiles the shadow pass's kernels on its
    first use, which may come after the renderer's (the default scene's shadows are a
    heightfield's): say so then too. (A first launch's notice covers them.)"""
    from relief.engine.app import warmup
    from relief.engine.jit import cache_is_warm
    from relief.systems.shadow.kernels import shadow_raster_kernel

    if cache_is_warm(shadow_raster_kernel) is not False or warmup.cache_warm() is False \
            or not getattr(args, "source", None) and not args.overrides:
        return
    render = _scene(args)["render"]
    if render["shadows"] and render["shadow_method"] == "map":
        print(f"relief: compiling the shadow map (its first use only: about {COLD_SHADOW_MAP_S}; later launches "
              "load it from the cache)", file=sys.stderr, flush=True)


def _run(args: argparse.Namespace) -> int:
    if args.command in ("explore", "render", "demo", "heightmap", "export", "bench", "compare-generators"):
        _say_if_compiling(args)
    if args.command in ("explore", "render", "demo", "bench"):
        _say_if_compiling_lod(args)
        _say_if_compiling_shadow_map(args)
    if args.command == "presets":
        from relief.engine.sources import builtin_presets, describe

        presets = builtin_presets()
        width = max(len(n) for n in presets)
        for name, path in presets.items():
            print(f"{name:<{width}}  {describe(path)}")
        return 0
    if args.command == "compare-generators":
        from relief.engine.commands.compare import compare
        from relief.engine.files import check_writable

        if args.output:
            check_writable(args.output)
        preset = _scene(args)
        size = preset["terrain"]["size"]
        print(f"{'generator':<16} {'ms':>8}   ({size}x{size}, seed {preset['terrain']['seed']})")
        for name, ms in compare(preset, args.output):
            print(f"{name:<16} {ms:8.2f}")
        if args.output:
            print(f"wrote {args.output}")
        return 0
    if args.command == "world":
        from relief.engine.commands import world

        if args.world_command == "info":
            print("\n".join(world.info(args.store)))
            return 0
        from relief.engine.worldstore import is_world

        if not is_world(args.output):
            raise ReliefError(f"{args.output}: expected a world store name ending in .zarr")
        return world.main_build(args, _scene(args))
    if args.command == "preset":
        from relief.engine.preset import dump_preset

        preset = _scene(args)
        print(_loaded_note(preset) + dump_preset(preset), end="")
        return 0
    if args.command == "explore":
        from relief.engine.app import run_window

        if args.frames is not None and args.frames < 1:
            raise ReliefError(f"--frames: expected a positive integer, got {args.frames}")
        from relief.engine.sources import watched_file

        preset = _scene(args)
        path = watched_file(args.source)
        watch = None
        if path is not None:
            from relief.systems.window.reload import PresetWatch

            watch = PresetWatch(path, list(args.overrides))
        run_window(preset, max_frames=args.frames, watch=watch)
        return 0
    if args.command == "render":
        from relief.engine.app import render_frame
        from relief.engine.files import check_frame_output, save_rgb_image

        check_frame_output(args.output)
        out = save_rgb_image(args.output, render_frame(_scene(args)))
        print(f"wrote {out}")
        return 0
    if args.command == "demo":
        from relief.engine.commands.demo import default_frames, write_demo

        preset = _scene(args)
        frames = args.frames if args.frames is not None else default_frames(preset, args.fps)
        out = write_demo(preset, args.output, frames, args.fps)
        print(f"wrote {out} ({frames} frames at {args.fps:g} fps)")
        return 0
    if args.command in ("heightmap", "export"):
        from relief.engine.commands.export import export
        from relief.engine.heightmaps import is_heightmap

        if args.command == "heightmap" and not is_heightmap(args.output):
            raise ReliefError(f"{args.output}: expected a heightmap output (.png, .tif, .r16, .raw, .npy); "
                              "meshes are written by `relief export`")
        if getattr(args, "tile", None) is not None:
            from relief.engine.commands.export import export_tiles

            if args.map != "height" or args.bits != 16:
                raise ReliefError("--tile writes heightmap tiles (16-bit or float); --map and --bits do not apply")
            written = export_tiles(_scene(args), args.output, args.tile, args.format, flip_y=args.flip_y)
            print(f"wrote {len(written)} tiles of {args.tile} into {args.output} ({written[0].name} ... "
                  f"{written[-1].name})")
            return 0
        written = export(_scene(args), args.output, bits=args.bits, flip_y=args.flip_y,
                         kind=getattr(args, "map", "height"), max_error=getattr(args, "max_error", None), say=print)
        if args.bits == 8:
            print("relief: warning: 8-bit heightmaps have 256 levels and show terraces; use --bits 16",
                  file=sys.stderr)
        for out in written:
            print(f"wrote {out}")
        return 0
    if args.command == "bench":
        if args.frames is not None and args.frames < 1:
            raise ReliefError(f"--frames: expected a positive integer, got {args.frames}")
        if args.noise is not None:
            from relief.engine.commands.bench.peers import noise_bench, print_noise

            if not 16 <= args.noise <= 8192:
                raise ReliefError(f"--noise: expected a map size from 16 to 8192, got {args.noise}")
            _report(noise_bench(args.noise, repeats=args.frames or 5), args.json, print_noise)
            return 0
        if args.scale:
            from relief.engine.commands.bench.scale import DEFAULT_SIZES, plot_scale, print_scale, scale_bench

            sizes = _sizes(args.sizes) if args.sizes else list(DEFAULT_SIZES)
            max_error = _scene(args)["render"]["lod"]["max_error_px"] or 1.0
            if args.output and not Path(args.output).is_dir():  # before minutes of runs, not after
                raise ReliefError(f"{args.output}: no such folder (bench --scale -o takes a folder for scale.png)")
            if args.rounds < 1:
                raise ReliefError(f"--rounds: expected at least 1, got {args.rounds}")
            report = scale_bench(args.source, args.overrides, sizes, args.frames or 20, args.size or "1280x720", max_error,
                                 args.rounds)
            _report(report, args.json, print_scale)
            if args.output:
                print(f"wrote {plot_scale(report, args.output)}", file=sys.stderr if args.json else sys.stdout)
            return 0
        if args.load is not None:
            from relief.engine.commands.bench.load import load_bench, print_load

            if not 0 <= args.load <= 64:
                raise ReliefError(f"--load: expected a number of busy processes from 0 to 64, got {args.load}")
            report = load_bench(_scene(args), args.frames or 40, args.load, args.moving_light)
            report["source"] = args.source or "default"
            _report(report, args.json, print_load)
            return 0
        if args.seams is not None:
            from relief.engine.commands.bench.world import print_seams, seams_bench

            _report(seams_bench(_scene(args), args.seams, args.tile_size, None, args.output), args.json, print_seams)
            return 0
        if args.world:
            from relief.engine.commands.bench.world import print_world, world_bench

            sides = _sizes(args.sizes, 1, 32, "tiles a side") if args.sizes else [4, 8, 16]
            report = world_bench(_scene(args), sides, args.tile_size, runs=args.frames or 1)
            _report(report, args.json, print_world)
            if args.output:
                from relief.engine.commands.bench.world import plot_world

                print(f"wrote {plot_world(report, args.output)}", file=sys.stderr if args.json else sys.stdout)
            return 0
        if args.flight:
            from relief.engine.commands.bench.scale import flight_bench, print_flight

            report = flight_bench(_scene(args), args.frames or 600)
            report["source"] = args.source or "default"
            _report(report, args.json, print_flight)
            return 0
        if args.output:
            raise ReliefError("-o: only bench --scale, --seams and --world write files (their plots)")
        args.frames = args.frames or 50
        if args.experiment:
            from relief.engine.commands.bench.experiment import experiment

            for path in experiment(_scene(args), args.experiment, frames=min(args.frames, 10)):
                print(f"wrote {path}")
            return 0
        if args.erosion:
            from relief.engine.jit import num_threads
            from relief.systems.generation.erosion import speed

            droplets = args.frames * 10_000
            parts = _scene(args)["erosion"]["parts"]
            rows = [{"size": size, "seconds": t, "droplets_per_s": droplets / t} for size, t in speed(droplets, parts=parts)]
            if args.json:
                print(json.dumps({"droplets": droplets, "parts": parts, "threads": num_threads(), "maps": rows}, indent=2))
            else:
                for r in rows:
                    print(f"{r['size']}²: {droplets:,} droplets in {r['seconds']:.2f} s = {r['droplets_per_s']:,.0f} droplets/s")
            return 0
        if args.peer:
            from relief.engine.commands.bench.peers import peer_bench, print_peer

            report = peer_bench(_scene(args), args.frames, moving_light=args.moving_light)
            report["source"] = args.source or "default"
            _report(report, args.json, print_peer)
            return 0
        from relief.engine.commands.bench import bench, print_bench

        report = bench(_scene(args), args.frames, moving_light=args.moving_light)
        report["source"] = args.source or "default"
        _report(report, args.json, print_bench)
        return 0
    raise AssertionError(args.command)


def _sizes(text: str, lo: int = 17, hi: int = 16385, what: str = "map sizes") -> list[int]:
    try:
        sizes = [int(x) for x in text.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(not lo <= n <= hi for n in sizes):
        raise ReliefError(f"--sizes: expected {what} from {lo} to {hi} separated by commas, got {text!r}")
    return sizes


def _report(report: dict, as_json: bool, printer) -> None:
    if as_json:
        print(json.dumps(report, indent=2))
    else:
        printer(report)


if __name__ == "__main__":
    sys.exit(main())
