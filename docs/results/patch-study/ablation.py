"""Task 4: the ablation table.  Twin: 150 elements, default rtol 1e-5 / atol 1e-7 (the case's
law); prototype: cascade + couple, CVODES BDF rtol 1e-7.  Rows: terms of candidates.py, and the
oracle (measured M(t), all three components) for reference.  Writes data/ablation.json and
prints a markdown table (heading RMS deg / speed error % / spin error % at 4 s)."""
import sys, os, json
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from candidates import *
from oracle import time_moment

ROWS = [(), ("rr",), ("rs",), ("pivot",), ("rr", "rs"), ("rs", "pivot"), ("rr", "pivot"), ("rr", "rs", "pivot")]
cases = sys.argv[1:] or CASES
path = os.path.join(DATA, "ablation.json")
out = json.load(open(path)) if os.path.exists(path) else {}
for case in cases:
    tw = run_twin(case)
    out.setdefault(case, {})
    for terms in ROWS:
        name = "+".join(terms) or "cascade"
        c, _ = run_case(case, terms, pivot_term)
        out[case][name] = {k: float(v) for k, v in c.items()}
        print(case, name, {k: round(float(v), 3) for k, v in c.items()}, flush=True)
        json.dump(out, open(path, "w"), indent=1)
    res = simulate_cascade(case, time_moment(tw["t"], smooth(tw["M_G"], 0.01, DT_TWIN)), rtol=1e-7, atol=1e-9)
    out[case]["oracle (measured M, all)"] = {k: float(v) for k, v in compare(case, res, tw).items()}
    json.dump(out, open(path, "w"), indent=1)
rows = [("+".join(r) or "cascade") for r in ROWS] + ["oracle (measured M, all)"]
print("| terms | " + " | ".join(cases) + " |")
print("|---|" + "---|" * len(cases))
for r in rows:
    print(f"| {r} | " + " | ".join(f"{out[c][r]['heading_rms_deg']:.2f}° / {out[c][r]['speed_err_pct']:+.1f} % / {out[c][r]['spin_err_pct']:+.1f} %" for c in cases) + " |")
