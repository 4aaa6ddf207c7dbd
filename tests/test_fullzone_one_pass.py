"""The full-zone benchmark's one-pass mode (bakefarm_tools.bench.fullzone --one-pass): the cost per
zone x time of day is the one-pass bake's over its number of times, set beside the one-time bakes
of the same run, and each time's textures are compared byte for byte with its one-time bake."""

from __future__ import annotations

import pytest

from bakefarm_tools.bench import fullzone as fz


def _bake(cpu: float, wall: float) -> dict:
    return {"command": "bakefarm bake", "wall": wall, "cpu": cpu, "idle_wall": cpu / 2, "load_before": (1.0, 1, 1),
            "load_after": (2.0, 1, 1)}


def test_per_time_figures_are_the_totals_over_the_times_with_a_mock_bake(tmp_path, monkeypatch):
    """The bake itself is mocked (a whole zone takes minutes): this checks the arithmetic and the command."""
    monkeypatch.setattr(fz, "bake_zone", lambda zone_dir, tods, out, worker: {**_bake(300.0, 200.0), "tods_arg": tods})
    zone = tmp_path / "harbour"
    (zone / "lighting").mkdir(parents=True)
    for t in ("noon", "dawn", "night"):
        (zone / "lighting" / f"{t}.toml").write_text("[sun]\nangular_radius = 0.27\n")
    j = fz.bake_times(zone, ["noon", "dawn", "night"], tmp_path / "out", tmp_path / "worker")
    assert j["tods_arg"] == "noon-exact,dawn-exact,night-exact"  # the exact lighting of every time, in one run
    assert (j["cpu_per_time"], j["wall_per_time"], j["idle_wall_per_time"]) == (100.0, pytest.approx(200 / 3), 50.0)
    assert "angular_radius = 0.0" in (zone / "lighting" / "dawn-exact.toml").read_text()
    with pytest.raises(SystemExit, match="two or more"):
        fz.bake_times(zone, ["noon"], tmp_path / "out", tmp_path / "worker")


def test_the_table_sets_the_pass_beside_the_one_time_bakes():
    one_pass = {**_bake(300.0, 200.0), "tods": ["noon", "dawn"], "times": 2, "cpu_per_time": 150.0,
                "wall_per_time": 100.0, "idle_wall_per_time": 75.0, "commit": "abc1234",
                "same_bytes": {"noon": True, "dawn": False}}
    results = [{"zone": "harbour", "tod": t, "bake": _bake(cpu, 100.0), "one_pass": one_pass}
               for t, cpu in (("noon", 200.0), ("dawn", 250.0))]
    rows = [line for line in fz.one_pass_table(results) if line.startswith("| harbour")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[:3] == ["harbour", "noon,dawn", "abc1234"]
    assert cells[7:12] == ["100.0", "150.0", "75.0", "225.0", "1.50x"]  # one-time 450 s over the pass's 300 s
    assert cells[12] == "noon: yes, dawn: NO"
    assert fz.one_pass_table([{"zone": "harbour", "tod": "noon", "bake": _bake(1.0, 1.0)}]) == []


def test_same_textures_compares_every_texture(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        d.mkdir()
        for t in fz.TEXTURES:
            (d / t).write_bytes(t.encode())
    assert fz.same_textures(a, b)
    (b / "ao.exr").write_bytes(b"other")
    assert not fz.same_textures(a, b)
