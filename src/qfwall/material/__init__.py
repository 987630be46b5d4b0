"""qfwall.material: the continuum law (damage, progressive closure, friction) in Numba.

Public API: :class:`MaterialParams`, :func:`update` (the kernel), :func:`B0_from_GF`,
point drivers :func:`strain_history`, :func:`uniaxial_stress`, :func:`mixed_control`.
"""

from qfwall.material.kernel import update
from qfwall.material.params import MaterialParams
from qfwall.material.regularisation import B0_from_GF

__all__ = ["MaterialParams", "update", "B0_from_GF"]
