"""Task 2 probe: how sensitive is the oracle to a delay of M(t) and to the smoothing width?
(A 0.5 ms labelling slip in a first version of the recorder took the oracle from 0.09° to 3.7°.)"""
import sys, os
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import *
from oracle import time_moment

case = sys.argv[1] if len(sys.argv) > 1 else "paper_impulse"
tw = run_twin(case)
for sm in (0.0, 0.005, 0.01, 0.02, 0.05):
    Ms = smooth(tw["M_G"], sm, DT_TWIN) if sm > 0 else tw["M_G"]
    for delay in ((-1e-3, -5e-4, 0.0, 5e-4, 1e-3) if sm == 0.01 else (0.0,)):
        res = simulate_cascade(case, time_moment(tw["t"] + delay, Ms), rtol=1e-7, atol=1e-9)
        c = compare(case, res, tw)
        print(f"smooth {sm*1e3:4.0f} ms delay {delay*1e3:+.1f} ms: heading RMS {c['heading_rms_deg']:.3f} deg, end {c['heading_end_model_deg']:.2f} (twin {c['heading_end_twin_deg']:.2f}), spin {c['spin_err_pct']:+.2f} %", flush=True)
# which component is delay-sensitive
Ms = smooth(tw["M_G"], 0.01, DT_TWIN)
for i in range(3):
    Md = Ms.copy(); Md[i] = np.interp(tw["t"] - 5e-4, tw["t"], Ms[i])
    res = simulate_cascade(case, time_moment(tw["t"], Md), rtol=1e-7, atol=1e-9)
    print(f"only g{i+1} delayed 0.5 ms: heading RMS {compare(case, res, tw)['heading_rms_deg']:.3f}", flush=True)
