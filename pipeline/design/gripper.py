"""Stage 7, design: the end-effector (contacts and clamp axes in the gripper frame), the
placement of every part it serves, and their re-verification from the part meshes.

The gripper frame is the grasp frame of the reference grasp (see
:mod:`pipeline.search.features`). A part's placement, ``transform`` (part coordinates to
gripper coordinates), is the best rigid fit of its n contacts onto the gripper's
(``fit = "best"``, :func:`fit`), so no clamp lands farther from its contact than it must;
where that fit would turn a clamp axis out of the friction cone (the join tests the cone
in the grasp frame, which differs a little), the rotation is turned toward the grasp
frame's until every axis is in (``fit = "turned"``). Verification reloads each mesh and
checks, for every placement: the faces exist and each point is that face's centroid (on
the surface), the transform is rigid and (``best``) no worse a fit than the best one,
every contact-to-contact distance is within tolerance of the gripper's, every clamp axis
lies in the friction cone under the transform, and (with
``matches.position_tolerance_mm``) every contact is within that of the gripper's as
placed (``turned``: after the best rigid alignment, the join's test).

Per clamp the design also gives its approach direction on every part (how it slides
onto the sheet edge) and whether it needs a rotary degree of freedom (:func:`approaches`).
"""
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
from scipy.spatial.transform import Rotation, Slerp

from ..core import rule, store
from ..core.errors import VerificationError
from ..core.geometry import boundary_edges, face_geometry, placed_errors, position_error, rigid_fit
from ..mesh import parts
from ..search import features
from . import physics

ROTARY_DEG = 30.0   # a clamp whose approach directions spread more needs a rotary DoF
CONE_SLACK_DEG = 1e-7   # the cone test's allowance for rounding (degrees)
TURN_STEPS = 64     # steps of a turned fit from the best fit to the grasp frame (:func:`fit`)
FIT_SLACK_MM = 1e-6   # the re-check's allowance for rounding between a best fit and its own


def _axis_angle_deg(a, b):
    c = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(min(1.0, c)))


def _pair_distances(p):
    """Every contact-to-contact distance of labelled contacts ``p (n, 3)``, in the order of
    :func:`pipeline.search.features.pairs`."""
    ij = features.pairs(len(p))
    return np.linalg.norm(p[ij[:, 0]] - p[ij[:, 1]], axis=1)


def clamp_distance_error(errors, k, n):
    """The signed relative error of largest magnitude among clamp ``k``'s distances to the
    other ``n - 1`` clamps (``errors``: one per pair, :func:`pipeline.search.features.pairs` order)."""
    ij = features.pairs(n)
    mine = [e for e, (a, b) in zip(errors, ij) if k in (a, b)]
    return max(mine, key=abs)


def placement(mesh_part, faces):
    """Labelled contacts of a part: points and normals of ``faces`` and the part->grasp
    transform (the grasp frame, :func:`pipeline.search.features.frame`)."""
    centroids, normals, _ = face_geometry(mesh_part.vertices, mesh_part.faces[faces])
    rot, origin = features.frame(centroids)
    transform = np.eye(4)
    transform[:3, :3] = rot
    transform[:3, 3] = -rot @ origin
    return centroids, normals, transform


def axis_angles(transform, normals, axes):
    """Each clamp's angle (degrees, ``(n,)``) between the gripper's axis and the part's
    normal moved by ``transform`` (part -> gripper), sign-free (a clamp grips both faces)."""
    r = np.asarray(transform, float)[:3, :3]
    return np.array([_axis_angle_deg(r @ normals[k], axes[k]) for k in range(len(axes))])


def in_cone(transform, normals, axes, cone):
    """Whether every clamp axis is within the friction cone (``cone`` degrees) of the
    part's normal under ``transform`` (the re-check's own test, :func:`verify`)."""
    return bool((axis_angles(transform, normals, axes) <= cone + CONE_SLACK_DEG).all())


