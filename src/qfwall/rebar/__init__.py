"""qfwall.rebar: steel bars of the RC wall (thesis ch. 5 §3) as embedded beams.

- :mod:`.steel` 1D elastoplastic steel, linear isotropic hardening (table 5.2), return map;
- :mod:`.section` circular fibre section (exact A and I), Cowper shear factor;
- :mod:`.element` Numba routines: 2-node 3D Timoshenko beam (exact interpolation, no shear
  locking), Euler-Bernoulli beam (Phi = 0), truss; vectorised over elements;
- :mod:`.family` bar families and their element sets with committed/trial fibre state;
- :mod:`.embed` :class:`~qfwall.rebar.embed.RebarCoupling`, the fem coupling (perfect bond
  along mesh edges, rotations on a 1D submesh, block assembly, outputs, energies);
- :mod:`.sparsity` matrix pattern extension for the beams' u-theta blocks;
- :mod:`.case` the ``[rebar]`` section of ``qfwall run`` cases.

Importing this package imports no dolfinx (``steel``, ``section``, ``element``, ``family``
are NumPy/Numba only); ``embed``, ``sparsity`` and ``case`` need dolfinx/petsc4py.
"""
