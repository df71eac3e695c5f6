"""Geometry generators (installed as ``contour_fenicsx.meshes``): the parametric
braid, the aneurysm anatomies, and the small bundled geometry data.
"""
