"""cobra_sim: the discrete ring.

interface  Ring: what both engines implement; measured_row, the trajectory.csv row both write.
ring       DiscreteRing, on PyBullet; bodies (its construction), ring_contact (its contact
           step by step), render (its pictures).
twin       TwinRing, engine-free (CVODES).
run        simulate_discrete, make_ring, scenario_shape: whole runs on the scenario's engine.
contact    what both share: the contact law's window, the common start, lift-off.
power      the ground's power on the twin and on the patch model.
"""
