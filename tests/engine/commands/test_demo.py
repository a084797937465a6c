"""relief demo: formats by name, deterministic frames, clear errors."""

import numpy as np
import pytest
from PIL import Image, ImageSequence

from relief.engine.commands.cli import main
from relief.engine.commands.demo import output_kind

SMALL = ["--set", "terrain.size=33", "--set", "render.shadow_map=128", "--size", "48x36",
         "--set", "render.sky=false", "--set", "render.fog=0"]  # terrain told from the flat background


def test_gif_has_the_frames_and_is_deterministic(tmp_path, capsys):
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    for out in (a, b):
        assert main(["demo", *SMALL, "-o", str(out), "--frames", "6", "--fps", "10"]) == 0
    assert a.read_bytes() == b.read_bytes()
    with Image.open(a) as im:
        assert im.n_frames == 6 and im.size == (48, 36)
        assert im.info["duration"] == 100 and im.info["loop"] == 0
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    assert not np.array_equal(frames[0], frames[3])  # the light moved
    assert "wrote" in capsys.readouterr().out


def test_apng_and_folder(tmp_path, capsys):
    assert main(["demo", *SMALL, "-o", str(tmp_path / "orbit.png"), "--frames", "3"]) == 0
    with Image.open(tmp_path / "orbit.png") as im:
        assert getattr(im, "is_animated", False) and im.n_frames == 3
    folder = tmp_path / "frames"
    assert main(["demo", *SMALL, "-o", str(folder), "--frames", "4"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == [f"frame_{k:04d}.png" for k in range(4)]


def test_default_frame_count_is_one_orbit(tmp_path, capsys):
    out = tmp_path / "loop.gif"
    assert main(["demo", *SMALL, "--set", "light.orbit.period_s=0.5", "--fps", "8", "-o", str(out)]) == 0
    with Image.open(out) as im:
        assert im.n_frames == 4


def test_camera_orbit_moves_the_view(tmp_path, capsys):
    out = tmp_path / "cam.gif"
    assert main(["demo", *SMALL, "--set", "animation.camera_orbit.enabled=true", "--set",
                 "animation.camera_orbit.period_s=1", "--set", "light.orbit.period_s=1000",
                 "--frames", "3", "--fps", "4", "-o", str(out)]) == 0
    with Image.open(out) as im:
        frames = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
    sky = np.array([135, 180, 225])
    masks = [np.all(f == sky, axis=-1) for f in frames]
    assert not np.array_equal(masks[0], masks[1])  # the silhouette changed: the camera moved


@pytest.mark.parametrize(("args", "fragment"), [
    (["-o", "{tmp}/x.avi"], "expected an output ending in .gif, .png, .apng, .mp4 or .webm"),
    (["-o", "{tmp}/x.gif", "--frames", "0"], "--frames: expected a positive integer"),
    (["-o", "{tmp}/x.gif", "--fps", "0"], "--fps: expected a number in (0, 100]"),
    (["-o", "{tmp}/missing/x.gif"], "does not exist"),
    (["-o", "{tmp}/missing/deeper/"], "does not exist"),
])
def test_demo_errors(tmp_path, capsys, args, fragment):
    code = main(["demo", *SMALL, *[a.replace("{tmp}", str(tmp_path)) for a in args]])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1


def test_output_kind_by_name(tmp_path):
    assert output_kind(tmp_path / "a.GIF") == "GIF"
    assert output_kind(tmp_path / "a.apng") == "PNG"
    assert output_kind(tmp_path / "frames") == "folder"
    assert output_kind(str(tmp_path) + "/") == "folder"


@pytest.mark.parametrize("suffix, codec", [(".mp4", "h264"), (".webm", "vp9")])
def test_video_demos_play_with_every_frame(tmp_path, capsys, suffix, codec):
    """An odd frame size is padded to an even one; ffmpeg reads back the codec, size and frames."""
    import subprocess

    import imageio_ffmpeg

    out = tmp_path / f"orbit{suffix}"
    assert main(["demo", "--set", "terrain.size=33", "--size", "65x49", "--frames", "12", "--fps", "12",
                 "-o", str(out)]) == 0
    assert out.stat().st_size > 1000 and not list(tmp_path.glob(".orbit*"))  # no temporary left
    probe = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(out), "-map", "0:v",
                            "-f", "null", "-"], capture_output=True, text=True).stderr
    assert codec in probe and "66x50" in probe
    assert "frame=   12" in probe or "frame=12" in probe.replace(" ", "")

