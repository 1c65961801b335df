import json

import pytest

from eqa.house.generate import generate_house
from eqa.house.model import (
    FORMAT_VERSION,
    HouseFormatError,
    house_from_dict,
    load_house,
    save_house,
)


def test_json_round_trip_is_exact(tmp_path):
    h = generate_house(7, 3)
    path = tmp_path / "h.json"
    save_house(h, path)
    again = load_house(path)
    assert again == h
    save_house(again, tmp_path / "h2.json")
    assert (tmp_path / "h2.json").read_bytes() == path.read_bytes()
    assert not list(tmp_path.glob(".*tmp")), "atomic write left a temporary file"


def _write(tmp_path, d):
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


def test_missing_field_names_field_and_file(tmp_path):
    d = generate_house(1, 0).to_dict()
    del d["rooms"][2]["bbox"]
    p = _write(tmp_path, d)
    with pytest.raises(HouseFormatError, match=r"bad\.json.*rooms\[2\]\.bbox.*missing"):
        load_house(p)


def test_wrong_type_names_field(tmp_path):
    d = generate_house(1, 0).to_dict()
    d["objects"][0]["size"] = [1.0, "wide", 1.0]
    with pytest.raises(HouseFormatError, match=r"objects\[0\]\.size\[1\].*number"):
        load_house(_write(tmp_path, d))


def test_wrong_version_says_which_versions(tmp_path):
    d = generate_house(1, 0).to_dict()
    d["version"] = FORMAT_VERSION + 1
    with pytest.raises(HouseFormatError, match=r"version.*reads version 1"):
        load_house(_write(tmp_path, d))


def test_dangling_references_are_rejected():
    d = generate_house(1, 0).to_dict()
    d["objects"][0]["room"] = 99
    with pytest.raises(HouseFormatError, match=r"objects\[0\]\.room"):
        house_from_dict(d, "x.json")
    d = generate_house(1, 0).to_dict()
    d["doors"][0]["rooms"] = [0, 42]
    with pytest.raises(HouseFormatError, match=r"doors\[0\]\.rooms"):
        house_from_dict(d, "x.json")


def test_corrupt_json_and_missing_file(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"format": "eqa-house", ')
    with pytest.raises(HouseFormatError, match="not valid JSON"):
        load_house(p)
    with pytest.raises(HouseFormatError, match="no such file"):
        load_house(tmp_path / "nope.json")
