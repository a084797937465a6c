"""Scripted demos: a light-orbit animation (and a camera orbit, if the preset asks), headless,
written as MP4 or WebM video, an animated GIF, an APNG, or a folder of numbered PNGs.

Frames are rendered on a simulated clock (frame k at k / fps seconds), so the same preset gives
the same frames, byte for byte.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from relief.engine.app import build_world, core_schedule
from relief.engine.errors import ReliefError
from relief.engine.files import atomic_write, check_writable, file_mode, save_rgb_png
from relief.engine.progress import Progress
from relief.engine.threads import placement

FORMATS = {".gif": "GIF", ".png": "PNG", ".apng": "PNG", ".mp4": "MP4", ".webm": "WEBM"}
# Video through imageio-ffmpeg, whose wheel ships an ffmpeg: H.264 in MP4 (plays everywhere) and
# VP9 in WebM (browsers), both yuv420p; a fraction of a GIF's size.
VIDEO_CODECS = {"MP4": "libx264", "WEBM": "libvpx-vp9"}


def output_kind(path: str | Path) -> str:
    """``GIF``, ``PNG`` (animated) or ``folder``, from the output's name."""
    path = Path(path)
    if str(path).endswith(("/", "\\")) or path.is_dir() or path.suffix == "":
        return "folder"
    if path.suffix.lower() in FORMATS:
        return FORMATS[path.suffix.lower()]
    raise ReliefError(f"{path}: expected an output ending in .gif, .png, .apng, .mp4 or .webm, or a folder name")


def default_frames(preset: dict[str, Any], fps: float) -> int:
    """One full revolution of the light: a seamless loop."""
    return max(1, round(preset["light"]["orbit"]["period_s"] * fps))


def demo_frames(preset: dict[str, Any], frames: int, fps: float) -> Iterator[np.ndarray]:
    """Yield ``frames`` frames (views of one buffer: copy what you keep) with the light orbit
    switched on."""
    preset = copy.deepcopy(preset)
    preset["light"]["orbit"]["enabled"] = True
    world = build_world(preset)
    schedule = core_schedule()
    clock = world.resource("clock")
    schedule.run(world)  # builds the terrain and places automatic cameras and lights at t = 0
    try:
        for k in range(frames):
            clock.time_s = k / fps
            schedule.run(world)
            yield world.resource("framebuffer")
            if k == 0:  # a video's ffmpeg has started by now, with every CPU (relief.engine.threads)
                placement.spread()
    finally:
        placement.restore()


def write_demo(preset: dict[str, Any], output: str | Path, frames: int, fps: float, progress: bool = True) -> Path:
    """Render the demo and write it to ``output`` (format by name); every file is atomic."""
    if not (frames >= 1):
        raise ReliefError(f"--frames: expected a positive integer, got {frames}")
    if not (0 < fps <= 100):
        raise ReliefError(f"--fps: expected a number in (0, 100], got {fps}")
    kind = output_kind(output)
    output = Path(output)
    if kind == "folder":
        if not output.parent.is_dir():
            raise ReliefError(f"{output}: folder {output.parent} does not exist")
        output.mkdir(exist_ok=True)
    else:
        check_writable(output)
    if kind in VIDEO_CODECS:
        return _write_video(preset, output, frames, fps, kind, progress)
    bar = Progress(frames, "rendering") if progress else None
    kept: list[Image.Image] = []
    for k, frame in enumerate(demo_frames(preset, frames, fps)):
        if kind == "folder":
            save_rgb_png(output / f"frame_{k:04d}.png", frame)
        elif kind == "GIF":
            # One palette per frame, no dithering: deterministic and free of crawling noise.
            kept.append(Image.fromarray(frame, "RGB").quantize(256, method=Image.Quantize.MEDIANCUT,
                                                                   dither=Image.Dither.NONE))
        else:
            kept.append(Image.fromarray(frame.copy(), "RGB"))
        if bar is not None:
            bar.update(k + 1)
    if bar is not None:
        bar.close()
    if kind != "folder":
        duration = round(1000.0 / fps)
        first, rest = kept[0], kept[1:]
        atomic_write(output, lambda f: first.save(f, format=kind, save_all=True, append_images=rest,
                                                  duration=duration, loop=0))
    return output


def _write_video(preset: dict[str, Any], output: Path, frames: int, fps: float, kind: str, progress: bool) -> Path:
    """Encode the frames with ffmpeg into a temporary file beside ``output``, then rename it
    into place (an interrupted encode leaves the previous file). Odd frame sizes are padded to
    even ones (yuv420p halves the colour resolution), repeating the last row or column."""
    import os
    import tempfile

    import imageio_ffmpeg

    fd, tmp_name = tempfile.mkstemp(prefix=f".{output.stem}.", suffix=output.suffix, dir=output.parent)
    os.close(fd)
    tmp = Path(tmp_name)
    bar = Progress(frames, "encoding") if progress else None
    writer = None
    try:
        for k, frame in enumerate(demo_frames(preset, frames, fps)):
            h, w = frame.shape[:2]
            if h % 2 or w % 2:
                frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            if writer is None:
                writer = imageio_ffmpeg.write_frames(str(tmp), (frame.shape[1], frame.shape[0]), fps=fps,
                                                     codec=VIDEO_CODECS[kind], macro_block_size=1, quality=7,
                                                     output_params=["-y"])
                writer.send(None)  # start ffmpeg
            writer.send(np.ascontiguousarray(frame))
            if bar is not None:
                bar.update(k + 1)
        writer.close()
        writer = None
        os.chmod(tmp, file_mode(output))
        os.replace(tmp, output)
    except OSError as exc:
        raise ReliefError(f"{output}: cannot write the video: {exc.strerror or exc}") from None
    except RuntimeError as exc:  # ffmpeg's own failure, with its message
        raise ReliefError(f"{output}: ffmpeg could not encode the video: {exc}") from None
    finally:
        if writer is not None:
            writer.close()
        if bar is not None:
            bar.close()
        tmp.unlink(missing_ok=True)
    return output

