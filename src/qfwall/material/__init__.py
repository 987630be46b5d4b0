"""qfwall.material: the continuum law (damage, progressive closure, friction) in Numba.

Public API: :class:`MaterialParams`, :func:`update` (the kernel), :func:`B0_from_GF`,
point drivers :func:`strain_history`, :func:`uniaxial_stress`, :func:`mixed_control`
(the mixed strain/stress driver), :func:`segments` (piecewise-linear load paths) and
:func:`biaxial_envelope` (figure 4.14).
"""

from qfwall.material.drivers import mixed_control, segments, strain_history, uniaxial_stress
from qfwall.material.envelope import biaxial_envelope
from qfwall.material.kernel import update
from qfwall.material.params import MaterialParams
from qfwall.material.regularisation import B0_from_GF

__all__ = ["MaterialParams", "update", "B0_from_GF", "strain_history", "uniaxial_stress",
           "mixed_control", "segments", "biaxial_envelope"]
