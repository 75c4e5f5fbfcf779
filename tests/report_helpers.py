"""A small run directory (ingest, fit, criteria, the simulated cases) for the report tests."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

RAW = Path(__file__).resolve().parents[1] / "data" / "raw"


def make_run_dir(run_dir, subjects=("S01",), *, region="upper_arm_elbow", contact="transient",
                 velocity=0.25, l_index=None, cases=None, duration=None):
    """Write RUN_DIR/{store.h5, fits/, criteria.json, sims/} for ``subjects`` of the bundled data.

    ``l_index`` (N*s) replaces the criterion derived from the body region (the record then says
    so, as the batch runner writes it).
    """
    from momsafe_cli.criteria import criteria
    from momsafe_cli.layout import CASES, criteria_path, fit_path, sim_path
    from momsafe_cli.sim import SimConfig, simulate
    from momsafe_cli.sim.scenario import paper_clamp
    from momsafe_cli.stages.fit import fit as run_fit
    from momsafe_cli.stages.ingest import ingest as run_ingest
    from momsafe_cli.tissue.fit import load_fit_json

    run_dir = Path(run_dir)
    raw = run_dir / "_raw"
    for s in subjects:
        shutil.copytree(RAW / s, raw / s)
    run_ingest(raw, run_dir / "store.h5")
    run_fit(run_dir / "store.h5", run_dir / "fits")
    if l_index is None:
        crit = criteria(region=region, contact=contact, velocity=velocity)
        crit["inputs"] = {"body_region": region, "contact": contact, "velocity_m_s": velocity}
        li = (crit["L_index_Ns"], crit["L_index_Ns"])
    else:
        li = (float(l_index), float(l_index))
        crit = {"E_index_J": None, "v_c_m_s": velocity, "L_index_Ns": li[0],
                "source": "L_index given directly", "inputs": {"l_index_Ns": list(li)}}
    criteria_path(run_dir).write_text(json.dumps(crit, indent=2) + "\n")
    kw = {} if duration is None else {"duration": duration}
    sc = paper_clamp(approach_speed=velocity, **kw)
    for s in subjects:
        params, _doc = load_fit_json(fit_path(run_dir, s))
        base = SimConfig(scenario=sc, tissue=params, tissue_source=f"fit:{s}", l_index=li,
                         criteria={k: v for k, v in crit.items() if k != "inputs"})
        for case, (strategy, comp) in CASES.items():
            if cases is not None and case not in cases:
                continue
            res = simulate(base.replace(strategy=strategy, compensator=comp))
            res.save_h5(sim_path(run_dir, s, case))
            doc = dict(res.summary)
            doc["diagnostics"] = res.diagnostics
            doc["success"] = res.success
            doc["message"] = res.message
            sim_path(run_dir, s, case, ".json").write_text(json.dumps(doc, indent=2) + "\n")
    shutil.rmtree(raw)
    return run_dir