def fit(points, normals, contacts, axes, grasp_frame, cone):
    """A placement's transform (part -> gripper) and how it was found.

    ``"best"``: the best rigid fit of all n contacts onto the gripper's
    (:func:`pipeline.core.geometry.rigid_fit`, least squares), when it keeps every clamp
    axis in the friction cone. Otherwise ``"turned"``: the rotation turned from the best
    fit toward ``grasp_frame``'s (the transform of the grasp frame, the frame in which the
    join tested the cone) along the shortest way, ``R(s) = R_best exp(s log(R_best^T
    R_frame))``, by the least ``s = k / TURN_STEPS`` that keeps every axis in the cone;
    the translation keeps the contacts' centroid on the gripper's (both transforms do).

    Parameters
    ----------
    points, normals : (n, 3) float
        The part's labelled contacts and normals, part coordinates.
    contacts, axes : (n, 3) float
        The gripper's.
    grasp_frame : (4, 4) float
    cone : float
        The friction cone's half-angle, degrees.

    Returns
    -------
    transform : (4, 4) float64
    how : str
        ``"best"`` or ``"turned"``.
    """
    best = rigid_fit(contacts, points)
    if in_cone(best, normals, axes, cone):
        return best, "best"
    turn = Slerp([0.0, 1.0], Rotation.from_matrix([best[:3, :3], np.asarray(grasp_frame, float)[:3, :3]]))
    centre_p, centre_g = np.asarray(points, float).mean(axis=0), np.asarray(contacts, float).mean(axis=0)
    for k in range(1, TURN_STEPS):
        t = np.eye(4)
        t[:3, :3] = turn(k / TURN_STEPS).as_matrix()
        t[:3, 3] = centre_g - t[:3, :3] @ centre_p
        if in_cone(t, normals, axes, cone):
            return t, "turned"
    return np.asarray(grasp_frame, float), "turned"


def approach_directions(part, points, normals):
    """Outward in-plane direction from each contact to its nearest boundary edge.

    Parameters
    ----------
    part : pipeline.mesh.parts.Part
    points, normals : (n, 3) float64
        Contacts and unit normals, part frame.

    Returns
    -------
    (n, 3) float64
        Unit directions (zero rows when the part has no boundary).
    """
    ends = boundary_edges(part.faces)
    out = np.zeros((len(points), 3))
    if len(ends) == 0:
        return out
    a, b = part.vertices[ends[:, 0]], part.vertices[ends[:, 1]]
    ab = b - a
    for k, (p, n) in enumerate(zip(points, normals)):
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
        near = a + t[:, None] * ab
        d = near[np.argmin(np.linalg.norm(near - p, axis=1))] - p
        d = d - np.dot(d, n) * n                                   # in the sheet's plane
        if np.linalg.norm(d) > 1e-12:
            out[k] = d / np.linalg.norm(d)
    return out


def _angle(u, v):
    return math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(u, v))))))


def approaches(grasp, loaded):
    """Approach directions of a grasp's clamps, set into the grasp (gripper frame).

    Per placement ``approach`` (n, 3): the way each clamp slides onto the sheet edge on
    that part, the outward in-plane normal of the boundary edge nearest the contact; per
    grasp ``approach_spread_deg`` (n): the largest angle between a clamp's approach
    directions over the parts, and ``rotary_dof`` (n): whether that spread exceeds
    ``ROTARY_DEG`` (the paper's observation: a contact on the outer boundary of one part
    and an inner one of another needs a rotary degree of freedom).
    """
    for name, pl in grasp["placements"].items():
        r = np.array(pl["transform"])[:3, :3]
        d = approach_directions(loaded[name], np.array(pl["points"]), np.array(pl["normals"]))
        pl["approach"] = (d @ r.T).tolist()
    spread = []
    for k in range(len(grasp["contacts"])):
        dirs = [np.array(pl["approach"][k]) for pl in grasp["placements"].values()]
        dirs = [u for u in dirs if np.linalg.norm(u) > 0]
        spread.append(max((_angle(u, v) for i, u in enumerate(dirs) for v in dirs[i + 1:]), default=0.0))
    grasp["approach_spread_deg"] = spread
    grasp["rotary_dof"] = [s > ROTARY_DEG for s in spread]


