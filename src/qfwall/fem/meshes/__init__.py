"""Parametric gmsh mesh generators (one module per structure).

- :mod:`qfwall.fem.meshes.wall_geometry`: the RC shear wall's dimensions, bars and points
  (``demos/wall/geometry.toml``), as plain numbers (no gmsh, no dolfinx);
- :mod:`qfwall.fem.meshes.wall`: its structured hexahedral gmsh model, ``.msh`` output and
  the dolfinx mesh with cell, facet and rebar-edge tags (:class:`WallMeshData`);
- :mod:`qfwall.fem.meshes.edges`: edge tags of gmsh physical curves on a dolfinx mesh.
"""
