"""qfwall: cyclic cracking of quasi-brittle materials (M. Vassaux, thesis ENS Cachan 2015).

Rooms (see ``../shared/spec/architecture.md``):

- :mod:`qfwall.material` -- the continuum law (NumPy + Numba only);
- :mod:`qfwall.fem` -- dolfinx state at quadrature points, Newton, loading, outputs;
- :mod:`qfwall.rebar` -- Timoshenko-beam reinforcement coupled to the concrete;
- :mod:`qfwall.lattice` -- the 2D discrete model (virtual testing machine);
- :mod:`qfwall.identify` -- from lattice campaigns to continuum parameters;
- :mod:`qfwall.cases` / :mod:`qfwall.cli` -- case files and the ``qfwall`` command.
"""

__version__ = "0.1.0"
