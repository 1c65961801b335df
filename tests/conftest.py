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
