"""Candidate (a): the contact as a Winkler / Kelvin–Voigt bed, smeared from the element lattice.

Per unit length along the ring's bottom: k' = k/Δs, c' = c/Δs, with Δs the element spacing at the
bottom.  The elements sit at equal hub angles Δβ = 2π/N, so at the end of the b axis
(r = b, r' = 0) Δs = b Δβ = 2π b / N (6.3 mm at b = 0.15 m; the notes' P/N = 10.7 mm is the
mean spacing along the perimeter, not the spacing in the patch).  Material passes the lowest
point at u = b φ̇ (G frame).  Sphere centres lie on the ellipse, height above the lowest centre
x² sinθ /(2 R_e), R_e = a²/b; the sphere's lowest point is r_s straight below its centre, so the
penetration profile is d(x) = δ − x²/(2R), R = R_e / sin θ, ḋ = u x / R (x forward).
Pressure p = max(s(d, w)(k' d + c' ḋ), 0), s the law's cubic smoothing.  The sink δ solves
∫p dx = W (W the normal load); e = ∫p x dx / W is the forward offset of the centre of pressure.
Element-phase average of the discrete sum = this integral at the same δ (Σ_j f((j+ξ)Δs)
averaged over ξ is (1/Δs)∫f), so the smear is the phase average up to the δ nonlinearity.
"""
import casadi as ca
import numpy as np

NQ = 201
NEWTON = 12


def _smooth(d, w):
    z = ca.fmin(ca.fmax(d / w, 0), 1)
    return z * z * (3 - 2 * z)


def bed_function():
    W, R, u, kp, cp, w = (ca.SX.sym(n) for n in ("W", "R", "u", "kp", "cp", "w"))
    xi = np.linspace(-1.0, 1.0, NQ)
    wq = np.full(NQ, xi[1] - xi[0]); wq[0] *= 0.5; wq[-1] *= 0.5

    def load(delta):
        X = ca.sqrt(2 * R * delta)
        x = X * ca.DM(xi)
        d = delta - x * x / (2 * R)
        p = ca.fmax(_smooth(d, w) * (kp * d + cp * u * x / R), 0)
        return X * ca.dot(ca.DM(wq), p), X * ca.dot(ca.DM(wq), p * x)

    # start above the root (no damping, linear law plus w): W(δ) increasing and convex there
    delta = (3 * W / (4 * kp * ca.sqrt(2 * R))) ** (2.0 / 3.0) + w
    dd = ca.SX.sym("dd")
    Lf = ca.Function("L", [dd, W, R, u, kp, cp, w], [load(dd)[0]])
    dLf = Lf.jacobian() if False else None
    for _ in range(NEWTON):
        Wd, _m = load(delta)
        g = ca.jacobian(Wd, delta) if False else None
        # derivative by a symbolic copy
        dsym = ca.SX.sym("ds")
        Wsym = load(dsym)[0]
        dW = ca.substitute(ca.jacobian(Wsym, dsym), dsym, delta)
        delta = ca.fmax(delta - (Wd - W) / dW, 1e-9)
    Wd, Md = load(delta)
    e = Md / ca.fmax(Wd, 1e-9)
    return ca.Function("bed", [W, R, u, kp, cp, w], [delta, e, Wd], ["W", "R", "u", "kp", "cp", "w"], ["delta", "e", "W_check"])


_BED = None


def bed():
    global _BED
    if _BED is None:
        _BED = bed_function()
    return _BED
