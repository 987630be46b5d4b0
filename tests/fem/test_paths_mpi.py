"""The path parameters (loading.monitor = "dissipation", "arc_length") on 1 and 2 ranks.

Also a script: ``[mpirun -n N] python3 tests/fem/test_paths_mpi.py MONITOR OUT.json`` runs
the case below with that monitor and writes the rows (rank 0)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from conftest import run_script

HERE = Path(__file__).resolve().parent

COMMON = ["loading.stop_fraction=0.5", "loading.targets=load", "loading.history=[0.0, 10.0]",
          "loading.load_first=true"]
#: the increments of each path parameter (J for the dissipation, m for the arc length)
SETS = {"dissipation": ["loading.load_increment=0.05", "loading.increment=2e-4",
                        "loading.max_increment=2e-3"],
        "arc_length": ["loading.load_increment=0.2", "loading.increment=1e-7",
                       "loading.max_increment=1e-6"]}


def _script(monitor: str, out: Path) -> None:
    from mpi4py import MPI
    from test_loading import RANDOM_WEAK, _force_bar

    from qfwall.cases.run import run_case

    d = run_case(_force_bar(RANDOM_WEAK + COMMON + SETS[monitor], monitor=monitor), None)
    if MPI.COMM_WORLD.rank == 0:
        out.write_text(json.dumps({"rows": d.rows, "limit_points": len(d.limit_points)}))


@pytest.mark.mpi
@pytest.mark.parametrize("monitor", ["dissipation", "arc_length"])
def test_path_same_curve_on_one_and_two_ranks(monitor, tmp_path):
    """tau and its weights, the arc length's direction and its norm reduce over ranks (the
    random eps0 is keyed by global cell): the same steps, load factors and path parameter
    through the peak into softening."""
    one = run_script(__file__, tmp_path / "np1.json", 1, monitor)
    two = run_script(__file__, tmp_path / "np2.json", 2, monitor)
    a, b = one["rows"], two["rows"]
    assert len(a) == len(b) and one["limit_points"] == two["limit_points"] >= 1
    lam = [r["load_factor"] for r in a]
    assert lam[-1] < 0.6 * max(lam) and a[-1]["w_D_total"] > 0.0
    for x, y in zip(a, b, strict=True):
        assert y["load_factor"] == pytest.approx(x["load_factor"], abs=1e-6 * max(lam))
        assert y["control"] == pytest.approx(x["control"], rel=1e-6, abs=1e-12)


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    _script(sys.argv[1], Path(sys.argv[2]))
