"""cobra_sim: the discrete ring, on PyBullet (ring) and engine-free (twin), and what both share
(contact)."""
