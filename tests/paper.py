"""The paper scenario's numbers the tests compare against (scenarios/paper_*.toml)."""

import math

P0 = 1.6  # perimeter (m)
MASS = 6.0  # kg
G = 9.81  # m/s²
R_CIRCLE = P0 / (2 * math.pi)  # radius of the circle of perimeter P0 (m)
