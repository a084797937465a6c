"""bench --seams and --world: they measure (figures that can be checked against each other) and
write their plots."""

import json

import pytest

from relief.engine.commands.cli import main

SMALL_EROSION = ["--set", "erosion.droplets=3000", "--set", "erosion.lifetime=12", "--set", "erosion.radius=2"]


@pytest.mark.slow
def test_seams_bench_compares_bands_with_interiors(tmp_path, capsys):
    assert main(["bench", "--seams", "2", "--tile-size", "65", *SMALL_EROSION, "-o", str(tmp_path), "--json"]) == 0
    out, err = capsys.readouterr()
    r = json.loads(out)
    assert r["world"] == 129 and r["halo"] == 16
    for key in ("band_mean_pct", "interior_mean_pct", "carved_band_pct", "carved_interior_pct"):
        assert 0.0 < r[key] < 100.0
    assert r["band_max_pct"] >= r["band_mean_pct"] and r["interior_max_pct"] >= r["interior_mean_pct"]
    assert (tmp_path / "seams.png").stat().st_size > 1000 and "seams.png" in err + out


def test_seams_bench_needs_erosion(capsys):
    assert main(["bench", "--seams", "2", "--tile-size", "65"]) == 2
    assert "erodes nothing" in capsys.readouterr().err


@pytest.mark.slow
def test_world_bench_reports_tiles_per_second(tmp_path, capsys):
    assert main(["bench", "--world", "--sizes", "1,2", "--tile-size", "33", "-o", str(tmp_path), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [(row["workers"], row["threads"], row["tiles"]) for row in r["rows"]] == [
        (1, 1, 1), (1, 1, 4), (2, 1, 1), (2, 1, 4), (1, 2, 1), (1, 2, 4)]
    assert r["estimate_65537"]["layout"] in {row["layout"] for row in r["rows"]}
    for row in r["rows"]:
        assert row["tiles_per_s"] == pytest.approx(row["tiles"] / row["seconds"])
        assert row["peak_worker_mb"] > 10
    assert r["estimate_65537"]["tiles"] == (65536 // 32) ** 2 and (tmp_path / "world.png").exists()


def test_load_bench_times_both_thread_counts_with_and_without_load(capsys):
    assert main(["bench", "topdown-300", "--load", "1", "--frames", "3", "--size", "96x72", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [row["busy"] for row in r["rows"]] == [0, 1]
    for row in r["rows"]:
        assert row["ratio"] == pytest.approx(row["default_ms"] / row["one_thread_ms"])
    import numba

    assert numba.get_num_threads() == r["threads"]  # put back
    assert main(["bench", "--load", "-1"]) == 2
