"""Smoke runs of the real ``eqa houses`` entry points."""

import json

from typer.testing import CliRunner

from eqa.cli.main import app

runner = CliRunner()


def test_generate_stats_show_export(tmp_path):
    out = tmp_path / "houses"
    r = runner.invoke(app, ["houses", "generate", "--n", "6", "--seed", "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    files = sorted(out.glob("*.json"))
    assert len(files) == 6
    before = files[0].read_bytes()
    # Resume: a rerun keeps what is there and rewrites a corrupt file.
    files[1].write_text("{ broken")
    r = runner.invoke(app, ["houses", "generate", "--n", "6", "--seed", "4", "--out", str(out)])
    assert r.exit_code == 0 and "1 houses written, 5 kept" in r.output
    assert files[0].read_bytes() == before

    r = runner.invoke(app, ["houses", "stats", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["houses"] == 6 and s["disconnected"] == 0 and s["overlapping_objects"] == 0
    assert {"room_types", "object_categories"} <= set(s)
    assert sum(s["room_types"].values()) >= 18

    png, glb = tmp_path / "map.png", tmp_path / "h.glb"
    assert runner.invoke(app, ["houses", "show", str(files[0]), "--out", str(png)]).exit_code == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert runner.invoke(app, ["houses", "export", str(files[0]), "--out", str(glb)]).exit_code == 0
    assert glb.read_bytes()[:4] == b"glTF"


def test_bad_file_is_a_clear_error(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps({"format": "eqa-house", "version": 1}))
    r = runner.invoke(app, ["houses", "show", str(p), "--out", str(tmp_path / "m.png")])
    assert r.exit_code == 2
    assert "bad.json: field 'generator' is missing" in r.output
    r = runner.invoke(app, ["houses", "stats", str(tmp_path / "empty"), "--json"])
    assert r.exit_code == 2 and "eqa houses generate" in r.output
