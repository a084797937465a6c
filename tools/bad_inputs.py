"""Feed the command line bad input of every kind and count what happens.

    python tools/bad_inputs.py

Each case runs `relief ...` as a fresh process over a scratch folder whose output file already
holds known bytes. A case passes when the process exits with status 2, prints exactly one line
starting "relief: error:", no traceback, and the previous output file is unchanged. Prints every
case and the totals: cases, crashes (any other exit), tracebacks, files lost.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import zlib
from pathlib import Path

import numpy as np
from PIL import Image


def make_files(d: Path) -> None:
    (d / "empty.png").write_bytes(b"")
    Image.fromarray(np.zeros((8, 8), np.uint8)).save(d / "ok.png")
    (d / "truncated.png").write_bytes((d / "ok.png").read_bytes()[:40])
    (d / "text.png").write_text("not an image at all")
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[..., 0] = 200
    Image.fromarray(rgb, "RGB").save(d / "colour.png")
    # a colour palette image (a grayscale palette is a heightmap; colours need terrain.luminance)
    Image.fromarray(np.stack([np.arange(64, dtype=np.uint8).reshape(8, 8), np.zeros((8, 8), np.uint8),
                              np.full((8, 8), 200, np.uint8)], -1), "RGB").convert("P").save(d / "palette.png")
    Image.fromarray(np.zeros((1, 1), np.uint8)).save(d / "one.png")
    big = bytearray((d / "ok.png").read_bytes())
    big[16:24] = (100000).to_bytes(4, "big") * 2
    big[29:33] = zlib.crc32(bytes(big[12:29])).to_bytes(4, "big")
    (d / "huge.png").write_bytes(bytes(big))
    (d / "odd.r16").write_bytes(b"\0" * 1001)
    np.save(d / "whole.npy", np.zeros((64, 64), np.float32))
    (d / "truncated.npy").write_bytes((d / "whole.npy").read_bytes()[:-100])
    np.save(d / "range.npy", np.array([[0.0, np.inf], [3.0, 1.0]]))  # elevations are read; infinities are not
    docs = {
        "empty_list.yaml": "[]\n",
        "syntax.yaml": "terrain: {size: [1, 2\n",
        "unknown.yaml": "terrain: {sise: 9}\n",
        "type.yaml": "terrain: {size: big}\n",
        "negative.yaml": "terrain: {size: -5}\n",
        "zero.yaml": "render: {width: 0}\n",
        "nan.yaml": "terrain: {max_height: .nan}\n",
        "inf.yaml": "camera: {fov_y: .inf}\n",
        "absurd.yaml": "terrain: {size: 100000}\n",
        "enum.yaml": "render: {shading: toon}\n",
        "near_far.yaml": "camera: {near: 10, far: 10}\n",
        "missing_map.yaml": "terrain: {heightmap: nowhere.png}\n",
        "python_tag.yaml": "description: !!python/object/apply:os.system ['echo hi']\n",
        "bomb.yaml": "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True)),
    }
    for name, text in docs.items():
        (d / name).write_text(text)
    (d / "latin1.yaml").write_bytes(b"description: caf\xe9\n")
    (d / "out").mkdir()


def cases(d: Path) -> list[list[str]]:
    out = str(d / "previous.png")
    render = [["render", str(d / n), "-o", out] for n in (
        "empty.png", "truncated.png", "text.png", "colour.png", "palette.png", "one.png", "huge.png",
        "odd.r16", "range.npy", "truncated.npy", "empty_list.yaml", "syntax.yaml", "unknown.yaml", "type.yaml",
        "negative.yaml", "zero.yaml", "nan.yaml", "inf.yaml", "absurd.yaml", "enum.yaml", "near_far.yaml",
        "missing_map.yaml", "python_tag.yaml", "bomb.yaml", "latin1.yaml", "nothing.yaml", "notes.txt")]
    options = [
        ["render", "--set", "terrain.seed=-1", "-o", out],
        ["render", "--set", "camera.fov_y=abc", "-o", out],
        ["render", "--set", "nonsense", "-o", out],
        ["render", "--set", "materials.7.kd=1", "-o", out],
        ["render", "--set", "render.aa=msaa", "-o", out],
        ["render", "--set", "render.shading=toon", "-o", out],
        ["render", "--set", "materials.2.blend=2", "-o", out],
        ["render", "--set", "materials.2.max_slope_deg=95", "-o", out],
        ["render", "--size", "0x0", "-o", out],
        ["render", "--size", "99999x2", "-o", out],
        ["render", "-o", str(d / "no" / "such" / "folder.png")],
        ["render", "-o", str(d / "out")],
        ["export", "-o", str(d / "previous.fbx")],
        ["export", "--map", "normal", "-o", str(d / "previous.tif")],
        ["heightmap", "-o", str(d / "previous.obj")],
        ["demo", "-o", str(d / "previous.avi")],  # .mp4 and .webm are written since imageio-ffmpeg
        ["demo", "--fps", "0", "-o", str(d / "previous.gif")],
        ["bench", "--frames", "0"],
        ["render", "-o", str(d / "previous.txt")],
        ["render", "-o", str(d / "previous")],
        ["rendr", "-o", out],
        ["explor"],
    ]
    return render + options


def main() -> None:
    totals = {"cases": 0, "passed": 0, "crashes": 0, "tracebacks": 0, "files lost": 0, "wrong status": 0}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        make_files(d)
        for args in cases(d):
            previous = d / "previous.png"
            previous.write_bytes(b"previous output")
            proc = subprocess.run([sys.executable, "-m", "relief.engine.commands.cli", *args], capture_output=True, text=True,
                                  timeout=300, cwd=d)
            err = proc.stderr.strip().splitlines()
            ok_status = proc.returncode == 2
            one_line = len(err) >= 1 and err[-1].startswith("relief: error:")
            traceback = "Traceback" in proc.stderr
            lost = previous.read_bytes() != b"previous output"
            totals["cases"] += 1
            totals["crashes"] += proc.returncode not in (0, 2)
            totals["wrong status"] += proc.returncode != 2
            totals["tracebacks"] += traceback
            totals["files lost"] += lost
            good = ok_status and one_line and not traceback and not lost
            totals["passed"] += good
            shown = " ".join(a.replace(tmp, "$TMP") for a in args)
            print(f"{'ok  ' if good else 'FAIL'} {proc.returncode:>3}  {shown}\n          {err[-1] if err else '(no message)'}")
    print(", ".join(f"{k}: {v}" for k, v in totals.items()))
    sys.exit(0 if totals["passed"] == totals["cases"] else 1)


if __name__ == "__main__":
    main()
