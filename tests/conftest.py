import os

import pytest
from hypothesis import settings

from eqa.data.build import build_dataset
from eqa.data.config import load_config

settings.register_profile("ci", max_examples=40, deadline=None)
settings.register_profile("dev", max_examples=15, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def tiny(tmp_path_factory):
    """The tiny dataset preset, built once per test session."""
    out = tmp_path_factory.mktemp("tiny")
    build_dataset(load_config("tiny", seed=0), out, workers=2)
    return out


@pytest.fixture(scope="session")
def tiny_run(tiny, tmp_path_factory):
    """A run folder with the tiny preset's CNN, VQA and blind models trained on ``tiny``."""
    from eqa.train.cnn import CNNConfig, train_cnn
    from eqa.train.common import make_config
    from eqa.train.vqa import VQAConfig, train_vqa

    run = tmp_path_factory.mktemp("tiny_run")
    train_cnn(make_config(CNNConfig, "tiny", "cnn"), tiny, run)
    for model in ("vqa", "blind"):
        train_vqa(make_config(VQAConfig, "tiny", "vqa", model=model), tiny, run / "cnn.pt", run)
    return run
