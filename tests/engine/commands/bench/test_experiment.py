"""relief bench --experiment on a tiny sweep: the JSON rows and both plots."""

import json

import pytest
from PIL import Image

from relief.engine.commands.bench.experiment import experiment, stage_shares
from relief.engine.sources import resolve

pytestmark = pytest.mark.slow  # end to end, seconds


def test_tiny_experiment_writes_json_and_plots(tmp_path, capsys):
    base = resolve("topdown-300", ["render.shadow_map=128"])
    written = experiment(base, tmp_path / "out", frames=2, maps=[(33, 2), (33, 1)], coverage=(0.5, 1.0),
                         resolutions=((64, 48),))
    names = sorted(p.name for p in written)
    assert names == ["experiment.json", "frame_vs_polygons.png", "stage_shares.png"]
    report = json.loads((tmp_path / "out" / "experiment.json").read_text())
    assert len(report["results"]) == 4
    tris = {(r["detail"], r["triangles"]) for r in report["results"]}
    assert tris == {(2, 2 * 16 * 16), (1, 2 * 32 * 32)}
    assert all(r["frame_ms"] > 0 and "raster" in r["systems_ms"] for r in report["results"])
    with Image.open(tmp_path / "out" / "frame_vs_polygons.png") as im:
        assert im.size[0] > 300
    said = capsys.readouterr().err.splitlines()  # a line per point as it is measured, not silence
    assert len(said) == 4 and said[0].startswith("experiment 1/4: 64x48, 50% of the frame, 33² detail 2")
    for share in zip(*stage_shares(report["results"]).values(), strict=True):  # every bar is the whole frame
        assert sum(share) == pytest.approx(100.0) and min(share) >= 0.0
