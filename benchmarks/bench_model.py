"""Benchmarks of the derive and simulate issues, each figure beside its baseline in one run.

1. make derive: derivation, code generation and compilation times (into a temporary folder).
2. One evaluation of the compiled tumbling right-hand side in-process, call overhead included:
   a C loop calling the generated function through its CasADi C API (loaded with ctypes), the
   CasADi ``map`` batch, and a single Python call; against the SymPy expressions lambdified
   to NumPy (one call per evaluation, and vectorised).
3. CVODES on the 4 s paper scenario (model loaded, integrator built) against
   scipy.integrate.solve_ivp (RK45, same tolerances) on the SymPy-lambdified cascade RHS.
4. A whole `cobra simulate` process on the paper scenario, figures included.
5. The patch model's 4 s paper run (`simulate(..., model="patch")`) beside the cascade model's and
   the twin's (the ring it predicts), at the scenario's rtol 1e-8 and at 1e-6 (the patch model's
   heading at 4 s moves by < 1e-4 deg between them, docs/guide/model.md); goal: at most 3x the
   cascade.
   Beside it, CVODES' share and right-hand-side count, and the floor: the same torus and
   integrator with the couple left at zero.
"""

from __future__ import annotations

import ctypes
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from cobra_build import REPO

HARNESS = r"""
#include <time.h>
typedef long long int casadi_int;
extern int tumbling_rhs(const double** arg, double** res, casadi_int* iw, double* w, int mem);
extern int tumbling_rhs_work(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
static double now(void) {
  struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec;
}
/* Calls tumbling_rhs n times on inputs that change every call; returns seconds per call. */
double loop_tumbling_rhs(long n, const double* x0, const double* y, const double* p, double* out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  tumbling_rhs_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  double w[4096]; casadi_int iw[64]; double x[8];
  const double* arg[16]; double* res[16];
  for (int k = 0; k < 8; k++) x[k] = x0[k];
  arg[0] = x; arg[1] = y; arg[2] = p; res[0] = out;
  double acc = 0, t0 = now();
  for (long i = 0; i < n; i++) {
    x[0] = x0[0] + 1e-9 * (double)(i & 1023); tumbling_rhs(arg, res, iw, w, 0); acc += out[3];
  }
  double dt = (now() - t0) / (double)n;
  out[0] += 0 * acc;
  return dt;
}
"""


def _median_time(fn, repeat=7, number=1):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def bench_derive():
    from cobra_derivation import emit

    with tempfile.TemporaryDirectory() as d:
        manifest = emit.write_sources(Path(d))
        t0 = time.perf_counter()
        emit.compile_libraries(Path(d), manifest)
        compile_s = time.perf_counter() - t0
    tm = manifest["_timing"]
    total = tm["derive_s"] + tm["codegen_s"] + compile_s
    print(
        f"make derive (clean): derivation {tm['derive_s']:.2f} s, code generation "
        f"{tm['codegen_s']:.2f} s, compilation {compile_s:.2f} s, total {total:.2f} s (goal < 60 s)"
    )
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "cobra_derivation"], cwd=REPO, check=True, capture_output=True
    )
    print(f"make derive (nothing changed): {time.perf_counter() - t0:.3f} s (goal < 2 s)")


def lambdified_tumbling():
    import sympy as sp

    from cobra_derivation import tumbling

    tm = tumbling.derive_tumbling()
    syms = list(tm.x) + list(tm.y) + list(tm.params)
    rhs = [*tm.forcing[0:3], *tm.accelerations, *tm.forcing[6:8]]
    return tm, sp.lambdify(syms, rhs, "numpy", cse=True)


