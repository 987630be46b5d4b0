"""qfwall.fem: the continuum law at quadrature points inside a dolfinx 0.9 Newton solver.

Modules (data flows top to bottom):

- :mod:`~qfwall.fem.mesh` meshes with named regions/boundaries, registry of mesh builders
  (``box``, ``file``; others register their own, e.g. ``wall``);
- :mod:`~qfwall.fem.fields` per-cell random fields keyed by (seed, global cell index);
- :mod:`~qfwall.fem.problem` materials per region (crack-band ``B0`` per cell), loads,
  monitors;
- :mod:`~qfwall.fem.state` quadrature state, strain interpolation, kernel calls, commit/revert;
- :mod:`~qfwall.fem.coupling` the protocol for extra fields and contributions (rebar, springs);
- :mod:`~qfwall.fem.system` residual/tangent assembly (plain or block), Dirichlet elimination;
  :mod:`~qfwall.fem.jit` the compiler flags of those forms;
- :mod:`~qfwall.fem.linsolve` MUMPS / GMRES+GAMG / hypre;
- :mod:`~qfwall.fem.newton` Newton with load or indirect (arc-length type) control;
- :mod:`~qfwall.fem.driver` histories, adaptive increments, step cutting, outputs, restart;
- :mod:`~qfwall.fem.output` XDMF fields and checkpoints; :mod:`~qfwall.fem.plots` PNGs.

The command ``qfwall run`` (:mod:`qfwall.cases.run`) ties them to a TOML case file.
"""
