"""Run the twin (150 elements, default rtol 1e-5 / atol 1e-7, the paper's law unless the case
changes it) for every case and store the dense record in data/twin_<case>.npz."""
import sys, os, time
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import run_twin, CASES
import numpy as np
cases = sys.argv[1:] or CASES
for c in cases:
    t0 = time.time()
    r = run_twin(c)
    print(c, f"wall {time.time()-t0:.1f} s, window {int(r['window'])}, heading end {np.degrees(r['heading'][-1]):.3f} deg, speed end {r['speed'][-1]:.3f}", flush=True)