def lookups(con, chosen, n=3):
    """The rows the design needs from the run's tables (views ``candidates``, ``matches``)
    for n-clamp grasps, in two queries whatever the number of grasps.

    Returns
    -------
    candidates : dict of (part, candidate) -> ((face_0, ..., face_{n-1}), q, level)
    matches : dict of (part, candidate, match_part) -> (match_candidate, match_view, match_q)
    """
    refs = sorted({(g["part"], int(g["candidate"])) for g in chosen["grasps"]})
    cand_rows, match_rows = {}, {}
    if not refs:
        return cand_rows, match_rows

    wanted = ("(select unnest($1::varchar[]) as part, unnest($2::bigint[]) as candidate) as w "
              "on {t}.part = w.part and {t}.candidate = w.candidate")
    pairs = lambda keys: [[k[0] for k in keys], [int(k[1]) for k in keys]]
    for r in con.execute("select m.part, m.candidate, match_part, match_candidate, match_view, match_q "
                         "from matches as m join " + wanted.format(t="m"), pairs(refs)).fetchall():
        match_rows[(r[0], r[1], r[2])] = (r[3], r[4], r[5])
    needed = sorted(set(refs) | {(k[2], int(v[0])) for k, v in match_rows.items()})
    faces = ", ".join(f"c.face_{k}" for k in range(n))
    for r in con.execute(f"select c.part, c.candidate, {faces}, c.q, c.level from candidates as c join "
                         + wanted.format(t="c"), pairs(needed)).fetchall():
        cand_rows[(r[0], r[1])] = (tuple(r[2:2 + n]), r[2 + n], r[3 + n])
    return cand_rows, match_rows


def table(doc):
    """The design as rows (``design.parquet``): one per grasp, part and clamp;
    ``distance_error`` is the clamp's worst (:func:`clamp_distance_error`)."""
    rows = {k: [] for k in ("grasp", "part", "window_source", "level", "clamp", "face", "q", "x", "y", "z",
                            "gx", "gy", "gz", "ax", "ay", "az", "distance_error", "axis_angle_deg",
                            "approach_x", "approach_y", "approach_z", "approach_spread_deg", "rotary_dof",
                            "epsilon", "clamp_load_n", "safety_factor", "sag_mm", "position_error_mm")}
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            for k in range(len(g["contacts"])):
                rows["grasp"].append(gi)
                rows["part"].append(name)
                rows["window_source"].append(pl["window_source"])
                rows["level"].append(pl["level"])
                rows["clamp"].append(k)
                rows["face"].append(pl["faces"][k])
                rows["q"].append(g["quality"][name])
                for a, v in zip("xyz", pl["points"][k]):
                    rows[a].append(v)
                for a, v in zip(("gx", "gy", "gz"), g["contacts"][k]):
                    rows[a].append(v)
                for a, v in zip(("ax", "ay", "az"), g["axes"][k]):
                    rows[a].append(v)
                for a, v in zip(("approach_x", "approach_y", "approach_z"), pl["approach"][k]):
                    rows[a].append(v)
                rows["distance_error"].append(clamp_distance_error(pl["distance_error"], k, len(g["contacts"])))
                rows["axis_angle_deg"].append(pl["axis_angle_deg"][k])
                rows["approach_spread_deg"].append(g["approach_spread_deg"][k])
                rows["rotary_dof"].append(g["rotary_dof"][k])
                rows["epsilon"].append(pl["epsilon"])
                rows["clamp_load_n"].append(pl["clamp_load_n"][k] if pl["clamp_load_n"] else None)
                rows["safety_factor"].append(pl["safety_factor"])
                rows["sag_mm"].append(pl["sag_mm"])
                rows["position_error_mm"].append(pl["position_error_mm"][k])
    return pa.table(rows)