def bench_rhs():
    from cobra_casadi.model import load_model

    model = load_model()
    x = np.array([1.5, 3.0, 0.1, 0.2, 0.5, 6.2, 0.0, 0.0])
    y = np.array([0.19, 0.2, 0.39, 0.01, -0.01, 0.0, 0.15, 0.05])
    p4 = np.array([6.0, 1.6, 9.81, math.radians(15)])
    out = np.zeros(8)
    with tempfile.TemporaryDirectory() as d:
        src = Path(d) / "harness.c"
        src.write_text(HARNESS)
        so = Path(d) / "libharness.so"
        library = model.libraries["cobra_model"]
        subprocess.run(
            [
                "gcc",
                "-O2",
                "-fPIC",
                "-shared",
                str(src),
                str(library),
                "-o",
                str(so),
                f"-Wl,-rpath,{library.parent}",
            ],
            check=True,
        )
        lib = ctypes.CDLL(str(so))
        lib.loop_tumbling_rhs.restype = ctypes.c_double
        dp = ctypes.POINTER(ctypes.c_double)
        args = [a.ctypes.data_as(dp) for a in (x, y, p4, out)]
        c_loop = min(lib.loop_tumbling_rhs(ctypes.c_long(2_000_000), *args) for _ in range(5))
    f = model.function("tumbling_rhs")
    n = 100_000
    F = f.map(n)
    X, Y, Pm = np.tile(x[:, None], n), np.tile(y[:, None], n), np.tile(p4[:, None], n)
    c_map = _median_time(lambda: F(X, Y, Pm), repeat=5) / n
    c_call = _median_time(lambda: f(x, y, p4), repeat=5, number=2000)
    _, f_np = lambdified_tumbling()
    np_args = list(x) + list(y) + [p4[0], p4[2], p4[3]]
    np_call = _median_time(lambda: f_np(*np_args), repeat=5, number=2000)
    cols = [np.full(n, v) for v in np_args]
    np_vec = _median_time(lambda: f_np(*cols), repeat=5) / n
    ok = "meets" if c_loop <= 1e-6 else "MISSES"
    print(
        f"tumbling RHS, compiled C, C call in a loop:    {c_loop * 1e9:8.1f} ns per evaluation "
        f"({ok} the 1 us goal)"
    )
    print(f"tumbling RHS, compiled C, casadi map batch:    {c_map * 1e9:8.1f} ns per evaluation")
    print(
        f"tumbling RHS, compiled C, one Python call:     {c_call * 1e9:8.1f} ns per call (Python "
        "and DM overhead)"
    )
    print(f"tumbling RHS, SymPy lambdified to NumPy, call: {np_call * 1e9:8.1f} ns per call")
    print(f"tumbling RHS, SymPy lambdified, vectorised:    {np_vec * 1e9:8.1f} ns per evaluation")
    print(f"  ratio lambdified call / compiled C call:     {np_call / c_loop:8.0f}x (goal >= 20x)")
    print(f"  ratio lambdified vectorised / casadi map:    {np_vec / c_map:8.1f}x")


def lambdified_cascade(mass_model="arc"):
    """The cascade RHS from SymPy alone: perimeter, its derivatives, A(b) by Newton, inertias."""
    import sympy as sp

    from cobra_derivation import posture

    a, b = posture.a, posture.b
    P = posture.perimeter_expression()
    Pa, Pb = sp.diff(P, a), sp.diff(P, b)
    Ps, Pas, Pbs = sp.symbols("P P_a P_b", positive=True)
    I1, I2, I3 = posture.inertia_expressions(mass_model, Ps, Pas, Pbs)
    I = [e.subs({Ps: P, Pas: Pa, Pbs: Pb}) for e in (I1, I2, I3)]
    dIa, dIb = [sp.diff(e, a) for e in I], [sp.diff(e, b) for e in I]
    fP = sp.lambdify((a, b), [P, Pa, Pb], "numpy", cse=True)
    fI = sp.lambdify((a, b, posture.mass), I + dIa + dIb, "numpy", cse=True)
    tm, f_tum = lambdified_tumbling()

    def semi_axis(bv, P0):
        p = P0 / math.pi
        qb, qc = 8 * bv - 6 * p, 6 * bv * bv - 6 * p * bv + p * p
        av = (-qb + math.sqrt(max(qb * qb - 24 * qc, 0))) / 12
        for _ in range(8):
            Pv, Pav, _ = fP(av, bv)
            av -= (Pv - P0) / Pav
        _, Pav, Pbv = fP(av, bv)
        return av, -Pbv / Pav

    def rhs(t, x, sig, params):
        b0, imp, step, t0, k = sig
        s = 1 / (1 + math.exp(-k * (t - t0)))
        ds = k * s * (1 - s)
        bv = b0 + imp * 4 * s * (1 - s) + step * s
        dbv = imp * 4 * ds * (1 - 2 * s) + step * ds
        m, P0, g, alpha = params
        av, dadb = semi_axis(bv, P0)
        vals = fI(av, bv, m)
        Iv = vals[0:3]
        dI = [(vals[3 + i] * dadb + vals[6 + i]) * dbv for i in range(3)]
        return f_tum(*x, *Iv, *dI, bv, dbv, m, g, alpha)

    return rhs


