"""qfwall.lattice: the 2D discrete model of the thesis (chapters 2-3) as a virtual testing
machine. No dolfinx: numpy, scipy, numba and shapely only.

Rooms
-----
* :mod:`~qfwall.lattice.mesh` - random centres on a grid, Voronoi particles clipped to the
  outline (notches), beams = Delaunay edges with their shared Voronoi edge (§2.3.1);
* :mod:`~qfwall.lattice.beams` - Euler-Bernoulli frame elements (eq. 2.12-2.14), Weibull
  thresholds and the criterion ``P = eps/eps_cr + |dtheta|/theta_cr`` (eq. 2.24, 2.26);
* :mod:`~qfwall.lattice.geometry` - broad phase (grid of 2 l_p), convex polygon
  intersection, in Numba;
* :mod:`~qfwall.lattice.contact` - normal/friction forces (eq. 2.2-2.7), their consistent
  linearisation and the contact predictor (eq. 2.15-2.19), in Numba;
* :mod:`~qfwall.lattice.detect` - Verlet candidate list and cached narrow phase;
* :mod:`~qfwall.lattice.linsolve` - one sparse LU plus Woodbury updates for removed beams;
* :mod:`~qfwall.lattice.krylov` - GMRES preconditioned by a frozen LU of lattice + contacts;
* :mod:`~qfwall.lattice.solver` - increment driver: saw-tooth removals, independent groups,
  energies E_tot, E_F (eq. 3.1), E_mu (eq. 3.2), E_E; event-driven while no contact is
  active (:mod:`~qfwall.lattice.events`), otherwise the implicit predictor-corrector with
  relaxation (eq. 2.20) of :mod:`~qfwall.lattice.newton`;
* :mod:`~qfwall.lattice.virtual` - the virtual tests (tension/compression with k_p, cyclic
  with the rotation of eq. 3.4, simple shear, biaxial, three-point bending);
* :mod:`~qfwall.lattice.run` / :mod:`~qfwall.lattice.campaign` - one realization, campaigns.

API (for the identification, issue 7)
-------------------------------------
::

    from qfwall.lattice import run_test, run_campaign, elastic_properties, TestSpec

    spec = {"specimen": {"l_p": 0.002},                       # nested dict or TestSpec
            "test": {"kind": "tension"},                       # see spec.DOCS for all keys
            "loading": {"path": [0.0, 3e-3], "increment": 2e-6}}
    r = run_test(spec, seed=0)          # -> Result
    r.curves["strain"], r.curves["stress"]                 # per step (nominal strain, Pa)
    r.curves["E_tot"], r.curves["E_F"], r.curves["E_mu"], r.curves["E_E"]   # J
    r.curves["n_broken"], r.curves["n_contacts"], r.curves["closed_ratio"]
    r.curves["eps_xx_c"], r.curves["eps_yy_c"]             # central-zone gauge strains
    r.scalars["E"], r.scalars["nu"], r.scalars["E_E0"], r.scalars["E_F0"], r.scalars["peak"]

    c = run_campaign(spec, realizations=200, seed0=0, workers=2, folder="out/real")
    c.mean["E_E0"], c.cv["E_E0"], c.curves_mean["stress"], c.curves_std["stress"]
    c.summary()   # {"realizations", "mean", "cv", "per_realization"}

Columns for bending are ``deflection``/``force``; ``Result.info`` names the x/y columns.
``elastic_properties(spec, seed)`` gives E, nu of the intact lattice with one linear solve.
Defaults are the Grégoire set (table 3.1, k = 1.4); :data:`PARAMETER_SETS` has the others.
"""

from qfwall.lattice.campaign import Campaign, run_campaign
from qfwall.lattice.run import Result, elastic_properties, run_test
from qfwall.lattice.spec import PARAMETER_SETS, TestSpec, from_dict

__all__ = ["Campaign", "PARAMETER_SETS", "Result", "TestSpec", "elastic_properties",
           "from_dict", "run_campaign", "run_test"]
