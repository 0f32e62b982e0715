"""Per-element view of the twin at recorded states: for each of the 2W+1 window slots, the lowest
sphere point (C), its material velocity (C), the force (C).  Built from the project's own
_Ring and contact_law (cobra_derivation.discrete), so it is the twin's equations."""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from cobra_derivation import discrete as D


def slot_function(W):
    x, shape = ca.SX.sym("x", 12), ca.SX.sym("shape", 2)
    params, disc = ca.SX.sym("params", 4), ca.SX.sym("discrete", 8)
    semi = MODEL.sx("semi_axis_a")
    ring = D._Ring(x, shape[0], shape[1], params, disc, lambda b, P: semi(b, P), D._radius_functions())
    P, V, Fo = [], [], []
    for j in range(-W, W + 1):
        p, v = ring.slot(j)
        P.append(p); V.append(v); Fo.append(D._element_force(p, v, ring.law))
    return ca.Function("slots", [x, shape, params, disc], [ca.horzcat(*P), ca.horzcat(*V), ca.horzcat(*Fo), ring.p])


def element_record(case, stride=1):
    tw = run_twin(case)
    scn = scenario(case)
    from cobra_sim.contact import discrete_vector
    W = int(tw["window"])
    f = slot_function(W)
    idx = np.arange(0, tw["t"].size, stride)
    params, disc = np.array(scn.params()), np.array(discrete_vector(scn))
    P = np.zeros((idx.size, 3, 2 * W + 1)); V = P.copy(); F = P.copy(); C = np.zeros((idx.size, 3))
    for n, k in enumerate(idx):
        p, v, fo, c = f(tw["X"][:, k], [tw["b"][k], tw["db"][k]], params, disc)
        P[n], V[n], F[n], C[n] = np.array(p), np.array(v), np.array(fo), np.array(c).ravel()
    return idx, P, V, F, C
