"""A modular navigator: map what the camera sees, find the question's object, go and look at it.

Unlike the learned navigators, nothing here is trained end to end; only its perception is
learned. Every step the agent

1. **perceives**: a depth image and a mask of the question's object category, either predicted
   from the RGB frame by its perception network (:class:`CnnPerception` over
   :class:`~eqa.models.perception.PerceptionNet`, ``eqa train perception``: the agent's own
   camera, row Modular-CNN) or
   read from the simulator's depth and semantic render (:class:`TruePerception`, the upper bound
   that separates perception error from navigation error; row Modular-True);
2. **maps**: back-projects the pixels into a top-down grid around its spawn (0.1 m cells):
   each image column is a ray of free space up to its nearest pixels at body height (not the
   floor), where it marks an obstacle (a laser scan); pixels of the target category are counted
   where they land. It knows its own motion (odometry with a bump sensor: a forward move goes
   0.25 m or, on a collision, nowhere), so the map needs no localisation; a bump marks the cell
   ahead as an obstacle;
3. **plans**: once enough target pixels are mapped, the goal is every cell within
   :data:`STOP_RADIUS` of them; before that, the frontier between mapped free space and the
   unknown, scored by its path length plus the turns to face it plus the turns between its
   bearing from the spawn and the spawn's heading, less a lure where it has mapped objects that
   usually share a room with the question's, and less again near floor of the room type the
   question wants (the room it names, or where its object usually stands), told by the floor's
   colour in the agent's own frame (:mod:`eqa.rollout.rooms`) (all in actions: the agent
   prefers to keep going the way it faces, the way it faced at the spawn, which is the expert's
   heading, and toward the object's likely room; the affinities, the rooms' usual objects and
   the floors' colours are counted in the train houses);
   a Dijkstra field over the map (unknown cells cost more) gives the direction to go. After
   :data:`FALLBACK_AFTER` frames with no target mapped, the cells where the network was unsure
   of it (a weak target) serve as the target: the episode ends at its best guess;
4. **acts**: turns toward that direction, else steps forward; at the goal it turns to face the
   object's mapped centre and stops (also when it keeps bumping within 1.5 m of it: the object
   may stand behind furniture). With no frontier left it stops where it is.

The category comes from the question's program (the noun the question names).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy import ndimage
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from eqa.house.catalog import SEMANTIC_ID, SEMANTIC_NAMES, STRUCTURE
from eqa.house.model import House
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.params import AGENT
from eqa.rollout.agents import Agent
from eqa.rollout.rooms import floor_room_scores
from eqa.sim.agent import FORWARD, N_HEADINGS, STOP, TURN_LEFT, TURN_RIGHT

FLOOR = SEMANTIC_ID["floor"]
FIRST_OBJECT = len(STRUCTURE) + 1  # semantic ids from here on are object categories
MODULAR_ROWS = ("Modular-CNN", "Modular-True")  # own camera (CNN perception); true perception
PERCEPTION_CKPT = "perception.pt"  # Modular-CNN's network, beside the run's cnn.pt
CELL = 0.1  # map cell (m)
MAP_CELLS = 640  # the map covers 64 m x 64 m around the spawn
MAX_RANGE = 4.0  # depth beyond this is not mapped (m)
BODY = (0.1, 1.8)  # pixels between these heights (m) are obstacles
HIT_PIXELS = 3  # a column's free ray ends at its 3rd-nearest obstacle pixel
INFLATE = 2  # obstacle cells grown by this many cells (the agent's radius, 0.15 m)
UNKNOWN_COST = 2.0  # a step through unmapped space costs this many mapped steps
TARGET_PIXELS = 12  # target pixels (perception's resolution) mapped before going there
# The perception net's probability of the category that makes a target pixel (on val, 0.7 with
# 40 pixels stopped less and ended farther).
CNN_CONFIDENCE = 0.5
STUCK_RADIUS, STUCK_BUMPS = 1.5, 2  # this near the target, this many bumps: stop where it is
STOP_RADIUS = 0.5  # the goal: cells within this of a mapped target cell (the target margin)
FRONTIER_MIN = 1.0  # frontier cells nearer than this (m) are ignored (the floor at one's feet)
FACE_TOLERANCE = math.radians(AGENT.turn_deg / 2)
LOOKAHEAD = 10  # cells down the path the agent heads for
WINDOW_PAD = 8  # cells around the mapped area that planning looks at
ACTIONS_PER_RAD = N_HEADINGS / (2 * math.pi)
# Frontier scores, in actions. A frontier whose bearing from the spawn is off the spawn's heading
# costs HEADING_PRIOR times the turns of that angle more: the benchmark spawns an agent facing
# along the expert's path, as Forward-only exploits (val houses 3-12, Modular-True: d_T 0.45 /
# 1.78 / 4.77 m without, 0.24 / 1.14 / 3.36 m with 1.0; an information-gain bonus did worse,
# docs/NAVIGATION.md item 5).
HEADING_PRIOR = 1.0
# Where the object is likely to be: a frontier within LURE_RADIUS (m) of a mapped object of a
# category that shares a room with the question's in a share p of the train houses' rooms
# (:func:`room_affinity`) costs LURE * p actions less; a category counts in a frame from
# LURE_PIXELS pixels on (0: no lure). Val, Modular-True, houses 3-7 / 8-12 / 13-17, T-30
# accuracy 56.4 / 66.0 / 61.4 -> 60.0 / 64.2 / 68.4%, d_T 1.54 / 0.73 / 0.86 -> 1.26 / 0.56 /
# 0.80 m; 20 did worse from T-50 (docs/NAVIGATION.md item 5).
LURE = 10.0
LURE_RADIUS = 2.0
LURE_PIXELS = 12
# The question's room, by the floor's colour (:mod:`eqa.rollout.rooms`): each mapped floor cell
# holds how likely it lies in a room type the question wants (the room it names, else the
# types its object stands in across the train houses); a frontier within ROOM_RADIUS (m) of
# such floor costs ROOM_LURE times that likelihood actions less (0: off). Val, Modular-CNN,
# houses 0-26 / 27-66, T-50: accuracy 32.5 / 31.3 -> 36.4 / 34.5%, d_T 4.31 / 4.40 -> 3.73 /
# 3.65 m, %r_T 30 -> 43% (27-66); Modular-True 42.0 / 41.0 -> 48.5 / 47.5%; 10, 20 and 80
# within a point or two of 40, a 2 m radius worse (docs/NAVIGATION.md item 8).
ROOM_LURE = 40.0
ROOM_RADIUS = 1.0
# With ROOM_GATE, target (and weak target) cells are ignored where the floor mapped within
# ROOM_RADIUS of them scores under ROOM_GATE: a detection in a room the question's object does
# not stand in is taken for a false one (cells with no floor mapped nearby are kept; 0: off).
# Measured, off: val houses 0-26, Modular-CNN with ROOM_LURE 20, 0.05: accuracy 54.1 / 46.2 /
# 34.4 -> 53.4 / 46.2 / 35.1%, d_T equal to 0.02 m (docs/NAVIGATION.md item 8).
ROOM_GATE = 0.0
# With ROOM_BOOST, where the floor mapped within ROOM_RADIUS scores at least ROOM_BOOST (the
# agent looks into a room its object usually stands in), the weak target (FALLBACK_CONFIDENCE)
# counts as the target from the first frame: there the object is likelier than the network's
# training prior, so its unsure pixels are taken (0: off). Measured, off: val houses 0-26,
# Modular-CNN, 0.5: accuracy 54.1 / 46.9 / 36.4 -> 52.1 / 44.6 / 36.1%, d_T at T-30 1.96 ->
# 2.16 m; 0.8 no better (docs/NAVIGATION.md item 8).
ROOM_BOOST = 0.0
# After FALLBACK_AFTER frames, an episode that has mapped no target goes for where the network
# gave the target a probability of at least FALLBACK_CONFIDENCE (a weak target), so that it
# ends looking at its best guess instead of wherever exploring left it (0: never). Val houses
# 0-26, Modular-CNN: accuracy 49.8 / 47.5 / 33.1 -> 52.1 / 47.9 / 32.5%, d_T 0.99 / 2.37 / 4.37
# -> 0.70 / 2.07 / 4.31 m, %stop 60 / 55 / 26 -> 72 / 69 / 44 (docs/NAVIGATION.md item 5).
FALLBACK_AFTER = 60
FALLBACK_CONFIDENCE = 0.2
# Measured, off: after GIVE_UP_AFTER frames, an episode with nothing it can reach to go to (no
# target, sure or weak) stops where it stands instead of exploring on; GIVE_UP_ROOM > 0 gives up
# only where room_here() reaches that share. Val houses 0-26, colour answerer and vqa-nav: 60
# frames stop 73 / 70 / 52 -> 91 / 89 / 92% but answer 47.9 -> 44.6% from T-50 (70: 45.6, 80:
# 46.2; 60 with the room at 0.5: 46.6, %stop 82 / 77 / 62): the late walks find things
# (docs/NAVIGATION.md item 23).
GIVE_UP_AFTER = 0
GIVE_UP_ROOM = 0.0
# Measured, off: with VERIFY_PIXELS, an episode at its goal and facing the target's mapped
# centre stops only if its last frame shows at least VERIFY_PIXELS sure target pixels; else it
# takes the target for a false detection, drops those cells (grown by VERIFY_GROW) from its map
# for the rest of the episode and explores on: at most VERIFY_TIMES times, and only within its
# first VERIFY_BEFORE frames (the fallback's weak guess is never checked). Val houses 0-26,
# colour answerer and vqa-nav, 12 pixels, paired: -0.3 (-1.6 to +1.0) / 0.0 / 0.0 points, %stop
# unchanged (4 pixels the same), though it drops a third of the targets it checks
# (docs/NAVIGATION.md item 24).
VERIFY_PIXELS = 0
VERIFY_TIMES = 1
VERIFY_BEFORE = 80
VERIFY_GROW = 2
# Measured, off: with GOAL_SWEEP, an episode at its goal, facing the target's mapped centre with
# fewer than TARGET_PIXELS of it in the frame, turns left until its frame shows them, centres
# them (a turn that would undo the last one holds the view instead) and stops; after a whole
# turn with nothing it stops facing the mapped centre again. It sweeps only where the actions
# left allow a whole turn; else it stops as before. Val houses 0-26, colour answerer and
# vqa-nav, paired: -1.0 (-3.0 to +1.3) points from T-10, not one answer changed from T-30 or
# T-50 (docs/NAVIGATION.md item 25).
GOAL_SWEEP = False
# Measured, off: a frontier costs FAR_WEIGHT actions less per forward step (0.25 m) it lies
# from the spawn, once the episode has seen FAR_AFTER frames (from T-50, Modular-True never
# enters the target's room in half its val episodes). Val, all 67 houses, Modular-CNN with 0.5
# after 30 frames: accuracy 49.7 / 45.3 / 31.8 -> 49.1 / 44.9 / 33.6%, d_T at T-50 4.36 ->
# 4.24 m, at T-10 0.72 -> 0.81 m: within noise (docs/NAVIGATION.md item 5).
FAR_WEIGHT = 0.0
FAR_AFTER = 0
# Measured, off: a long search. After LONG_AFTER frames with nothing found (-1: from the
# first), frontiers nearer than LONG_FRONTIER_MIN (m) are ignored and a frontier's turns to face
# it cost LONG_TURN_WEIGHT actions each, so the agent stops scanning the room it stands in (the
# nearest frontiers are the edges of its 60-degree view, a few turns away: from T-50 60 of
# Modular-True's 88 actions are turns) and walks on (0: off). Val, after 35 frames, T-50
# accuracy with the nav answerer: Modular-True +2.0 / +3.9 points on houses 0-26 / 27-66, T-10
# and T-30 within a point or two; Modular-CNN 0.0 / -0.4 (docs/NAVIGATION.md item 5).
LONG_AFTER = 0
LONG_FRONTIER_MIN = 2.0
LONG_TURN_WEIGHT = 2.0
# Measured, off: the goal of a preposition question ("what is next to the X?") is the cells
# within this of the X (m) instead of STOP_RADIUS, so that what stands beside or above it is in
# view (0: STOP_RADIUS). Val houses 0-26, Modular-True, preposition accuracy 37.8 / 31.1 / 23.0%
# at 0.5 m; 1.0 m 29.7 / 32.4 / 23.0%, 1.5 m 24.3 / 27.0 / 25.7% (docs/NAVIGATION.md item 5).
PREP_STOP_RADIUS = 0.0
# A preposition question's answer is another object beside, on or above the X ("what is next
# to the X?"): facing the X's centre leaves it out of the frame. With RELATE_FACE, such an
# episode maps the other objects it sees (any object category but the X's) and at the goal faces
# the midpoint of the X and the objects mapped within RELATE_RADIUS (m) of it, as the expert's
# best view of such a question shows both. Measured, off: same houses, the answer object in view
# at T-10 54 -> 64%, preposition accuracy 37.8 / 31.1 / 27.0% (bench/modular_prep.py).
RELATE_FACE = False
RELATE_RADIUS = 1.0
# Measured, off: the goal is the cells within STOP_RADIUS of the target cells that hold the
# largest CORE_SHARE of the mapped target pixels (1: of every target cell). The network's depth,
# when short, smears an object's far views toward the agent in cells of few pixels each (val
# houses 0-13, T-30: 30% of Modular-CNN's episodes stop on a true detection short of the
# region). Val, all 67 houses, Modular-CNN, 0.7: accuracy +2.0 / +0.7 / +1.7 points, d_T -0.06
# / -0.11 / -0.07 m, but %stop -5 / -6 / -5 (docs/NAVIGATION.md item 5).
CORE_SHARE = 1.0
# Measured, off: at the goal, before it stops, the agent walks on toward the target while its
# last frame shows at least TARGET_PIXELS of it farther than APPROACH_DEPTH (m, the median
# horizontal distance of those pixels), for at most APPROACH_STEPS actions (0: off). Val houses
# 0-26, Modular-CNN, 0.8: d_T 0.70 / 2.07 / 4.31 -> 0.65 / 1.92 / 4.23 m, accuracy within
# noise (the stops it brings nearer answer no better; docs/NAVIGATION.md item 5).
APPROACH_DEPTH = 0.0
APPROACH_STEPS = 10
# Measured, off: with BEST_VIEW, the agent remembers the pose whose frame showed the most sure
# target pixels and goes back there (on its map, then turns to that heading) instead of ending
# on a view with fewer than BEST_VIEW times as many: when it would stop, and when only enough
# actions are left to walk back (0: off). From T-10 and T-30 a fifth of Modular-CNN's val
# episodes had the target in view on the way and not in the 5 answer frames, and answered 41 /
# 31% against 62 / 58% (bench/seen_on_way.py). Val houses 0-26, Modular-CNN, 0.5: accuracy
# 54.1 / 46.9 / 36.4 -> 51.5 / 45.2 / 36.7%, %vis 70 / 58 / 32 -> 73 / 59 / 30 (0.2: 51.8 /
# 45.2 / 36.4%): its best frame is often a false detection, and the views it lost were mostly
# ones its network missed (docs/NAVIGATION.md item 12). The actions left are reckoned from
# the frames its map has seen: right for the modular rows, not for a search row's (its map
# starts after the look).
BEST_VIEW = 0.0
RETURN_CHECK = 40  # actions left from which the walk back is costed every step
# Measured, off: the floor is flat and the camera's height known, so where a column's floor
# ends under what stands on it gives that thing's distance, whatever the predicted depth says.
# With FLOOR_CONTACT, each column's obstacle (and a target pixel's depth, where the target is
# what stands there) is put no farther than that contact. Val houses 0-26, Modular-CNN: d_T
# 0.66 / 2.09 / 4.51 m, accuracy within noise: no gain (docs/NAVIGATION.md item 5).
FLOOR_CONTACT = False
# Measured, off: a predicted depth blurs across a depth edge (a door's jamb, a table's side), so
# pixels float in the gap between the near and the far surface and a column's ray ends on them.
# With EDGE_JUMP, a pixel whose 3x3 neighbourhood spans more than EDGE_JUMP times its nearest
# depth is no obstacle (a column left with none maps free space to MAX_RANGE). Val houses 0-26,
# Modular-CNN, 0.15: d_T 0.70 / 2.07 / 4.31 -> 0.65 / 1.99 / 4.38 m, accuracy within noise; 0.3
# no better (docs/NAVIGATION.md item 5).
EDGE_JUMP = 0.0
# With LOOK_RANGE (m), mapped free space counts as searched only where the camera has seen it
# from within that distance: the detector finds a small object from 1-2 m, rarely from the
# map's 4 m, so a room seen whole from its door was not searched. Free cells never seen from
# that near are frontiers too, where the floor mapped within ROOM_RADIUS of them scores at
# least LOOK_ROOM of the best room the question allows (0: anywhere; LOOK_RANGE 0: off), and
# only once the episode has seen more than LOOK_AFTER frames. Val, Modular-CNN, colour answerer
# and vqa-nav, paired over all 67 houses (749 questions), 2.0 m after 40 frames: -0.3 (-1.6 to
# +1.1) / -0.7 (-2.7 to +1.1) / +3.2 (+0.7 to +5.9) points; on the held-out houses 27-66 alone
# T-50 +1.6 (-1.8 to +5.2). From the first frame, or only in a wanted room, it cost T-30
# (docs/NAVIGATION.md item 26).
LOOK_RANGE = 2.0
LOOK_ROOM = 0.0
LOOK_AFTER = 40


def question_relation(program: list[dict]) -> str | None:
    """The relation a preposition question asks about ("on", "next to", ...), else None."""
    for op in program:
        if op.get("op") == "relate":
            return str(op["args"][0])
    return None


def question_category(program: list[dict]) -> str | None:
    """The object category a question's program filters on (None for a room-only question)."""
    for op in program:
        if op.get("op") == "filter_category":
            return str(op["args"][0])
    return None


