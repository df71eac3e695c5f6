"""The coupled system's state as data: what a checkpoint file holds, and its restore on any number of ranks.

:func:`checkpoint_data` turns the committed state of a
:class:`~contour_fenicsx.deploy.system.DeviceSystem` (its snapshot: beams
with the history of their material law (superelastic fibres), wall, contact
history, activation flags, grip and released conditions, and the contact
search's own state) into plain arrays keyed by original indices
(:func:`~contour_fenicsx.io.checkpoint.dof_keys`: beam dofs, nodes and
vertices by their input vertex, quadrature data by the original cell, the
wall's dofs by their input vertices and edges; the contact's by global
segment, piece and node ids), gathered on rank 0 for one file.
:func:`restore_checkpoint_data` gives every rank its own entries back, on
any partition.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from contour_fenicsx.beam.state import BeamSnapshot
from contour_fenicsx.deploy.crimp import beam_quadrature_field
from contour_fenicsx.errors import InputError
from contour_fenicsx.io.checkpoint import StateArrays, StateGather, dof_keys
from contour_fenicsx.wall.options import WallSnapshot

#: The beam's nodal arrays (dofs of its unknown's space) in its snapshot.
_BEAM_NODAL = ("w", "u_n", "v_n", "a_n")


def _space_keys(V: Any) -> tuple[np.ndarray, int]:
    """:func:`~contour_fenicsx.io.checkpoint.dof_keys` of ``V`` and its owned dof count."""
    return dof_keys(V), int(V.dofmap.index_map.size_local * V.dofmap.index_map_bs)


def state_spaces(system: Any) -> dict[str, tuple[np.ndarray, int]]:
    """Partition-independent keys of the local entries (of ``system``) of each index space of the state, and the owned count.

    ``beam.dofs``: the beam's dofs; ``beam.nodes``: its nodes (dof blocks);
    ``beam.vertices``: its mesh vertices; ``beam.q.NAME``: the dofs of a
    quadrature field; ``hookI.q.NAME``: those of a quadrature field of the
    beam's constitutive hook ``I`` (the superelastic fibre histories and
    section tangents); ``wall.W``, ``wall.Vu``, ``wall.lambda3``: the wall's
    unknown, its displacement space and its thickness stretch.
    """
    beam = system.beam
    kb = dof_keys(beam.w.function_space)
    bs = len(kb) // beam.n_nodes
    out = {"beam.dofs": (kb, beam.n_nodes_owned * bs), "beam.nodes": (kb[::bs], beam.n_nodes_owned),
           "beam.vertices": (kb[beam.translation_dofs()[:, 0]], beam.owned_vertices)}
    for k in beam.snapshot().arrays:
        if k not in _BEAM_NODAL and k != "Q_nodes":
            out[f"beam.q.{k}"] = _space_keys(beam_quadrature_field(beam, k).function.function_space)
    for i, hook in enumerate(beam.contributions()):
        for qf in {id(f): f for f in hook.state_fields().values()}.values():
            out[f"hook{i}.q.{qf.function.name}"] = _space_keys(qf.function.function_space)
    if system.wall is not None:
        out["wall.W"] = _space_keys(system.wall.W)
        out["wall.Vu"] = _space_keys(system.wall.V_u)
        if system.wall.lambda3 is not None:
            out["wall.lambda3"] = _space_keys(system.wall.lambda3.function_space)
    return out


def checkpoint_data(system: Any) -> tuple[dict[str, np.ndarray], dict]:
    """The committed state of a :class:`~contour_fenicsx.deploy.system.DeviceSystem` as data (collective).

    Every part's state and the contact search's own state. Every array is keyed by original indices (:func:`state_spaces`, the
    contact's :meth:`~contour_fenicsx.contact.engine.ContactContribution.checkpoint_parts`),
    so :func:`restore_checkpoint_data` takes it on any number of ranks. With
    the search state a run resumed on as many ranks takes the steps of the
    run that wrote it.

    Returns:
        (arrays, scalars): the arrays of one file (on rank 0; empty elsewhere) and JSON-friendly scalars.
    """
    snap = system.snapshot()
    spaces = state_spaces(system)
    fields: dict[str, dict[str, np.ndarray]] = {}
    for k, v in snap["beam"].arrays.items():
        space = "beam.dofs" if k in _BEAM_NODAL else "beam.nodes" if k == "Q_nodes" else f"beam.q.{k}"
        fields.setdefault(space, {})[k] = v.reshape(len(spaces[space][0]), -1)
    fields["beam.vertices"] = {"wall_active": snap["wall_active"]}
    for i, (hook, hs) in enumerate(zip(system.beam.contributions(), snap["beam"].hooks)):
        qfs = hook.state_fields()
        for k, v in hook.state_arrays(hs).items():
            space = f"hook{i}.q.{qfs[k].function.name}"
            fields.setdefault(space, {})[k] = v.reshape(len(spaces[space][0]), -1)
    inc = snap["increment"]
    if inc is not None:
        fields["beam.nodes"].update(inc_u=inc["u"], inc_theta=inc["theta"])
    ws = snap["wall"]
    if ws is not None:
        fields["wall.W"] = {"U": ws.U, "U_n": ws.U_n} | ({"inc_wall": inc["wall"]} if inc is not None else {})
        fields["wall.Vu"] = {"v_n": ws.v_n, "a_n": ws.a_n}
        if ws.lambda3 is not None:
            fields["wall.lambda3"] = {"lambda3": ws.lambda3, "lambda3_n": ws.lambda3_n}
    grip = snap["grip"]
    if grip is not None:
        fields["beam.vertices"].update(grip_x_hold0=grip["x_hold0"], grip_weight=grip["weight"])
    g = StateGather(system.comm)
    for space in sorted(fields):
        keys, own = spaces[space]
        g.keyed(space, keys[:own], {n: v[:own] for n, v in fields[space].items()})
    kb = spaces["beam.dofs"][0]
    for i, rs in enumerate(snap["releases"]):
        g.keyed(f"release{i}", kb[rs["dofs"][:, 0]], {"dof_keys": kb[rs["dofs"]], "reaction": rs["reaction"]})
    if grip is not None:
        g.replicated("grip.u_hub0", grip["u_hub0"])
        g.replicated("grip.offset", grip["offset"])
    rep, own_parts, obstacles = system.contact.checkpoint_parts()
    for k in sorted(rep):
        g.replicated(f"contact.rep.{k}", rep[k])
    for k in sorted(own_parts):
        g.split(f"contact.own.{k}", own_parts[k])
    scalars = {"beam_t": snap["beam"].t, "increment_dt": None if inc is None else inc["dt"],
               "wall": None if ws is None else {"pressure": ws.pressure, "time": ws.time, "mode": ws.mode},
               "grip_active": None if grip is None else bool(grip["active"]),
               "releases": [{"t0": rs["t0"], "weight": rs["weight"]} for rs in snap["releases"]],
               "obstacles": obstacles, "hub_held": system.hub_held,
               "beam_hooks": [type(h).__name__ for h in system.beam.contributions()]}
    return g.arrays, scalars


def restore_checkpoint_data(system: Any, data: StateArrays, scalars: dict) -> None:
    """Return ``system`` to a :func:`checkpoint_data` state written on any number of ranks (collective).

    Every rank takes the entries of its own (owned and ghost) dofs, nodes and vertices by key.
    """
    spaces = state_spaces(system)

    def pick(space: str, name: str, like: np.ndarray | None = None) -> np.ndarray:
        v = data.keyed(space, name, spaces[space][0])
        return v if like is None else v.reshape(like.shape).astype(like.dtype)

    if (scalars["wall"] is None) != (system.wall is None) or len(scalars["releases"]) != len(system.releases) \
            or (scalars["grip_active"] is None) != (system.grip is None):
        raise InputError(f"checkpoint {data.path} belongs to another stage's system (wall, grip or released "
                         "conditions differ); it was written by other code (delete it)")
    hooks = system.beam.contributions()
    written = scalars.get("beam_hooks", [])
    if written != [type(h).__name__ for h in hooks]:
        raise InputError(f"checkpoint {data.path} was written with other wire material laws "
                         f"({', '.join(written) or 'elastic'}) than this run's "
                         f"({', '.join(type(h).__name__ for h in hooks) or 'elastic'}); delete it to start again")
    hook_snaps = []
    for i, hook in enumerate(hooks):
        qfs = hook.state_fields()
        cur_h = hook.state_arrays()
        hook_snaps.append(hook.snapshot_from_arrays({k: pick(f"hook{i}.q.{qfs[k].function.name}", k, v)
                                                     for k, v in cur_h.items()}))
    cur = system.beam.snapshot().arrays
    arrays = {k: pick("beam.dofs" if k in _BEAM_NODAL else "beam.nodes" if k == "Q_nodes" else f"beam.q.{k}",
                      k, v) for k, v in cur.items()}
    inc = None
    if scalars["increment_dt"] is not None:
        n = len(spaces["beam.nodes"][0])
        inc = {"dt": float(scalars["increment_dt"]), "u": pick("beam.nodes", "inc_u").reshape(n, 3),
               "theta": pick("beam.nodes", "inc_theta").reshape(n, 3)}
    wall = None
    if system.wall is not None:
        w, ws = system.wall, scalars["wall"]
        lam = w.lambda3 is not None
        wall = WallSnapshot(U=pick("wall.W", "U").ravel(), U_n=pick("wall.W", "U_n").ravel(),
                            lambda3=pick("wall.lambda3", "lambda3").ravel() if lam else None,
                            lambda3_n=pick("wall.lambda3", "lambda3_n").ravel() if lam else None,
                            v_n=pick("wall.Vu", "v_n").ravel(), a_n=pick("wall.Vu", "a_n").ravel(),
                            pressure=float(ws["pressure"]), time=float(ws["time"]), mode=str(ws["mode"]))
        if inc is not None:
            inc["wall"] = pick("wall.W", "inc_wall").ravel()
    grip = None
    if system.grip is not None:
        grip = {"active": scalars["grip_active"], "x_hold0": pick("beam.vertices", "grip_x_hold0"),
                "weight": pick("beam.vertices", "grip_weight").ravel(), "u_hub0": data.get("grip.u_hub0"),
                "offset": data.get("grip.offset")}
    kb, own = spaces["beam.dofs"]
    order = np.argsort(kb[:own])
    releases = []
    for i, rs in enumerate(scalars["releases"]):
        rows = np.isin(data.get(f"release{i}:keys"), kb[:own])
        dk = data.get(f"release{i}/dof_keys")[rows]
        releases.append({"t0": rs["t0"], "weight": rs["weight"], "reaction": data.get(f"release{i}/reaction")[rows],
                         "dofs": order[np.searchsorted(kb[:own], dk, sorter=order)]})
    parts = {k[len("contact.own."):-len(":counts")]: data.split(k[:-len(":counts")]) for k in data.arrays
             if k.startswith("contact.own.") and k.endswith(":counts")}
    rep = {k[len("contact.rep."):]: v for k, v in data.arrays.items() if k.startswith("contact.rep.")}
    contact, search = system.contact.state_from_parts(rep, parts, scalars["obstacles"])
    snap = {"beam": BeamSnapshot(t=float(scalars["beam_t"]), arrays=arrays, hooks=hook_snaps), "wall": wall,
            "contact": contact,
            "wall_active": pick("beam.vertices", "wall_active").ravel().astype(bool), "increment": inc,
            "grip": grip, "releases": releases}
    system.wall_active[:] = snap["wall_active"]
    system._apply_wall_exclusions()  # collective: on every rank, whether its own flags changed or not
    dofs_before = [r.dofs.copy() for r in system.releases]
    system.restore(snap)
    for r, d in zip(system.releases, dofs_before):
        if not np.array_equal(r.dofs, d):
            r.setup(system.solver)  # the freed dofs' global indices, in the restored order
    system.contact.set_search_state(search)
