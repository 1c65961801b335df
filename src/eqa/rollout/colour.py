"""Colour questions answered from the object's own pixels (``eqa eval nav --colour-answerer``).

A colour question ("what color is the sofa?", "... in the bedroom?") asks for the colour of an
object the agent may have in view. The paper's VQA answers it from the CNN's features of the
last 5 frames; this answerer reads the colour off the pixels that the modular navigator's
perception network (:class:`~eqa.rollout.modular.CnnPerception`, the agent's own camera) gives
the question's category in those frames, at the weak target's probability
(:data:`~eqa.rollout.modular.FALLBACK_CONFIDENCE`). Their RGB values are binned
(:data:`LEVELS` a channel) and a multinomial logistic regression on the square roots of the
bins' shares names the colour (:class:`ColourReader`). Where the frames hold fewer than
:data:`MIN_PIXELS` such pixels (a frame repeated among the 5 counts again, as it does for
the VQA), it reads every :data:`WAY_STRIDE`-th frame of the agent's whole way instead, back
from the last (its memory of what its camera showed; docs/NAVIGATION.md item 16), and where
those hold too few as well, the VQA's answer stands. For a colour-room question ("... in the
bedroom?") the mask holds every object of the category in view, whichever room it stands in.

The regression is fit (:func:`fit_object_colours`) on the expert's last views of the colour
questions of the first :data:`FIT_HOUSES` train houses, each of the last 10 frames alone and the
last 5 together, on the target object's own pixels from the simulator's instance render
(training data, as the room colours of :mod:`eqa.rollout.rooms`); nothing from the simulator
is read at answer time. It is cached in the dataset's ``cache/`` (:func:`object_colours`).
Val, docs/NAVIGATION.md items 13 and 16: Modular-CNN 54.1 / 46.9 / 36.4 -> 63.0 / 56.7 / 41.6%
at T-10 / T-30 / T-50 from the answer frames, 68.5 / 59.7 / 43.0% with the way (val houses 0-26,
the paper's VQA for the other questions).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from eqa.data.format import DatasetRecord, house_path
from eqa.fileio import cached_arrays
from eqa.house.catalog import COLORS
from eqa.house.mesh import house_mesh
from eqa.house.model import load_house
from eqa.models.cnn import OUTPUT_STRIDE
from eqa.rollout.rooms import colour_bins
from eqa.sim.render import Renderer, render_poses

COLOUR_TYPES = ("color", "color_room")  # the question types it answers
NAMES = tuple(sorted(COLORS))  # the colours, in the regression's output order
LEVELS = 8  # RGB bins a channel (LEVELS^3 features)
MIN_PIXELS = 12  # masked pixels (perception's resolution) over the 5 frames to answer from
WAY_STRIDE = 2  # where the answer frames hold fewer, every 2nd pose of the way, back from the last
FIT_HOUSES = 150  # train houses whose colour questions it is fit on
FIT_POSES = 10  # the expert path's last poses, each a view alone (and the last 5 together)
FIT_STEPS = 600  # full-batch Adam steps
FIT_LR, FIT_DECAY = 0.05, 1e-4
COLOURS_FILE = "object_colours_{size}.npz"  # per render size


def histogram(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(LEVELS^3,) counts of the masked pixels' colours.

    ``rgb`` (N, H, W, 3) uint8 frames; ``mask`` (N, H / OUTPUT_STRIDE, W / OUTPUT_STRIDE), the
    resolution perception predicts at (each mask pixel reads the frame pixel at its centre).
    """
    k = OUTPUT_STRIDE
    small = rgb[:, k // 2 :: k, k // 2 :: k]
    if small.shape[:3] != mask.shape:
        raise ValueError(f"mask {mask.shape} does not match frames {rgb.shape} at stride {k}")
    return np.bincount(colour_bins(small[mask], LEVELS), minlength=LEVELS**3).astype(np.float32)


def features(hists: np.ndarray) -> torch.Tensor:
    """Histograms (N, B) -> the square roots of their shares (N, B)."""
    h = torch.as_tensor(np.asarray(hists, np.float32))
    return (h / h.sum(1, keepdim=True).clamp(min=1.0)).sqrt()


class ColourReader:
    """The fit regression: a colour histogram -> log-probabilities over :data:`NAMES`."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray):
        """``weight`` (len(NAMES), LEVELS^3), ``bias`` (len(NAMES),)."""
        if weight.shape != (len(NAMES), LEVELS**3) or bias.shape != (len(NAMES),):
            raise ValueError(f"colour reader of shape {weight.shape}, {bias.shape}")
        self.weight, self.bias = weight.astype(np.float32), bias.astype(np.float32)

    def log_probs(self, hists: np.ndarray) -> np.ndarray:
        """(N, len(NAMES)) log-probabilities of each histogram's colour."""
        z = features(hists).numpy() @ self.weight.T + self.bias
        return z - np.logaddexp.reduce(z, axis=1, keepdims=True)

    def answer_scores(self, hist: np.ndarray, answers: dict[str, int], n: int) -> np.ndarray:
        """(n,) scores over the answer vocabulary, ``answers`` (name -> index).

        The colours get their log-probabilities, every other answer far less (so that ranks
        count the colours first).
        """
        out = np.full(n, -1e4, np.float32)
        for name, lp in zip(NAMES, self.log_probs(hist[None])[0], strict=True):
            out[answers[name]] = lp
        return out


def fit_object_colours(data_dir, dataset: DatasetRecord, size: int) -> ColourReader:
    """:class:`ColourReader` fit on the train colour questions' expert views at ``size`` px."""
    hists, labels = [], []
    k = OUTPUT_STRIDE
    with Renderer(size) as r:
        for hid in sorted(dataset["splits"]["train"])[:FIT_HOUSES]:
            qs = [q for q in dataset["questions"].get(hid, []) if q["type"] in COLOUR_TYPES]
            if not qs:
                continue
            r.load(house_mesh(load_house(house_path(data_dir, dataset, hid))))
            for q in qs:
                obj = q["target"]["object"]
                if obj is None:
                    continue
                poses = q["expert"]["poses"][-FIT_POSES:]
                views = render_poses(r, poses, semantic=True, depth=False)
                rgb = np.stack([v.rgb for v in views])
                inst = np.stack([v.instance[k // 2 :: k, k // 2 :: k] for v in views])
                mask = np.equal(inst, obj + 1)
                per = [histogram(rgb[i : i + 1], mask[i : i + 1]) for i in range(len(views))]
                for h in [*per, np.sum(per[-5:], axis=0)]:
                    if h.sum() >= MIN_PIXELS:
                        hists.append(h)
                        labels.append(NAMES.index(q["answer"]))
    if not hists:
        raise ValueError(
            "no train colour question shows its object in the expert's last views: the "
            "dataset has no colour questions to fit the colour reader on"
        )
    x, y = features(np.stack(hists)), torch.tensor(labels)
    gen = torch.Generator().manual_seed(0)  # its own generator: the global one is not touched
    weight = (torch.randn((len(NAMES), x.shape[1]), generator=gen) * 0.01).requires_grad_()
    bias = torch.zeros(len(NAMES), requires_grad=True)
    opt = torch.optim.Adam([weight, bias], lr=FIT_LR, weight_decay=FIT_DECAY)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the same sums whichever process fits it
    try:
        for _ in range(FIT_STEPS):
            opt.zero_grad()
            torch.nn.functional.cross_entropy(F.linear(x, weight, bias), y).backward()
            opt.step()
    finally:
        torch.set_num_threads(threads)
    return ColourReader(weight.detach().numpy(), bias.detach().numpy())


def cache_key(dataset: DatasetRecord, size: int) -> str:
    """What the colour answers depend on, as the cache's (and a resumed table's) key.

    :func:`fit_object_colours`'s inputs and recipe, and the answering rule (:data:`MIN_PIXELS`,
    :data:`WAY_STRIDE`): a change of the rule refits the reader too, to the same weights.
    """
    return json.dumps(
        {
            "dataset": dataset["fingerprint"],
            "size": size,
            "stride": OUTPUT_STRIDE,
            "names": NAMES,
            "levels": LEVELS,
            "min_pixels": MIN_PIXELS,
            "way_stride": WAY_STRIDE,
            "fit": [FIT_HOUSES, FIT_POSES, FIT_STEPS, FIT_LR, FIT_DECAY, "sqrt", "randn 0.01"],
        },
        sort_keys=True,
    )


def object_colours(data_dir, dataset: DatasetRecord, size: int) -> ColourReader:
    """:func:`fit_object_colours` of the dataset, cached in its ``cache/`` (made on first use)."""
    path = Path(data_dir) / "cache" / COLOURS_FILE.format(size=size)
    key = cache_key(dataset, size)

    def fit() -> dict[str, np.ndarray]:
        r = fit_object_colours(data_dir, dataset, size)
        return {"weight": r.weight, "bias": r.bias}

    got = cached_arrays(path, key, fit)
    return ColourReader(got["weight"], got["bias"])


__all__ = [
    "COLOUR_TYPES",
    "ColourReader",
    "cache_key",
    "features",
    "fit_object_colours",
    "histogram",
    "object_colours",
]
