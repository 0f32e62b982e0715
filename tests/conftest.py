import numpy as np
import pytest

from cobra_casadi.model import load_model


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
