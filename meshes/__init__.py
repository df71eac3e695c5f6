"""Geometry generators (installed as ``contour_fenicsx.meshes``).

The parametric braid, the aneurysm anatomies (generated, imported, and their
data model), the surface checks, and the small bundled geometry data. The
surface facts they share are in :mod:`contour_fenicsx.geometry`.
"""
