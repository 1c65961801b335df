"""``eqa dataset export --format habitat``: a dataset as habitat-lab's EQA episodes and scenes.

Layout of the export (docs/FORMATS.md, "habitat export")::

    OUT/episodes/{train,val,test}.json.gz   # habitat's MP3DEQA-v1 dataset files
    OUT/scene_datasets/eqa/{house}/{house}.glb            # the house (eqa.house.gltf)
    OUT/scene_datasets/eqa/{house}/{house}.semantic.glb   # one colour per object / surface
    OUT/scene_datasets/eqa/{house}/{house}.semantic.txt   # id, colour, name, region (HM3D's)

One episode per question and spawn (T-10, T-30, T-50) with a stored expert path. Conventions
(habitat's on the right):

- axes: our z-up world point (x, y, z) is (x, z, -y), y up; the agent stands on the floor (y 0);
- heading: our yaw (from +x, counter-clockwise seen from above) is a rotation about +Y by
  ``yaw - 90`` degrees (habitat's agent looks along its local -Z), as an (x, y, z, w) quaternion;
- actions: ours 0 forward, 1 left, 2 right, 3 stop are habitat's 1, 2, 3, 0 (MOVE_FORWARD,
  TURN_LEFT, TURN_RIGHT, STOP); a step is 0.25 m and a turn 9 degrees (habitat's default turn is
  10: set ``turn_angle: 9``);
- vocabularies: questions ``<pad> <unk> <s> </s>`` then our words, answers ``<unk>`` then ours;
  ``question_tokens`` are habitat's tokenisation (lower case, "?" and "," dropped) as ids.
"""

from __future__ import annotations

import gzip
import json
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from eqa.data.format import (
    SPLITS,
    DatasetRecord,
    QuestionRecord,
    house_path,
    load_dataset,
    target_margin,
)
from eqa.fileio import atomic_write_bytes, atomic_write_text
from eqa.house.gltf import export_glb, semantic_table
from eqa.house.grid import OccupancyGrid, distance_at, target_region
from eqa.house.model import House, load_house
from eqa.progress import silent
from eqa.questions.vocab import SPECIAL
from eqa.sim.agent import FORWARD, STOP, TURN_LEFT, TURN_RIGHT, Pose

FORMATS = ("habitat",)
SPAWNS = ("T10", "T30", "T50")
SCENES_PREFIX = "eqa"  # scene ids are relative to the scene_datasets folder
HABITAT_ACTIONS = {FORWARD: 1, TURN_LEFT: 2, TURN_RIGHT: 3, STOP: 0}
QUESTION_SPECIAL = ("<pad>", "<unk>", "<s>", "</s>")  # habitat's VocabFromText order
ANSWER_UNK = "<unk>"
_SPLIT = re.compile(r"([^\w-]+)")  # habitat.datasets.utils.SENTENCE_SPLIT_REGEX


def to_habitat_position(x: float, y: float, z: float = 0.0) -> list[float]:
    """Our z-up (x, y, z) as habitat's y-up [x, z, -y]."""
    return [float(x), float(z), float(-y)]


def from_habitat_position(p) -> tuple[float, float, float]:
    """Habitat's [x, y, z] (y up) as our (x, y, z) (z up)."""
    return float(p[0]), float(-p[2]), float(p[1])


def to_habitat_rotation(yaw_rad: float) -> list[float]:
    """Our heading as habitat's (x, y, z, w) quaternion about +Y."""
    theta = yaw_rad - math.pi / 2
    return [0.0, math.sin(theta / 2), 0.0, math.cos(theta / 2)]


def from_habitat_rotation(q) -> float:
    """Habitat's (x, y, z, w) rotation about +Y as our yaw (radians, in [0, 2 pi))."""
    theta = 2 * math.atan2(q[1], q[3])
    return (theta + math.pi / 2) % (2 * math.pi)


def habitat_tokens(text: str) -> list[str]:
    """Habitat's question tokenisation: lower case, "'s" split off, "," and "?" dropped."""
    s = text.lower().replace("'s", " 's").replace(",", "").replace("?", "")
    return [t.strip() for t in _SPLIT.split(s) if t.strip()]


def vocabularies(dataset: DatasetRecord) -> tuple[list[str], list[str]]:
    """Habitat's question and answer word lists (special tokens first)."""
    qv = dataset["vocab"]["questions"]
    words = [w for w in sorted(qv, key=qv.get) if w not in SPECIAL and w != "?"]
    av = dataset["vocab"]["answers"]
    return [*QUESTION_SPECIAL, *words], [ANSWER_UNK, *sorted(av, key=av.get)]


def _pose(p) -> dict[str, list[float]]:
    x, y, heading = p
    yaw = Pose(x, y, int(heading)).yaw
    return {"position": to_habitat_position(x, y), "rotation": to_habitat_rotation(yaw)}


