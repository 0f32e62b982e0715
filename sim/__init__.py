"""cobra_sim: the discrete ring, on PyBullet (ring) and engine-free (twin), what both share
(contact), and the ground's power on the twin and on the patch model (power)."""