def bench_cvodes():
    from scipy.integrate import solve_ivp

    from cobra_casadi import Scenario
    from cobra_casadi.simulate import integrate_grid, simulate

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml")
    times = sc.output_times()
    x0 = sc.initial_state()
    simulate(sc)  # builds and caches the integrator
    t_cv = _median_time(lambda: integrate_grid(sc, times), repeat=15)
    x_cv, stats = integrate_grid(sc, times)
    t_sim = _median_time(lambda: simulate(sc), repeat=7)
    rhs = lambdified_cascade(sc.ring.mass_model)
    sig, par = sc.signal_vector(), sc.params()
    t0 = time.perf_counter()
    sol = solve_ivp(
        lambda t, x: rhs(t, x, sig, par),
        (0, sc.run.duration),
        x0,
        method="RK45",
        rtol=sc.run.rtol,
        atol=sc.run.atol,
        t_eval=times,
    )
    t_ivp = time.perf_counter() - t0
    diff = np.max(np.abs(sol.y[:6, -1] - x_cv[:6, -1]))
    ok = "meets" if t_cv <= 5e-3 else "MISSES"
    print(
        f"CVODES, paper scenario 4 s (compiled, in-process): {t_cv * 1e3:7.2f} ms ({ok} the 5 ms "
        f"goal; {stats['nsteps']} steps, {stats['nfevals']} RHS evaluations)"
    )
    print(f"simulate() incl. outputs on the 401-point grid:    {t_sim * 1e3:7.2f} ms")
    print(
        f"solve_ivp RK45 on the SymPy-lambdified cascade:    {t_ivp * 1e3:7.0f} ms ({sol.nfev} "
        "RHS evaluations)"
    )
    print(
        f"  ratio solve_ivp / CVODES:                        {t_ivp / t_cv:7.0f}x (goal >= 50x); "
        f"final states differ by {diff:.1e}"
    )


def bench_cli():
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "cobra_casadi",
                "simulate",
                str(REPO / "scenarios" / "paper_impulse.toml"),
                "--out",
                d,
            ],
            check=True,
            capture_output=True,
        )
        dt = time.perf_counter() - t0
    print(
        f"whole `cobra simulate paper_impulse.toml` process, figures included: {dt:.2f} s (goal < "
        "5 s)"
    )


def _torus_without_couple(mass_model="angle"):
    """patch_ode's own pieces with the couple left at zero: the floor of any patch couple on
    this torus (CVODES calls the same posture, shape and torus right-hand side)."""
    import casadi as ca

    from cobra_casadi.model import load_model

    model = load_model()  # finite differences, as simulate loads patch_ode
    posture = model.fd_function(f"posture_{mass_model}")
    shape, torus_rhs = model.fd_function("shape_signal"), model.fd_function("torus_rhs")
    t, x, sig = ca.MX.sym("t"), ca.MX.sym("x", 8), ca.MX.sym("signal", 5)
    params, disc = ca.MX.sym("params", 4), ca.MX.sym("discrete", 8)
    b, db, ddb = shape(t, sig)
    a, da, inertia, rate = posture(b, db, params[0], params[1])
    y = ca.vertcat(inertia, rate, b, db)
    xdot = torus_rhs(x, y, ddb, ca.DM.zeros(3), params, disc[1])
    return ca.Function(f"torus_ode_{mass_model}", [t, x, sig, params, disc], [xdot])


