import math

import numpy as np
import pytest

from cobra_casadi.model import load_model

P0 = 1.6
MASS = 6.0
G = 9.81
R_CIRCLE = P0 / (2 * math.pi)


@pytest.fixture(scope="session")
def model():
    return load_model()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
