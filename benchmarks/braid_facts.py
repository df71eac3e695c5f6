"""Geometric facts of the default braid quoted in docs/braid.md.

    .venv/bin/python benchmarks/braid_facts.py

Writes ``benchmarks/results/braid_facts.json`` and prints it.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import json
import math
import sys
from pathlib import Path

import numpy as np

from contour_fenicsx.meshes import braid_laws as laws
from contour_fenicsx.meshes.braid_params import BraidParameters
from contour_fenicsx.meshes.braid_wires import braid_geometry, crossing_intervals


def _base_shape(ratio: float) -> dict:
    """Width and height of the base curve (eqs. 1-3) for A_r / R = ratio, in units of R."""
    p = BraidParameters(radial_amplitude_ratio=ratio)
    law = dict(p.law(0), R=1.0, A_r=ratio)
    c = laws.base_centerline(np.linspace(0.0, 0.5, 20001), phase=0.0, **law)
    width = 2.0 * float(np.max(np.hypot(c[:, 0], c[:, 2])))
    height = float(c[:, 1].max() - c[:, 1].min())
    return {"width_over_R": width, "height_over_R": height, "width_over_height": width / height}


def main() -> None:
    p = BraidParameters()
    N = p.wires_per_layer
    g = braid_geometry(p)
    bare = braid_geometry(BraidParameters(over_under=False, weave_amplitude_mm=0.0))
    info = crossing_intervals(p, 0)
    deg = np.degrees
    zones = p.zones
    outside = (info["theta1"] > zones["proximal_half_angle"]) & (info["theta0"] < math.pi - zones["distal_half_angle"])
    lateral = info["ds"] * np.sin(0.5 * info["gamma"])  # half-way distance of two crossing wires on the surface
    below = lateral < p.wire_diameter_mm
    th_mid = deg(0.5 * (info["theta0"] + info["theta1"]))
    f = np.linspace(1e-6, 0.5 - 1e-6, 20001)
    law = p.law(0)
    c = laws.base_centerline(f, phase=0.0, **law)
    n = laws.surface_normal(f, phase=0.0, **law)
    cos_rn = np.einsum("ij,ij->i", c / np.linalg.norm(c, axis=1, keepdims=True), n)
    th = deg(laws.polar_angle(f))
    out = (th >= p.proximal_zone_half_angle_deg) & (th <= 180.0 - p.distal_zone_half_angle_deg)
    gf = laws.reparametrization(f, phase=0.0, law=law, weave=p.weave(), zones=zones)
    shift_intervals = np.abs(gf - f) * 2 * N
    rho = np.hypot(g.x[:, 0], g.x[:, 2])
    facts = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "layer_radii_mm": list(p.radii_mm),
        "radial_amplitude_mm": p.radial_amplitude_mm,
        "layer_spacing_mm": p.layer_spacing_mm,
        "over_under_amplitude_mm": p.over_under_amplitude,
        "proximal_pole_mm": g.proximal_pole.tolist(),
        "distal_pole_mm": g.distal_pole.tolist(),
        "envelope_diameter_mm": 2.0 * float(rho.max()) + p.wire_diameter_mm,
        "height_mm": float(g.x[:, 1].max() - g.x[:, 1].min()) + p.wire_diameter_mm,
        "lowest_wire_y_mm": float(g.x[:, 1].min()),
        "base_shape_ratio_0.25": _base_shape(0.25),
        "base_shape_ratio_0.35": _base_shape(0.35),
        "max_normal_tilt_from_radial_deg": {"outside_zones": float(deg(np.arccos(cos_rn[out].min()))),
                                            "anywhere": float(deg(np.arccos(cos_rn.min())))},
        "crossing_spacing_um": {"min": 1000 * float(info["ds"].min()), "mean": 1000 * float(info["ds"].mean()),
                                "max": 1000 * float(info["ds"].max())},
        "crossing_angle_deg": {"equator": float(deg(info["gamma"][np.argmin(np.abs(th_mid - 90.0))])),
                               "min_outside_zones": float(deg(info["gamma"][outside].min()))},
        "halfway_lateral_distance_below_d_deg": {
            "proximal_below": float(th_mid[below & (th_mid < 90)].max()) if np.any(below & (th_mid < 90)) else None,
            "distal_above": float(th_mid[below & (th_mid > 90)].min()) if np.any(below & (th_mid > 90)) else None},
        "refined_intervals_per_leg": int(info["refine"].sum()),
        "max_weave_shift_in_crossing_intervals_outside_distal_zone": float(
            shift_intervals[th <= 180.0 - p.distal_zone_half_angle_deg].max()),
        "curve_length_mm": {"outer": float(g.curve_length[:N].mean()), "inner": float(g.curve_length[N:].mean())},
        "base_curve_length_mm": {"outer": float(bare.curve_length[:N].mean()),
                                 "inner": float(bare.curve_length[N:].mean())},
    }
    path = Path(__file__).parent / "results" / "braid_facts.json"
    path.write_text(json.dumps(facts, indent=2) + "\n")
    print(json.dumps(facts, indent=2))


if __name__ == "__main__":
    main()
