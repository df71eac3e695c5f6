"""How sharply the crimped target shape turns each wire, per preset (issue 27, the poles).

    .venv/bin/python benchmarks/crimp_pole_turn.py

For every wire of each preset's braid, the crimped shape of ``meshes/braid_crimp.py`` (the target the crimp
drives the centrelines onto) is walked vertex by vertex: the largest angle between two consecutive elements,
where along the wire it is (``f``; 0.5 is the distal pole), the mean length of those two elements, the
vertex's axial position and distance from the axis there, and the bending strain that turn implies at the
wire's surface, ``r_wire * angle / l``. At the same vertex of the undeployed braid (the stress-free reference)
the same angle, and the strain the crimp imposes there: ``r_wire`` times the change of the discrete curvature
vector ``(t_{i+1} - t_i) / l`` between the two shapes. Writes ``benchmarks/results/crimp_pole_turn.json`` and
prints it. Geometry only (no solve), a few seconds.
"""

from __future__ import annotations

import contour_fenicsx  # noqa: F401  (imports dolfinx_solver first)

# isort: split

import json
import math
from pathlib import Path

import numpy as np
from _provenance import git_commit, machine  # benchmarks/_provenance.py (scripts run from this folder)

from contour_fenicsx.deploy.protocol import PRESET_NAMES, preset
from contour_fenicsx.meshes.braid_crimp import crimped_shape
from contour_fenicsx.meshes.braid_wires import braid_geometry

RESULT = Path(__file__).parent / "results" / "crimp_pole_turn.json"


def _turns(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit tangents and lengths of a polyline's elements, and the angle between consecutive ones (rad)."""
    t = np.diff(x, axis=0)
    length = np.linalg.norm(t, axis=1)
    t = t / length[:, None]
    return t, length, np.arccos(np.clip(np.sum(t[1:] * t[:-1], axis=1), -1.0, 1.0))


def sharpest_turns(name: str) -> dict:
    """The sharpest turn of every wire of preset ``name``'s crimped shape, summarized."""
    p = preset(name)
    geom = braid_geometry(p.braid_parameters())
    shape = crimped_shape(geom, lumen_radius_mm=p.catheter_radius_mm)
    r_wire = 0.5 * geom.params.wire_diameter_mm
    rows = []
    for w in range(geom.params.n_wires):
        sl = slice(geom.vertex_offsets[w], geom.vertex_offsets[w + 1])
        t, length, angle = _turns(shape.x[sl])
        i = int(np.argmax(angle))
        ell = 0.5 * (length[i] + length[i + 1])
        t0, length0, angle0 = _turns(geom.x[sl])
        k_crimped = (t[i + 1] - t[i]) / ell
        k_reference = (t0[i + 1] - t0[i]) / (0.5 * (length0[i] + length0[i + 1]))
        rows.append({"wire": w, "angle_deg": math.degrees(angle[i]), "f": float(geom.f[sl][i + 1]),
                     "element_mm": float(ell), "z_mm": float(shape.z[sl][i + 1]),
                     "rho_mm": float(shape.rho[sl][i + 1]), "implied_strain": float(r_wire * angle[i] / ell),
                     "undeployed_angle_deg": math.degrees(angle0[i]),
                     "curvature_change_strain": float(r_wire * np.linalg.norm(k_crimped - k_reference))})
    angles = np.array([r["angle_deg"] for r in rows])
    worst = rows[int(np.argmax(angles))]
    change = np.array([r["curvature_change_strain"] for r in rows])
    return {"wires": len(rows), "packing": shape.packing, "lumen_radius_mm": p.catheter_radius_mm,
            "wire_radius_mm": r_wire, "angle_deg_median": float(np.median(angles)),
            "angle_deg_min": float(angles.min()), "at_distal_pole": int(sum(abs(r["f"] - 0.5) < 1e-9 for r in rows)),
            "undeployed_angle_deg_median": float(np.median([r["undeployed_angle_deg"] for r in rows])),
            "curvature_change_strain_median": float(np.median(change)), "curvature_change_strain_max": float(change.max()),
            "worst": worst}


def main() -> None:
    out = {"benchmark": "crimp_pole_turn", "commit": git_commit(), "machine": machine(),
           "presets": {name: sharpest_turns(name) for name in PRESET_NAMES}}
    RESULT.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out["presets"], indent=1))


if __name__ == "__main__":
    main()