class TruePerception:
    """The simulator's depth and semantic render, at the CNN's output resolution."""

    name = "true"
    needs_semantic = True
    min_pixels = TARGET_PIXELS

    def __call__(self, frames: list, categories: list[int]) -> tuple[np.ndarray | None, ...]:
        """(N, h, w) depth (m), target and floor masks and semantic ids of rendered frames.

        The fifth value, the weak target mask, is None: the render is sure, so the fallback
        has no guess beyond the target itself and nothing is mapped for it.
        """
        s = OUTPUT_STRIDE
        depth = np.stack([f.depth[s // 2 :: s, s // 2 :: s] for f in frames])
        cat = np.stack([f.category[s // 2 :: s, s // 2 :: s] for f in frames])
        return depth, cat == np.asarray(categories)[:, None, None], cat == FLOOR, cat, None


class CnnPerception:
    """Depth and the target's mask predicted from the RGB frame by a trained network.

    A pixel is the target where the network gives the question's category a probability of at
    least ``thresholds[category]`` where one is given (:func:`calibrate_thresholds`; measured
    on val, not kept), else ``confidence``. The argmax alone fires on a rare category in most
    frames where it is absent (a class-balanced segmentation trades precision for recall).
    Pixels at :data:`FALLBACK_CONFIDENCE` or more are the weak target, the agent's late guess.
    """

    name = "cnn"
    needs_semantic = False
    min_pixels = TARGET_PIXELS

    def __init__(
        self,
        model: torch.nn.Module,
        confidence: float = CNN_CONFIDENCE,
        thresholds: Mapping[int, float] | None = None,
    ):
        """A :class:`~eqa.models.perception.PerceptionNet` (``eqa train perception``)."""
        self.model = model.eval()
        self.confidence = confidence
        self.thresholds = dict(thresholds or {})

    @torch.inference_mode()
    def __call__(self, frames: list, categories: list[int]) -> tuple[np.ndarray, ...]:
        """(N, h, w) predicted depth (m), target and floor masks, semantic ids, weak target mask.

        The semantic ids are the argmax; the weak target has a probability of at least
        :data:`FALLBACK_CONFIDENCE`.
        """
        rgb = torch.from_numpy(np.stack([f.rgb for f in frames])).permute(0, 3, 1, 2)
        out = self.model(rgb.float().div_(255.0))
        cats = torch.as_tensor(categories)
        thr = torch.tensor([self.thresholds.get(c, self.confidence) for c in categories])
        seg = out["seg"]
        top = seg.amax(1)
        logit = seg[torch.arange(len(frames)), cats.clamp(min=0)]
        # p >= t needs logit >= top + log t (the normaliser is at least the top logit): only
        # those pixels need the softmax's normaliser (the whole softmax cost as much as the
        # network's forward pass).
        low = torch.minimum(thr, torch.tensor(FALLBACK_CONFIDENCE)).log()
        mask = (logit >= top + low[:, None, None]) & (cats >= 0)[:, None, None]
        b, i, j = mask.nonzero(as_tuple=True)
        logp = logit[b, i, j] - seg.permute(0, 2, 3, 1)[b, i, j].logsumexp(1)
        weak = torch.zeros_like(mask)
        weak[b, i, j] = logp >= math.log(FALLBACK_CONFIDENCE)
        mask[b, i, j] = logp >= thr[b].log()
        floor = seg[:, FLOOR] >= top
        depth, labels = out["depth"].numpy(), seg.argmax(1).numpy()
        return depth, mask.numpy(), floor.numpy(), labels, weak.numpy()


# Per-category target thresholds (:func:`calibrate_thresholds`, measured and not kept:
# docs/NAVIGATION.md item 5): the candidates, the frames a category must be shown in to get its
# own, and the share of a frame that counts as showing a category.
THRESHOLD_GRID = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5)
CALIBRATION_FRAMES = 3
SHOWN_SHARE = 0.01


@torch.inference_mode()
def detection_scores(model: torch.nn.Module, rgb: np.ndarray, batch: int = 100) -> np.ndarray:
    """(N, K): per frame and semantic id, the :data:`TARGET_PIXELS`-th highest probability.

    ``rgb`` is (N, S, S, 3) uint8. The target is detected at threshold t exactly when its score
    is at least t.
    """
    model.eval()
    out = []
    for i in range(0, len(rgb), batch):
        x = torch.from_numpy(np.array(rgb[i : i + batch])).permute(0, 3, 1, 2)
        prob = model(x.float().div_(255.0))["seg"].softmax(1).flatten(2)
        out.append(prob.topk(TARGET_PIXELS, dim=2).values[:, :, -1].numpy())
    return np.concatenate(out)


def shown(labels: np.ndarray, n_categories: int) -> np.ndarray:
    """(N, K) bool: frame n's semantic labels (N, h, w) cover category k over SHOWN_SHARE."""
    counts = np.stack([np.bincount(f.ravel(), minlength=n_categories) for f in labels])
    return counts >= SHOWN_SHARE * labels[0].size


def calibrate_thresholds(
    scores: np.ndarray, truth: np.ndarray, beta: float = 1.0
) -> dict[int, float]:
    """Per object category, the target threshold with the best frame-level F-beta on ``truth``.

    ``scores`` are :func:`detection_scores`, ``truth`` :func:`shown`. Only categories shown in
    at least :data:`CALIBRATION_FRAMES` frames get one, from :data:`THRESHOLD_GRID`; a tie goes
    to the higher threshold. One threshold for all (0.5) finds the small categories (a vase, a
    kettle) in no val frame: their probability rarely reaches one half, yet ranks well. (On val
    navigation the calibrated thresholds stopped more often, nearer, but did not answer better,
    so :class:`CnnPerception` takes one threshold unless given these.)
    """
    out: dict[int, float] = {}
    b2 = beta * beta
    for k in range(FIRST_OBJECT, scores.shape[1]):
        n = int(truth[:, k].sum())
        if n < CALIBRATION_FRAMES:
            continue
        best = (-1.0, CNN_CONFIDENCE)
        for t in THRESHOLD_GRID:
            hit = scores[:, k] >= t
            tp = int((hit & truth[:, k]).sum())
            f = (1 + b2) * tp / (b2 * n + int(hit.sum()))  # b2 (tp + fn) + tp + fp
            if f > best[0] or (f == best[0] and t > best[1]):
                best = (f, t)
        out[k] = best[1]
    return out


@dataclass
class _Map:
    """One episode's top-down map, in cells around its spawn."""

    origin: tuple[float, float]
    free: np.ndarray = field(default_factory=lambda: np.zeros((MAP_CELLS, MAP_CELLS), np.float32))
    occupied: np.ndarray = field(
        default_factory=lambda: np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
    )
    target: np.ndarray = field(default_factory=lambda: np.zeros((MAP_CELLS, MAP_CELLS), np.float32))
    bumps: np.ndarray = field(default_factory=lambda: np.zeros((MAP_CELLS, MAP_CELLS), bool))
    lure: np.ndarray | None = None  # per cell, the largest room affinity mapped there
    room: np.ndarray | None = None  # per cell, summed floor scores (ROOM_LURE) ...
    room_n: np.ndarray | None = None  # ... over this many floor pixels
    others: np.ndarray | None = None  # pixels of other objects mapped per cell (RELATE_FACE)
    weak: np.ndarray | None = None  # weak target pixels mapped per cell (FALLBACK_AFTER)
    veto: np.ndarray | None = None  # cells whose target was found false (VERIFY_PIXELS)
    looked: np.ndarray | None = None  # cells seen from within LOOK_RANGE
    vetoes: int = 0  # targets found false
    sweep: int = -1  # turns of the sweep at the goal (GOAL_SWEEP; -1: none begun)
    turned: int = 0  # the sweep's last centring turn (0: none yet)
    seen: int = 0  # frames observed
    heading: int = 0  # at the spawn
    goal: tuple[int, int] | None = None  # the frontier cell being explored toward
    stuck: int = 0  # bumps since the target was mapped
    view: tuple[float, float] | None = None  # the last frame's target: distance (m), bearing
    approached: int = 0  # actions taken by the approach (APPROACH_DEPTH)
    best: tuple | None = None  # (target pixels, x, y, heading) of the best frame (BEST_VIEW)
    now: int = 0  # sure target pixels in the last frame
    returning: bool = False  # on the way back to the best view
    box: list = field(default_factory=lambda: [MAP_CELLS, -1, MAP_CELLS, -1])  # i0 i1 j0 j1 seen

    @property
    def actions_left(self) -> int:
        """Actions the episode has left, the one being chosen included (a frame per action)."""
        return AGENT.max_actions - self.seen + 1

    def cell(self, x, y):
        """Map indices (i, j) of world positions (arrays or floats)."""
        i = np.floor((np.asarray(y) - self.origin[1]) / CELL).astype(np.int64) + MAP_CELLS // 2
        j = np.floor((np.asarray(x) - self.origin[0]) / CELL).astype(np.int64) + MAP_CELLS // 2
        return i, j

    def centre(self, i, j) -> tuple[float, float]:
        """World position of the centre of cell (i, j)."""
        return (
            self.origin[0] + (j - MAP_CELLS // 2 + 0.5) * CELL,
            self.origin[1] + (i - MAP_CELLS // 2 + 0.5) * CELL,
        )

    def landing(self, x, y, c, s, z, r):
        """Map indices of pixels ``z`` m ahead and ``r`` right per metre of depth.

        The camera stands at (x, y) facing (cos, sin) = (c, s); its right vector is (s, -c).
        """
        return self.cell(x + z * (c + r * s), y + z * (s - r * c))

    @staticmethod
    def inside(i, j):
        """Which of the indices (i, j) lie on the map."""
        return (i >= 0) & (i < MAP_CELLS) & (j >= 0) & (j < MAP_CELLS)

    def add(self, grid: np.ndarray, i, j, w=1.0) -> None:
        """Add ``w`` to ``grid`` once per (i, j) given (repeats add up)."""
        ok = self.inside(i, j)
        i, j = i[ok], j[ok]
        if not len(i):
            return
        cells, counts = np.unique(i * MAP_CELLS + j, return_counts=True)
        grid.flat[cells] += counts * w
        b = self.box
        b[0], b[1] = min(b[0], int(i.min())), max(b[1], int(i.max()))
        b[2], b[3] = min(b[2], int(j.min())), max(b[3], int(j.max()))

    def window(self, at: tuple[int, int], pad: int) -> tuple[slice, slice]:
        """Slices of the box of everything mapped and ``at``, padded."""
        b = self.box
        r0, r1 = max(0, min(b[0], at[0]) - pad), min(MAP_CELLS, max(b[1], at[0]) + pad + 1)
        c0, c1 = max(0, min(b[2], at[1]) - pad), min(MAP_CELLS, max(b[3], at[1]) + pad + 1)
        return slice(r0, r1), slice(c0, c1)


def _core(target: np.ndarray, share: float) -> np.ndarray:
    """The cells holding the largest ``share`` of ``target``'s mass (all of them at 1).

    Cells tied at the cut are taken in row-major order, as the README's numbers were measured.
    """
    nz = np.flatnonzero(target)
    if share >= 1.0 or not len(nz):
        return target > 0
    v = target.ravel()[nz]
    order = np.argsort(-v, kind="stable")
    mass = np.cumsum(v[order])
    n = min(int(np.searchsorted(mass, share * mass[-1])) + 1, len(nz))
    core = np.zeros(target.shape, bool)
    core.ravel()[nz[order[:n]]] = True
    return core


def _contact(floor: np.ndarray, up: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per column, the horizontal distance (m) at which the floor meets what stands on it.

    The lowest row of each column's lowest two non-floor pixels in a row (one stray pixel is
    not a contact) and, where the floor shows below it, the floor's distance at the boundary
    (rows ``up`` per metre of depth, columns ``right``; the camera at AGENT.camera_height over a
    flat floor). Where no floor shows below it, the bottom edge's distance: a bound. Infinite
    where the floor runs up to the horizon. Returns the distances and the rows.
    """
    h = floor.shape[0]
    pair = ~floor[1:] & ~floor[:-1]  # row r + 1 and the one above it are not floor
    has = pair.any(0)
    low = h - 1 - np.argmax(pair[::-1], axis=0)  # the lowest such row r + 1
    step = up[0] - up[1] if h > 1 else 0.0
    edge = up[np.minimum(low, h - 1)] - step / 2  # the ray at the pixel's lower edge
    dist = np.where(
        has & (edge < 0), AGENT.camera_height / np.maximum(-edge, 1e-6), np.inf
    ) * np.sqrt(1.0 + right**2)
    return dist, low


def _off_heading(bearing, hd: int):
    """Signed angle (radians, in [-pi, pi)) from heading index ``hd`` to ``bearing``."""
    return (bearing - hd * 2 * math.pi / N_HEADINGS + math.pi) % (2 * math.pi) - math.pi


def _rays(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel, the camera-frame offsets (right, up) per metre of depth."""
    t = math.tan(math.radians(AGENT.vfov_deg) / 2)
    right = (2 * (np.arange(w) + 0.5) / w - 1) * t * (w / h)
    up = (1 - 2 * (np.arange(h) + 0.5) / h) * t
    return np.broadcast_to(right[None, :], (h, w)), np.broadcast_to(up[:, None], (h, w))


def sighting(mask: np.ndarray, depth: np.ndarray, min_pixels: int, right=None):
    """Bearing and median planar distance (m) of a frame's target pixels, if it has enough.

    The bearing is in radians from straight ahead, left positive; only pixels of finite depth
    count. ``right``: :func:`_rays`' first array for the frame's size (made here if None).
    Returns None below ``min_pixels`` pixels.
    """
    tgt = mask & np.isfinite(depth)
    if tgt.sum() < min_pixels:
        return None
    if right is None:
        right, _ = _rays(*mask.shape)
    r = right[tgt]
    return -float(np.mean(np.arctan(r))), float(np.median(depth[tgt] * np.sqrt(1.0 + r**2)))


class ModularAgent(Agent):
    """The modular navigator over a batch of episodes (see the module's docstring).

    The runner calls :meth:`observe` with each episode's frame and pose before every
    :meth:`step`, and :meth:`bumped` after a forward move that collided.
    """

    needs_features = False
    needs_views = True

    def __init__(
        self, perception, seed: int = 0, sample: bool = False, affinity=None, colours=None
    ):
        """A navigator seeing through ``perception``.

        ``perception``: a :class:`CnnPerception` or a :class:`TruePerception`; ``affinity``:
        :func:`room_affinity` of the train houses (for :data:`LURE`); ``colours``:
        :func:`eqa.rollout.rooms.room_colours` (for :data:`ROOM_LURE`).
        """
        super().__init__(seed=seed, sample=sample)
        self.perception = perception
        self.affinity = affinity
        self.colours = colours

    def start(self, tokens, first_prev=None, categories=None, relations=None, wanted=None):
        """Per episode, the object the question names (``categories``, semantic ids).

        ``relations``: per episode, whether the question asks what stands in a relation to it;
        ``wanted``: (N, R) :func:`eqa.rollout.rooms.wanted_rooms` (for :data:`ROOM_LURE`).
        """
        super().start(tokens, first_prev)
        self.wanted = wanted
        self.categories = list(categories)
        self.relations = list(relations) if relations is not None else [False] * self.n
        self.maps: dict[int, _Map] = {}  # by episode, from its first observation
        self.pose: dict[int, tuple[float, float, int]] = {}

    def observe(self, idx, frames: list, poses: list) -> None:
        """Map the frames episodes ``idx`` see from ``poses`` ([x, y, heading])."""
        cats = [self.categories[i] for i in idx]
        depth, mask, floor, labels, weak = self.perception(frames, cats)
        h, w = depth.shape[1:]
        right, up = _rays(h, w)
        rooms = rooms_on() and self.colours is not None and self.wanted is not None
        for k, i in enumerate(idx):
            x, y, hd = poses[k]
            if i not in self.maps:
                self.maps[i] = _Map(origin=(float(x), float(y)), heading=int(hd))
            self.pose[i] = (float(x), float(y), int(hd))
            m = self.maps[i]
            m.seen += 1
            unsure = weak[k] if FALLBACK_AFTER and weak is not None else None
            self._integrate(m, depth[k], mask[k], floor[k], right, up, x, y, hd, unsure)
            if BEST_VIEW or VERIFY_PIXELS:
                m.now = int(mask[k].sum())
            if BEST_VIEW:
                if m.now >= self.perception.min_pixels and (m.best is None or m.now > m.best[0]):
                    m.best = (m.now, float(x), float(y), int(hd))
            if APPROACH_DEPTH or GOAL_SWEEP:
                m.view = self._sighting(depth[k], mask[k], right, hd)
            if RELATE_FACE and self.relations[i]:
                self._others(m, self.categories[i], depth[k], labels[k], right, x, y, hd)
            if LURE and self.affinity is not None and self.categories[i] >= 0:
                self._lure(
                    m, self.affinity[self.categories[i]], depth[k], labels[k], right, x, y, hd
                )
            if rooms:
                s = frames[k].rgb.shape[0] // h
                rgb = frames[k].rgb[s // 2 :: s, s // 2 :: s][:h, :w]
                score = floor_room_scores(rgb, floor[k], self.colours, self.wanted[i])
                self._room(m, score, depth[k], floor[k], right, x, y, hd)

    def room_here(self, i: int) -> float:
        """How much episode ``i``'s floor within ROOM_RADIUS looks like a room it wants.

        The mean wanted-room score of the floor pixels mapped there, as a share of the best
        score its question allows (1: a room of the likeliest type); NaN where no floor is
        mapped there or the room knobs are off.
        """
        m, (x, y, _) = self.maps[i], self.pose[i]
        best = float(np.max(self.wanted[i])) if self.wanted is not None else 0.0
        if m.room is None or m.room_n is None or best <= 0:
            return float("nan")
        ai, aj = (int(v) for v in m.cell(x, y))
        if not m.inside(ai, aj):
            return float("nan")
        r = int(round(ROOM_RADIUS / CELL))
        near = (slice(max(0, ai - r), ai + r + 1), slice(max(0, aj - r), aj + r + 1))
        n = float(m.room_n[near].sum())
        return float(m.room[near].sum()) / n / best if n > 0 else float("nan")

    def bumped(self, i: int) -> None:
        """Episode ``i``'s last forward move collided: the cell ahead is an obstacle."""
        m, (x, y, hd) = self.maps[i], self.pose[i]
        yaw = hd * 2 * math.pi / N_HEADINGS
        c, s = math.cos(yaw), math.sin(yaw)
        # Something lies within the body's radius of the move: mark a short wall across it.
        ahead = AGENT.forward_step + AGENT.radius - CELL
        side = np.linspace(-AGENT.radius, AGENT.radius, 4)
        ci, cj = m.cell(x + ahead * c + side * s, y + ahead * s - side * c)
        m.bumps[ci, cj] = True
        if m.target.sum() >= self.perception.min_pixels:
            m.stuck += 1

    @staticmethod
    def _integrate(m: _Map, depth, mask, floor, right, up, x, y, hd, weak=None) -> None:
        yaw = hd * 2 * math.pi / N_HEADINGS
        c, s = math.cos(yaw), math.sin(yaw)
        z = np.where(np.isfinite(depth), depth, np.inf).astype(np.float64)
        height = AGENT.camera_height + z * up
        planar = z * np.sqrt(1.0 + right**2)
        near = planar < MAX_RANGE
        body = near & (height > BODY[0]) & (height < BODY[1]) & ~floor
        if EDGE_JUMP:
            finite = np.where(np.isfinite(z), z, 2 * MAX_RANGE)
            lo = ndimage.minimum_filter(finite, size=3, mode="nearest")
            hi = ndimage.maximum_filter(finite, size=3, mode="nearest")
            body &= hi - lo <= EDGE_JUMP * lo
        # Free space: each column's ray up to its nearest body-height pixels (the HIT_PIXELS-th
        # nearest, so that one wrong depth does not close a column), or the range.
        hit = np.partition(np.where(body, planar, np.inf), HIT_PIXELS - 1, axis=0)[HIT_PIXELS - 1]
        cols = np.arange(depth.shape[1])
        if FLOOR_CONTACT:
            contact, low = _contact(floor, up[:, 0], right[0])
            hit = np.minimum(hit, contact)
            on = np.isfinite(contact) & mask[low, cols]
            fix = mask & on[None, :]  # target pixels of columns where the target meets the floor
            z = np.where(fix, contact[None, :] / np.sqrt(1.0 + right**2), z)
            planar = z * np.sqrt(1.0 + right**2)
            near = planar < MAX_RANGE
        reach = np.minimum(hit, MAX_RANGE)
        steps = np.arange(0.0, MAX_RANGE, CELL / 2)
        ok = steps[None, :] < reach[:, None] - CELL
        col_right = right[0, cols]
        norm = np.sqrt(1.0 + col_right**2)
        dxs = (c + col_right * s) / norm
        dys = (s - col_right * c) / norm
        fx = (x + steps[None, :] * dxs[:, None])[ok]
        fy = (y + steps[None, :] * dys[:, None])[ok]
        i, j = m.cell(fx, fy)
        m.add(m.free, i, j)
        if LOOK_RANGE:
            if m.looked is None:
                m.looked = np.zeros((MAP_CELLS, MAP_CELLS), bool)
            close = np.broadcast_to(steps[None, :] < LOOK_RANGE, ok.shape)[ok]
            ci, cj = i[close], j[close]
            inside = m.inside(ci, cj)
            m.looked[ci[inside], cj[inside]] = True
        # Obstacles: where each column's ray ends (a laser scan at body height); a pixel-wise
        # obstacle map smears a noisy depth's errors into a band that closes every frontier.
        wall = np.isfinite(hit) & (hit < MAX_RANGE)
        i, j = m.cell(x + hit[wall] * dxs[wall], y + hit[wall] * dys[wall])
        m.add(m.occupied, i, j, 3.0)
        tgt = mask & near
        m.add(m.target, *m.landing(x, y, c, s, z[tgt], right[tgt]))
        if weak is not None and weak.any():
            if m.weak is None:
                m.weak = np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
            unsure = weak & near
            m.add(m.weak, *m.landing(x, y, c, s, z[unsure], right[unsure]))
        ai, aj = m.cell(np.array([x]), np.array([y]))
        m.add(m.free, ai, aj, 5.0)
        if m.looked is not None and m.inside(ai, aj).all():
            r = int(round(FRONTIER_MIN / CELL))  # where it stands was searched
            a, b = int(ai[0]), int(aj[0])
            m.looked[max(0, a - r) : a + r + 1, max(0, b - r) : b + r + 1] = True

    def _sighting(self, depth, mask, right, hd) -> tuple[float, float] | None:
        """Median horizontal distance (m) and mean bearing of a frame's target pixels, if any."""
        seen = sighting(mask, depth, self.perception.min_pixels, right)
        if seen is None:
            return None
        offset, planar = seen
        return planar, hd * 2 * math.pi / N_HEADINGS + offset

    @staticmethod
    def _others(m: _Map, category: int, depth, cats, right, x, y, hd) -> None:
        """Map where this frame shows objects of other categories than the question's."""
        show = (cats >= FIRST_OBJECT) & (cats != category) & np.isfinite(depth)
        show &= depth < MAX_RANGE
        if not show.any():
            return
        if m.others is None:
            m.others = np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
        yaw = hd * 2 * math.pi / N_HEADINGS
        c, s = math.cos(yaw), math.sin(yaw)
        m.add(m.others, *m.landing(x, y, c, s, depth[show].astype(np.float64), right[show]))

    @staticmethod
    def _lure(m: _Map, affinity, depth, cats, right, x, y, hd) -> None:
        """Map where this frame shows categories that share rooms with the target."""
        counts = np.bincount(cats.ravel(), minlength=len(affinity))
        weight = np.where(counts >= LURE_PIXELS, affinity, 0.0)
        weight[:FIRST_OBJECT] = 0.0
        w = weight[cats]
        show = (w > 0) & np.isfinite(depth) & (depth < MAX_RANGE)
        if not show.any():
            return
        yaw = hd * 2 * math.pi / N_HEADINGS
        c, s = math.cos(yaw), math.sin(yaw)
        i, j = m.landing(x, y, c, s, depth[show].astype(np.float64), right[show])
        ok = m.inside(i, j)
        if m.lure is None:
            m.lure = np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
        np.maximum.at(m.lure, (i[ok], j[ok]), w[show][ok].astype(np.float32))

    @staticmethod
    def _room(m: _Map, score, depth, floor, right, x, y, hd) -> None:
        """Map this frame's floor pixels' scores of lying in a wanted room (ROOM_LURE)."""
        show = floor & np.isfinite(depth) & (depth < MAX_RANGE)
        if not show.any():
            return
        if m.room is None or m.room_n is None:
            m.room = np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
            m.room_n = np.zeros((MAP_CELLS, MAP_CELLS), np.float32)
        yaw = hd * 2 * math.pi / N_HEADINGS
        c, s = math.cos(yaw), math.sin(yaw)
        i, j = m.landing(x, y, c, s, depth[show].astype(np.float64), right[show])
        ok = m.inside(i, j)
        np.add.at(m.room, (i[ok], j[ok]), score[show][ok].astype(np.float32))
        np.add.at(m.room_n, (i[ok], j[ok]), 1.0)

    def _act(self, idx, feats, forced):
        if forced is not None:
            return forced
        return [self._decide(i) for i in idx]

    # -- planning --------------------------------------------------------------------------------

    def _decide(self, i: int) -> int:
        step = self._plan(i)
        m = self.maps[i]
        if not BEST_VIEW or m.best is None:
            return step
        if not m.returning and m.now >= BEST_VIEW * m.best[0]:
            return step  # this view is about as good as the best one
        left = m.actions_left
        must = m.returning or step == STOP
        if must or left <= RETURN_CHECK:
            back = self._back(i, left, must)
            if back is not None:
                return back
        return step

    def _back(self, i: int, left: int, must: bool) -> int | None:
        """A step back to the best view (BEST_VIEW), or None where it need not or cannot go.

        Where ``must`` it goes if it can arrive in the ``left`` actions; else only once the
        turn to set off, the walk and the turn to that heading take nearly all of them. Within
        a step of the best pose it turns to that heading and stops.
        """
        m, (x, y, hd) = self.maps[i], self.pose[i]
        assert m.best is not None
        _, bx, by, bh = m.best
        heading = bh * 2 * math.pi / N_HEADINGS
        if math.hypot(bx - x, by - y) < AGENT.forward_step:  # there: end on that view
            m.returning = True
            return self._face(heading, hd)  # STOP once facing it
        local = _local_at(m, x, y, hd)
        bi, bj = (int(v) for v in m.cell(bx, by))
        win = local.win
        if not (win[0].start <= bi < win[0].stop and win[1].start <= bj < win[1].stop):
            return None
        bi, bj = bi - win[0].start, bj - win[1].start
        local.blocked[bi, bj] = False  # it stood there
        walk = local.field_from()[bi, bj] * CELL / AGENT.forward_step
        if not np.isfinite(walk) or walk + 1 > left:
            m.returning = False
            return None  # it cannot arrive in time: the planner's move
        way = math.atan2(by - y, bx - x)
        turns = (abs(_off_heading(way, hd)) + abs(_off_heading(way, bh))) * ACTIONS_PER_RAD
        if not must and turns + walk + 2 < left:
            return None  # time enough yet
        goal = np.zeros_like(local.blocked)
        goal[bi, bj] = True
        step = local.toward(goal)
        m.returning = step is not None
        return step

    def _plan(self, i: int) -> int:
        m, (x, y, hd) = self.maps[i], self.pose[i]
        local = _local_at(m, x, y, hd)
        win, ai, aj, blocked, known = local.win, local.ai, local.aj, local.blocked, local.known
        free, target = m.free[win], m.target[win]
        if m.veto is not None:
            target = np.where(m.veto[win], 0.0, target)
        sure = target.sum() >= self.perception.min_pixels
        late = FALLBACK_AFTER and m.seen > FALLBACK_AFTER
        if late and m.weak is not None and not sure:
            target = m.weak[win]  # nothing sure found in time: the best guess
        if ROOM_BOOST and m.weak is not None and m.room is not None and m.room_n is not None:
            boost = _room_at_least(m.room[win], m.room_n[win], ROOM_BOOST)
            target = np.where(boost, np.maximum(target, m.weak[win]), target)
        if ROOM_GATE and m.room is not None and m.room_n is not None:
            target = target * _room_allows(m.room[win], m.room_n[win])
        tgt = target > 0
        if target.sum() >= self.perception.min_pixels:
            radius = PREP_STOP_RADIUS if PREP_STOP_RADIUS and self.relations[i] else STOP_RADIUS
            r = int(round(radius / CELL))
            goal = ndimage.binary_dilation(_core(target, CORE_SHARE), iterations=r) & ~blocked
            ti, tj = np.nonzero(tgt)
            near = np.hypot(ti - ai, tj - aj).min() * CELL <= STUCK_RADIUS
            if goal[ai, aj] or (near and m.stuck >= STUCK_BUMPS) or m.approached:
                if APPROACH_DEPTH:
                    step = self._approach(m, local)
                    if step is not None:
                        return step
                    if m.view is not None:
                        return self._face(m.view[1], hd)
                wts = target[ti, tj]
                ci, cj = np.average(ti, weights=wts), np.average(tj, weights=wts)
                if RELATE_FACE and self.relations[i] and m.others is not None:
                    ci, cj = _between(ci, cj, tgt, m.others[win])
                cx, cy = local.centre(ci, cj)
                step = self._face(math.atan2(cy - y, cx - x), hd)
                if GOAL_SWEEP and sure:
                    look = self._sweep(m, hd, step)
                    if look is not None:
                        return look
                if not (step == STOP and sure and self._false_target(m, win, tgt)):
                    return step
                tgt = np.zeros_like(tgt)  # found false: explore on
            elif goal.any():
                step = local.toward(goal)
                if step is not None:
                    return step
        if GIVE_UP_AFTER and m.seen > GIVE_UP_AFTER and self._room_done(i):
            return STOP  # searched long enough: answer from here
        unexplored = ndimage.binary_dilation(~known)
        if LOOK_RANGE and m.looked is not None and m.seen > LOOK_AFTER:
            unexplored |= ~m.looked[win] & self._room_ok(m, win, i)  # seen only from afar
        frontier = ~blocked & (free > 0) & ~tgt & unexplored
        if not frontier.any():
            return STOP
        return self._explore(local, frontier)

    def _sweep(self, m: _Map, hd: int, step: int) -> int | None:
        """At the goal (GOAL_SWEEP): the turn that looks for the object there.

        STOP once it is centred or a whole turn found nothing; None where the agent acts as
        before (``step``, the turn or stop that faces the mapped centre).
        """
        if m.sweep < 0:
            if step != STOP or m.view is not None:
                return None  # not yet facing the mapped centre, or the object is in view
            if m.actions_left <= N_HEADINGS:
                return None  # no time for a whole turn: stop here
            m.sweep = 0
        if m.view is not None:  # in view: centre it, then stop
            turn = self._face(m.view[1], hd)
            if turn == STOP or m.turned not in (0, turn):
                return STOP
            m.turned = turn
            return turn
        if m.turned or m.sweep >= N_HEADINGS:
            return STOP  # lost it while centring, or a whole turn and nothing
        m.sweep += 1
        return TURN_LEFT

    def _false_target(self, m: _Map, win, tgt: np.ndarray) -> bool:
        """Whether the target ``tgt`` (cells of window ``win``) is taken for a false one.

        With VERIFY_PIXELS: the frame facing it shows too little of the category, early enough
        in the episode and not too often; its cells (grown by VERIFY_GROW) are then vetoed.
        """
        if not VERIFY_PIXELS or m.vetoes >= VERIFY_TIMES or m.seen > VERIFY_BEFORE:
            return False
        if m.now >= VERIFY_PIXELS:
            return False  # it is in view: a true detection
        if m.veto is None:
            m.veto = np.zeros_like(m.free, dtype=bool)
        grown = ndimage.binary_dilation(tgt, iterations=VERIFY_GROW) if VERIFY_GROW else tgt
        m.veto[win] |= grown
        m.vetoes += 1
        m.goal = None
        return True

    def _room_ok(self, m: _Map, win, i: int) -> np.ndarray | bool:
        """Window cells whose nearby floor looks enough like a wanted room (LOOK_ROOM)."""
        if not LOOK_ROOM:
            return True
        best = float(np.max(self.wanted[i])) if self.wanted is not None else 0.0
        if m.room is None or m.room_n is None or best <= 0:
            return False
        size = 2 * int(round(ROOM_RADIUS / CELL)) + 1
        score = ndimage.uniform_filter(m.room[win], size=size, mode="constant")
        n = ndimage.uniform_filter(m.room_n[win], size=size, mode="constant")
        return score >= LOOK_ROOM * best * np.maximum(n, 1e-9)

    def _room_done(self, i: int) -> bool:
        """Whether episode ``i`` may give up where it stands (GIVE_UP_ROOM)."""
        return not GIVE_UP_ROOM or self.room_here(i) >= GIVE_UP_ROOM

    @staticmethod
    def _approach(m: _Map, local: _Local) -> int | None:
        """A step toward the target in view while it stands farther than APPROACH_DEPTH."""
        if m.view is None or m.view[0] <= APPROACH_DEPTH or m.approached >= APPROACH_STEPS:
            return None
        diff = _off_heading(m.view[1], local.hd)
        if abs(diff) > FACE_TOLERANCE * 2:
            step = TURN_LEFT if diff > 0 else TURN_RIGHT
        else:
            yaw = local.hd * 2 * math.pi / N_HEADINGS
            reach = AGENT.forward_step + AGENT.radius
            i, j = m.cell(local.x + reach * math.cos(yaw), local.y + reach * math.sin(yaw))
            i, j = int(i) - local.win[0].start, int(j) - local.win[1].start
            inside = 0 <= i < local.blocked.shape[0] and 0 <= j < local.blocked.shape[1]
            if inside and local.blocked[i, j]:
                return None
            step = FORWARD
        m.approached += 1
        return step

    @staticmethod
    def _explore(local: _Local, frontier) -> int:
        """Head for the frontier cell that is cheapest to reach and face; keep a chosen one."""
        m = local.map
        r0, c0 = local.win[0].start, local.win[1].start
        long = LONG_AFTER and m.seen > LONG_AFTER
        fmin, turn_weight = (LONG_FRONTIER_MIN, LONG_TURN_WEIGHT) if long else (FRONTIER_MIN, 1.0)
        if m.goal is not None:
            gi, gj = m.goal[0] - r0, m.goal[1] - c0
            inside = 0 <= gi < frontier.shape[0] and 0 <= gj < frontier.shape[1]
            near = inside and frontier[max(0, gi - 2) : gi + 3, max(0, gj - 2) : gj + 3].any()
            reached = math.hypot(gi - local.ai, gj - local.aj) * CELL < fmin / 2
            if near and not reached:
                goal = np.zeros_like(frontier)
                goal[gi, gj] = True
                step = local.toward(goal)
                if step is not None:
                    return step
            m.goal = None
        dist = local.field_from()
        fi, fj = np.nonzero(frontier)
        d = dist[fi, fj]
        cx, cy = local.centre(fi, fj)
        far = np.hypot(cx - local.x, cy - local.y) >= fmin
        ok = np.isfinite(d) & (far if (far & np.isfinite(d)).any() else True)
        if not ok.any():
            return TURN_LEFT  # hemmed in on the map: look around
        turn = np.abs(_off_heading(np.arctan2(cy - local.y, cx - local.x), local.hd))
        cost = d * CELL / AGENT.forward_step + turn_weight * turn * ACTIONS_PER_RAD
        if HEADING_PRIOR:
            off = _off_heading(np.arctan2(cy - m.origin[1], cx - m.origin[0]), m.heading)
            cost += HEADING_PRIOR * np.abs(off) * ACTIONS_PER_RAD
        if FAR_WEIGHT and m.seen > FAR_AFTER:
            away = np.hypot(cx - m.origin[0], cy - m.origin[1]) / AGENT.forward_step
            cost -= FAR_WEIGHT * away
        if LURE and m.lure is not None:
            size = 2 * int(round(LURE_RADIUS / CELL)) + 1
            near = ndimage.maximum_filter(m.lure[local.win], size=size, mode="constant")
            cost -= LURE * near[fi, fj]
        if ROOM_LURE and m.room is not None and m.room_n is not None:
            mean = m.room[local.win] / np.maximum(m.room_n[local.win], 1.0)
            size = 2 * int(round(ROOM_RADIUS / CELL)) + 1
            near = ndimage.maximum_filter(mean, size=size, mode="constant")
            cost -= ROOM_LURE * near[fi, fj]
        cost[~ok] = np.inf
        k = int(np.argmin(cost))
        m.goal = (int(fi[k]) + r0, int(fj[k]) + c0)
        goal = np.zeros_like(frontier)
        goal[fi[k], fj[k]] = True
        step = local.toward(goal)
        return TURN_LEFT if step is None else step

    @staticmethod
    def _face(bearing: float, hd: int) -> int:
        diff = _off_heading(bearing, hd)
        if abs(diff) <= FACE_TOLERANCE:
            return STOP
        return TURN_LEFT if diff > 0 else TURN_RIGHT


def rooms_on() -> bool:
    """Whether any room knob (ROOM_LURE, ROOM_GATE, ROOM_BOOST) needs the floor's room map."""
    return bool(ROOM_LURE or ROOM_GATE or ROOM_BOOST)


def _room_best(room: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Per cell, the best mean floor score within ROOM_RADIUS (-1 where no floor is mapped)."""
    mean = np.where(n > 0, room / np.maximum(n, 1.0), -1.0)
    size = 2 * int(round(ROOM_RADIUS / CELL)) + 1
    return ndimage.maximum_filter(mean, size=size, mode="constant", cval=-1.0)


def _room_allows(room: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Cells whose floor within ROOM_RADIUS scores at least ROOM_GATE, or shows no floor."""
    best = _room_best(room, n)
    return (best < 0) | (best >= ROOM_GATE)


def _room_at_least(room: np.ndarray, n: np.ndarray, score: float) -> np.ndarray:
    """Cells whose floor within ROOM_RADIUS scores at least ``score`` (none where no floor)."""
    return _room_best(room, n) >= score


def _between(ci: float, cj: float, tgt: np.ndarray, others: np.ndarray) -> tuple[float, float]:
    """The midpoint of (ci, cj) and the other objects mapped within RELATE_RADIUS of ``tgt``."""
    close = ndimage.binary_dilation(tgt, iterations=int(round(RELATE_RADIUS / CELL)))
    close &= (others > 0) & ~tgt
    if not close.any():
        return ci, cj
    oi, oj = np.nonzero(close)
    w = others[oi, oj]
    return 0.5 * (ci + np.average(oi, weights=w)), 0.5 * (cj + np.average(oj, weights=w))


_NEIGHBOURS = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]


@dataclass
class _Local:
    """The part of an episode's map around what it has seen, where planning happens."""

    map: _Map
    win: tuple[slice, slice]
    x: float
    y: float
    hd: int
    ai: int  # the agent's cell in the window
    aj: int
    blocked: np.ndarray
    known: np.ndarray
    _graph: csr_matrix | None = None
    _field: np.ndarray | None = None  # Dijkstra from the agent, flat, and its predecessors
    _pred: np.ndarray | None = None

    def centre(self, i, j) -> tuple[float, float]:
        """World position of window cell (i, j)."""
        return self.map.centre(np.asarray(i) + self.win[0].start, np.asarray(j) + self.win[1].start)

    def graph(self) -> csr_matrix:
        """8-connected graph over the unblocked cells; entering an unknown cell costs more."""
        if self._graph is None:
            h, w = self.blocked.shape
            # Edges listed node by node (row-major), so the CSR arrays need no sorting.
            free = np.pad(~self.blocked, 1, constant_values=False)
            cost = np.pad(np.where(self.known, 1.0, UNKNOWN_COST), 1)
            ok = np.empty((h, w, len(_NEIGHBOURS)), bool)
            val = np.empty((h, w, len(_NEIGHBOURS)))
            for k, (di, dj) in enumerate(_NEIGHBOURS):
                ok[:, :, k] = free[1 + di : 1 + di + h, 1 + dj : 1 + dj + w]
                val[:, :, k] = cost[1 + di : 1 + di + h, 1 + dj : 1 + dj + w] * math.hypot(di, dj)
            ok &= ~self.blocked[:, :, None]
            offsets = np.array([di * w + dj for di, dj in _NEIGHBOURS])
            cols = (np.arange(h * w).reshape(h, w, 1) + offsets)[ok]
            indptr = np.concatenate([[0], np.cumsum(ok.sum(2).ravel())])
            self._graph = csr_matrix((val[ok], cols, indptr), shape=(h * w, h * w))
        return self._graph

    def field_from(self) -> np.ndarray:
        """Path lengths (cells) from the agent to every window cell."""
        if self._field is None:
            src = self.ai * self.blocked.shape[1] + self.aj
            self._field, self._pred = dijkstra(self.graph(), indices=src, return_predecessors=True)
        return self._field.reshape(self.blocked.shape)

    def toward(self, goal: np.ndarray) -> int | None:
        """The action that follows the shortest path to ``goal``; None if it is unreachable."""
        dist = np.where(goal, self.field_from(), np.inf)
        k = int(np.argmin(dist))
        if not np.isfinite(dist.flat[k]):
            return None
        # The path back from the nearest goal cell; the agent heads for the farthest of its
        # first few cells in a clear straight line (heading for a far cell would cut the corners
        # of what the path avoids).
        pred, cells = self._pred, [k]
        assert pred is not None  # field_from made it
        while pred[cells[-1]] >= 0:
            cells.append(int(pred[cells[-1]]))
        w = self.blocked.shape[1]
        path = [divmod(c, w) for c in cells[::-1][: LOOKAHEAD + 1]]
        li, lj = self.ai, self.aj
        if len(path) == 1:
            return None
        pi, pj = path[1]
        for ci, cj in path[:1:-1]:
            n = max(abs(ci - li), abs(cj - lj)) * 2
            ri = np.rint(np.linspace(li, ci, n + 1)).astype(int)
            rj = np.rint(np.linspace(lj, cj, n + 1)).astype(int)
            if not self.blocked[ri, rj].any():
                pi, pj = ci, cj
                break
        bearing = math.atan2(pi - li, pj - lj)
        diff = _off_heading(bearing, self.hd)
        if abs(diff) <= FACE_TOLERANCE * 2:
            return FORWARD
        return TURN_LEFT if diff > 0 else TURN_RIGHT


def _local_at(m: _Map, x: float, y: float, hd: int) -> _Local:
    """The planning window of map ``m`` for an agent at (x, y) facing heading ``hd``.

    Cells more occupied than free, or bumped into, grown by INFLATE, are blocked (the agent's
    own cell never is); known cells are those seen free or occupied.
    """
    ai, aj = m.cell(x, y)
    win = m.window((int(ai), int(aj)), WINDOW_PAD)
    free, occ = m.free[win], m.occupied[win]
    ai, aj = int(ai) - win[0].start, int(aj) - win[1].start
    blocked = ndimage.binary_dilation((occ > free) | m.bumps[win], iterations=INFLATE)
    blocked[ai, aj] = False
    return _Local(m, win, x, y, hd, ai, aj, blocked, (free > 0) | (occ > 0))


def room_affinity(houses: Iterable[House]) -> np.ndarray:
    """(K, K) over semantic ids: [t, c] = the share of rooms holding a ``c`` that hold a ``t``."""
    k = len(SEMANTIC_NAMES)
    both, holding = np.zeros((k, k)), np.zeros(k)
    for house in houses:
        held = {r.id: np.zeros(k, bool) for r in house.rooms}
        for o in house.objects:
            held[o.room][SEMANTIC_ID[o.category]] = True
        for h in held.values():
            holding += h
            both += np.outer(h, h)
    return both / np.maximum(holding, 1.0)[None, :]


def category_ids(programs: list[list[dict]]) -> list[int]:
    """Semantic ids of the categories the questions name (-1 where none)."""
    out = []
    for p in programs:
        c = question_category(p)
        out.append(SEMANTIC_ID[c] if c in SEMANTIC_ID else -1)
    return out


__all__ = [
    "MODULAR_ROWS",
    "CnnPerception",
    "ModularAgent",
    "SEMANTIC_NAMES",
    "TruePerception",
    "category_ids",
    "question_category",
    "question_relation",
    "room_affinity",
]
