"""Where the study finds the project: the checkout it lives in (its scenarios/), imported as
installed (`make derive` first).  Outputs (twin records, generated study Functions) go to
$PATCH_STUDY_OUT, default out/patch-study under the current folder (run from the repository
root)."""

import os

from cobra_build import REPO

SNAP = str(REPO)
OUT = os.environ.get("PATCH_STUDY_OUT", os.path.join("out", "patch-study"))
os.makedirs(os.path.join(OUT, "gen"), exist_ok=True)
os.makedirs(os.path.join(OUT, "data"), exist_ok=True)
