"""Extract the Papadopoulos-Dimarogonas open-crack compliance table shipped with ROSS
(ross/faults/data/PAPADOPOULOS.csv) into tests/peers/fixtures/papadopoulos.json.

Each entry is [dimensionless compliance, a/R]; compliance = value * (1 - nu^2) / (E R^3) (as ROSS
reads it). Only the rows at a/R = 0.1, 0.2, ..., 1.0 are kept.

Usage: python tests/peers/papadopoulos_table.py OUT_DIR
"""
import ast
import csv
import json
import sys
from pathlib import Path

import ross

path = Path(ross.__file__).parent / "faults" / "data" / "PAPADOPOULOS.csv"
rows = list(csv.DictReader(open(path)))
out = {"source": "ross-rotordynamics %s ross/faults/data/PAPADOPOULOS.csv" % ross.__version__, "rows": []}
for r in rows:
    vals = {k: ast.literal_eval(v) for k, v in r.items()}
    a_r = vals["c55"][1]
    if abs(a_r * 10 - round(a_r * 10)) < 1e-9 and a_r > 0:
        out["rows"].append({"a_over_r": a_r, **{k: v[0] for k, v in vals.items()}})
Path(sys.argv[1], "papadopoulos.json").write_text(json.dumps(out, indent=1))