def _goal(house: House, q: QuestionRecord) -> dict[str, Any]:
    t = q["target"]
    room = house.rooms[t["room"]]
    view = [_pose(t["pose"])]
    obj = t.get("object")
    if obj is None:  # a question about a room: the room's centre
        x0, y0, x1, y1 = room.bbox
        return {
            "position": to_habitat_position((x0 + x1) / 2, (y0 + y1) / 2),
            "radius": None,
            "object_id": f"room_{room.id}",
            "object_name": f"room_{room.id}_{room.type}",
            "object_category": None,
            "room_id": str(room.id),
            "room_name": room.type,
            "view_points": view,
        }
    o = house.objects[obj]
    return {
        "position": to_habitat_position(*o.position),
        "radius": None,
        "object_id": str(o.id + 1),  # the instance id of the semantic mesh and table
        "object_name": f"{o.category}_{o.id}",
        "object_category": o.category,
        "room_id": str(room.id),
        "room_name": room.type,
        "view_points": view,
    }


def habitat_episodes(
    dataset: DatasetRecord, houses: dict[str, House], split: str
) -> list[dict[str, Any]]:
    """The split's episodes in habitat's EQAEpisode layout, sorted by question id and spawn.

    ``info.geodesic_distance``: metres from the spawn to the question's target region (the
    evaluation's d_0).
    """
    margin = target_margin(dataset)
    qwords, answers = vocabularies(dataset)
    qindex = {w: i for i, w in enumerate(qwords)}
    unk = qindex["<unk>"]
    aindex = {a: i for i, a in enumerate(answers)}
    out = []
    for hid in dataset["splits"][split]:
        house = houses[hid]
        grid = OccupancyGrid(house)
        for q in sorted(dataset["questions"][hid], key=lambda q: q["id"]):
            ex = q["expert"]
            t = q["target"]
            field = grid.distance_to(target_region(grid, house, t.get("object"), t["room"], margin))
            for spawn in SPAWNS:
                start = ex.get("spawns", {}).get(spawn)
                if start is None:
                    continue
                path = [
                    {**_pose(p), "action": HABITAT_ACTIONS[a]}
                    for p, a in zip(ex["poses"][start:-1], ex["actions"][start:], strict=True)
                ]
                first = _pose(ex["poses"][start])
                d0 = distance_at(field, grid, *ex["poses"][start][:2])
                out.append(
                    {
                        "episode_id": f"{q['id']}/{spawn}",
                        "scene_id": f"{SCENES_PREFIX}/{hid}/{hid}.glb",
                        "start_position": first["position"],
                        "start_rotation": first["rotation"],
                        "info": {"spawn": spawn, "geodesic_distance": round(d0, 4),
                                 "question_id": q["id"], "eqa_type": q["type"]},
                        "goals": [_goal(house, q)],
                        "start_room": None,
                        "shortest_paths": [path],
                        "question": {
                            "question_text": q["question"],
                            "answer_text": q["answer"],
                            "question_tokens": [
                                qindex.get(w, unk) for w in habitat_tokens(q["question"])
                            ],
                            "answer_token": aindex[q["answer"]],
                            "question_type": q["type"],
                        },
                    }
                )  # fmt: skip
    return out


def semantic_txt(house: House) -> str:
    """HM3D's ``*.semantic.txt``: a header, then ``id,RRGGBB,"name",region`` per semantic id."""
    lines = ["HM3D Semantic Annotations"]
    for key, (rgb, name, region) in semantic_table(house).items():
        lines.append(f'{key},{"".join(f"{c:02X}" for c in rgb)},"{name}",{region}')
    return "\n".join(lines) + "\n"


def export_habitat(
    data_dir: str | os.PathLike,
    out: str | os.PathLike,
    progress: Callable = silent,
) -> dict[str, Any]:
    """Write the habitat export of a dataset (see the module docstring); returns counts."""
    data_dir, out = Path(data_dir), Path(out)
    ds = load_dataset(data_dir)
    hids = sorted({h for s in SPLITS for h in ds["splits"][s]})
    houses: dict[str, House] = {}
    with progress("exporting scenes", len(hids)) as advance:
        for hid in hids:
            house = houses[hid] = load_house(house_path(data_dir, ds, hid))
            folder = out / "scene_datasets" / SCENES_PREFIX / hid
            folder.mkdir(parents=True, exist_ok=True)
            export_glb(house, folder / f"{hid}.glb", ceiling=True)
            export_glb(house, folder / f"{hid}.semantic.glb", ceiling=True, colors="instance")
            atomic_write_text(folder / f"{hid}.semantic.txt", semantic_txt(house))
            advance()
    qwords, answers = vocabularies(ds)
    counts = {}
    for split in SPLITS:
        episodes = habitat_episodes(ds, houses, split)
        doc = {
            "episodes": episodes,
            "question_vocab": {"word_list": qwords},
            "answer_vocab": {"word_list": answers},
        }
        raw = json.dumps(doc, separators=(",", ":")).encode()
        (out / "episodes").mkdir(parents=True, exist_ok=True)
        # mtime 0: the same dataset gives the same bytes.
        atomic_write_bytes(out / "episodes" / f"{split}.json.gz", gzip.compress(raw, mtime=0))
        counts[split] = len(episodes)
    return {"episodes": counts, "scenes": len(hids), "out": str(out)}