def deflection_table(doc, evaluator):
    """The sag field of every placement (``deflection.parquet``): per grasp, part and node of
    the sag model (the shell's nodes, or the plate's vertices) its position ``x, y, z``
    (part coordinates), displacement ``ux, uy, uz`` and deflection ``w`` (mm: ``|u|`` for
    the shell, the signed normal deflection for the plate). A placement whose solve failed
    has no rows."""
    grasp, part, xyz, u, w = [], [], [np.empty((0, 3))], [np.empty((0, 3))], [np.empty(0)]
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            field = evaluator.deflections[physics.placement_key(name, pl["faces"], pl["transform"])]
            xyz.append(field["points"])
            u.append(field["u"])
            w.append(field["w"])
            grasp += [gi] * len(w[-1])
            part += [name] * len(w[-1])
    xyz, u = np.concatenate(xyz), np.concatenate(u)
    return pa.table({"grasp": pa.array(grasp, pa.int64()), "part": pa.array(part, pa.string()),
                     "x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "ux": u[:, 0], "uy": u[:, 1], "uz": u[:, 2],
                     "w": np.concatenate(w)})


def write_decks(doc, evaluator, folder):
    """The CalculiX deck of every shell placement, ``<folder>/grasp-<g>/<part>.inp`` (the
    part's name path-quoted), so that the user can rerun or refine it (``ccx -i``); the
    folder is emptied first. Returns the number written."""
    folder = Path(folder)
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    written = 0
    for gi, g in enumerate(doc["grasps"]):
        for name, pl in g["placements"].items():
            deck = evaluator.decks.get(physics.placement_key(name, pl["faces"], pl["transform"]))
            if deck is not None:
                (folder / f"grasp-{gi}").mkdir(exist_ok=True)
                store.write_text(deck, folder / f"grasp-{gi}" / f"{store.part_name(name)}.inp")
                written += 1
    return written


def build(chosen, cand_rows, match_rows, loaded, cfg, own_windows=(), evaluator=None):
    """The design document.

    Parameters
    ----------
    chosen : dict
        The cover, from :func:`pipeline.design.cover.choose`.
    cand_rows : dict of (part, candidate) -> ((face_0, ..., face_{n-1}), q, level)
    match_rows : dict of (part, candidate, match_part) -> (match_candidate, match_view, match_q)
        Both from :func:`lookups`.
    loaded : dict of name -> pipeline.mesh.parts.Part
    own_windows : collection of str
        The parts whose candidates come from their own window (see
        :func:`pipeline.search.quality.find_window`); each placement says ``window_source``
        (``family``, ``own``, or ``descent`` for a candidate found below the window,
        :mod:`pipeline.join.descent`) and its ``level``.
    evaluator : pipeline.design.physics.Evaluator or None
        Each placement gets its physics (epsilon, clamp loads, safety factor, sag,
        position error; :mod:`pipeline.design.physics`); a new one when None.
    """
    evaluator = evaluator or physics.Evaluator(cfg)
    cone = rule.cone_deg(cfg)
    grasps, jobs = [], []          # jobs: (placement, evaluate's arguments), solved together below
    for g in chosen["grasps"]:
        ref_part, ref_cand = g["part"], g["candidate"]
        ref_faces, q_ref, level_ref = cand_rows[(ref_part, ref_cand)]
        ref_faces = np.array(ref_faces)
        pts, nrm, T = placement(loaded[ref_part], ref_faces)
        contacts = (T[:3, :3] @ pts.T).T + T[:3, 3]
        axes = (T[:3, :3] @ nrm.T).T
        places, quality = {}, {}
        for name in g["parts"]:
            if name == ref_part:
                faces, q, level = ref_faces, q_ref, level_ref
            else:
                mc, mv, q = match_rows[(ref_part, ref_cand, name)]
                canonical, _, level = cand_rows[(name, mc)]
                faces = features.relabel(canonical, mv)
            p, n, t = placement(loaded[name], faces)
            how = "best"       # the reference part's grasp frame is the gripper's: no error at all
            if name != ref_part:
                t, how = fit(p, n, contacts, axes, t, cone)
            moved = (t[:3, :3] @ p.T).T + t[:3, 3]
            d_g, d_p = _pair_distances(contacts), _pair_distances(moved)
            places[name] = {
                "window_source": "descent" if level > 0 else "own" if name in own_windows else "family",
                "level": int(level),
                "transform": t.tolist(),
                "fit": how,
                "points": p.tolist(),
                "normals": n.tolist(),
                "faces": [int(f) for f in faces],
                "distance_error": ((d_p - d_g) / d_g).tolist(),
                "axis_angle_deg": axis_angles(t, n, axes).tolist(),
            }
            jobs.append((places[name], (loaded[name], p, n, faces, t, contacts)))
            quality[name] = float(q)
        grasp = {
            "parts": list(g["parts"]),
            "reference": {"part": ref_part, "candidate": int(ref_cand)},
            "worst_q": float(g["worst_q"]),
            **({"rank_value": float(g["rank_value"])} if "rank_value" in g else {}),
            "quality": quality,
            "contacts": contacts.tolist(),
            "axes": axes.tolist(),
            "placements": places,
        }
        grasps.append(grasp)
    for (pl, _), values in zip(jobs, evaluator.evaluate_many([args for _, args in jobs])):
        pl.update(values)
    for grasp in grasps:
        approaches(grasp, loaded)
    return {
        "units": "mm",
        "config": cfg,
        "common": chosen["common"],
        "uncovered": chosen["uncovered"],
        "grasps": grasps,
    }


