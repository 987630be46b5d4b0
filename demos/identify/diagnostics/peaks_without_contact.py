"""Rerun the lattice shear / compression tests of an identify run without contact and write
new lattice records for ``qfwall identify --lattice-from`` (the other tests are kept).

    docker/run python3 demos/identify/diagnostics/peaks_without_contact.py RUN_DIR OUT_DIR \
        [--set k0.size=0.05 --set k0.increment=2e-5 --set campaign.peak_realizations=2]

With contact the lattice compression of the 0.05 m square has no peak before -6e-3, so the
k0 inverse analysis would only read the stress at the end of the test.
"""

from __future__ import annotations

import argparse
import pickle
import time
from pathlib import Path

from qfwall.cases.config import load_case, resolve
from qfwall.cases.identify import SCHEMA, campaign_of
from qfwall.identify.lattice_runs import peak_run, run_many

DEMO = Path(__file__).resolve().parents[1] / "gregoire.toml"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run_dir")
    ap.add_argument("out_dir")
    ap.add_argument("--case", default=str(DEMO))
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    case = resolve(load_case(a.case, a.set + ["k0.contact=false"]), SCHEMA)
    camp, ck, cc = campaign_of(case), case["k0"], case["campaign"]
    with open(Path(a.run_dir) / "lattice_data.pkl", "rb") as fh:
        data = pickle.load(fh)
    t0 = time.perf_counter()
    s = camp.spec("shear", [0.0, ck["shear_gamma_max"]], ck["increment"], size=ck["size"],
                  contact=False)
    data.shear = peak_run(run_many(camp, s, cc["peak_realizations"], offset=10_000))
    s = camp.spec("compression", [0.0, ck["compression_strain_min"]], ck["increment"],
                  size=ck["size"], contact=False, k_p=ck["k_p"])
    data.compression = peak_run(run_many(camp, s, cc["peak_realizations"], offset=20_000),
                                sign=-1.0)
    data.meta["timers"]["peaks"] = time.perf_counter() - t0
    out = Path(a.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "lattice_data.pkl", "wb") as fh:
        pickle.dump(data, fh)
    print(f"shear peak {data.shear.peak / 1e6:.3f} MPa, compression peak "
          f"{data.compression.peak / 1e6:.3f} MPa ({data.meta['timers']['peaks']:.1f} s); "
          f"wrote {out / 'lattice_data.pkl'}")


if __name__ == "__main__":
    main()