def bench_patch():
    from cobra_casadi import Scenario
    from cobra_casadi.simulate import integrate_grid, simulate

    simulate_module = sys.modules["cobra_casadi.simulate"]  # the package exports simulate()
    from cobra_sim.run import simulate_discrete

    sc = Scenario.from_toml(REPO / "scenarios" / "paper_impulse.toml").with_updates(
        {"ring.mass_model": "angle"}
    )
    loose = sc.with_updates({"run.rtol": 1e-6, "run.atol": 1e-8})
    simulate(sc)  # the integrators built and cached
    simulate(sc, "patch")
    simulate(loose, "patch")
    t_cascade = _median_time(lambda: simulate(sc), repeat=7)
    t_patch = _median_time(lambda: simulate(sc, "patch"), repeat=3)
    t_loose = _median_time(lambda: simulate(loose, "patch"), repeat=3)
    rhs = {m: integrate_grid(sc, model=m)[1]["nfevals"] for m in ("cascade", "patch")}
    t_grid = _median_time(lambda: integrate_grid(sc, model="patch"), repeat=3)
    # the same pieces without the couple, integrated as patch_ode is (functional iteration)
    original = simulate_module._patch_ode
    simulate_module._patch_ode = lambda mass_model: _torus_without_couple(mass_model)
    simulate_module._INTEGRATORS.clear()
    try:
        integrate_grid(sc, model="patch")
        t_torus = _median_time(lambda: integrate_grid(sc, model="patch"), repeat=5)
        rhs["torus"] = integrate_grid(sc, model="patch")[1]["nfevals"]
    finally:
        simulate_module._patch_ode = original
        simulate_module._INTEGRATORS.clear()
    t0 = time.perf_counter()
    twin = simulate_discrete(sc.with_engine("twin"), progress=False)
    t_twin = time.perf_counter() - t0
    heading = {
        k: float(tr["heading_deg"][-1])
        for k, tr in (("8", simulate(sc, "patch")), ("6", simulate(loose, "patch")))
    }
    print(f"cascade model, paper run 4 s (angle, rtol 1e-8):   {t_cascade * 1e3:8.1f} ms")
    for rtol, t in (("1e-8", t_patch), ("1e-6", t_loose)):
        ok = "meets" if t <= 3 * t_cascade else "MISSES"
        print(
            f"patch model, the same run at rtol {rtol}:          {t * 1e3:8.0f} ms "
            f"({t / t_cascade:.0f}x the cascade model: {ok} the 3x goal)"
        )
    print(
        f"  of it CVODES (rtol 1e-8): {t_grid * 1e3:.0f} ms, {rhs['patch']} right-hand sides "
        f"({t_grid / rhs['patch'] * 1e6:.0f} us each; the cascade model: {rhs['cascade']}, "
        "Newton on its compiled Jacobian)"
    )
    print(
        f"  floor: the torus without its couple, the same pieces and integrator: "
        f"{t_torus * 1e3:.1f} ms ({t_torus / t_cascade:.1f}x the cascade model), "
        f"{rhs['torus']} right-hand sides"
    )
    print(
        f"twin, 150 elements, the same run:                  {t_twin * 1e3:8.0f} ms "
        f"({t_twin / t_loose:.1f}x the patch model at rtol 1e-6); heading at 4 s: twin "
        f"{float(twin['heading_deg'][-1]):+.3f} deg, patch {heading['8']:+.4f} (1e-8) / "
        f"{heading['6']:+.4f} (1e-6) deg"
    )


def run():
    print("== derive and simulate ==")
    bench_derive()
    bench_rhs()
    bench_cvodes()
    bench_cli()
    bench_patch()


if __name__ == "__main__":
    run()