def verify(design, sources, cfg):
    """Re-check every placement from the part meshes; raise :class:`VerificationError`.

    Parameters
    ----------
    sources : dict of name -> path of the part mesh
    """
    tol = rule.tolerance(cfg)
    pos_tol = float(cfg["matches"]["position_tolerance_mm"])
    cone = rule.cone_deg(cfg)
    eps = 1e-9
    checked = 0
    meshes = {}
    for gi, g in enumerate(design["grasps"]):
        contacts = np.array(g["contacts"])
        axes = np.array(g["axes"])
        d_g = _pair_distances(contacts)
        for name, pl in g["placements"].items():
            where = f"grasp {gi}, part {name}"
            if name not in meshes:
                meshes[name] = parts.load(sources[name], cfg)
            m = meshes[name]
            faces = np.array(pl["faces"])
            if faces.min() < 0 or faces.max() >= len(m.faces):
                raise VerificationError(f"{where}: face id out of range for {sources[name]}")
            centroids, nrm, _ = face_geometry(m.vertices, m.faces[faces])
            pts = np.array(pl["points"])
            size = float(np.ptp(m.vertices, axis=0).max())
            if np.abs(centroids - pts).max() > cfg["verify"]["surface_tolerance"] * size:
                raise VerificationError(f"{where}: a contact point is not on its face of the surface")
            t = np.array(pl["transform"])
            r = t[:3, :3]
            if np.abs(r @ r.T - np.eye(3)).max() > 1e-9 or abs(np.linalg.det(r) - 1) > 1e-9 \
                    or np.abs(t[3] - [0, 0, 0, 1]).max() > 0:
                raise VerificationError(f"{where}: the transform is not a rigid motion")
            moved = (r @ pts.T).T + t[:3, 3]
            err = np.abs(_pair_distances(moved) - d_g) / d_g
            if err.max() > tol + eps:
                raise VerificationError(
                    f"{where}: a contact distance is off by {err.max():.2%} (tolerance {tol:.0%})")
            placed, best = placed_errors(t, contacts, pts), position_error(contacts, pts)
            if pl.get("fit", "best") == "best" and placed.max() > best.max() + FIT_SLACK_MM:
                raise VerificationError(f"{where}: the placement puts a contact {placed.max():.3f} mm off the "
                                        f"gripper's, the best rigid fit {best.max():.3f} mm")
            if pos_tol > 0:
                off = (placed if pl.get("fit", "best") == "best" else best).max()
                if off > pos_tol * (1 + 1e-9):
                    raise VerificationError(f"{where}: a contact is {off:.3f} mm off the gripper's "
                                            f"(matches.position_tolerance_mm = {pos_tol})")
            if len(faces) != len(contacts) or len(pts) != len(contacts):
                raise VerificationError(f"{where}: {len(faces)} faces and {len(pts)} points for "
                                        f"{len(contacts)} clamps")
            for k, ang in enumerate(axis_angles(t, nrm, axes)):
                if ang > cone + CONE_SLACK_DEG:
                    raise VerificationError(
                        f"{where}: clamp {k} axis is {ang:.2f} deg off (friction cone {cone:.2f} deg)")
            checked += 1
    return checked
