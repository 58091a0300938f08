"""Specimen shapes ([specimen] shape = "prism" | "cylinder" | "disc"): the geometry, the checks of a scenario's shape
and the carving of the compacted packing at fragmentation.

    prism     the compacted box itself (the default: nothing is carved, every result as before)
    cylinder  specimen.diameter D, specimen.height H, axis along z (the load axis of uniaxial compression and
              direct tension: planar end walls or grips on its two flat ends)
    disc      specimen.diameter D, specimen.thickness t, axis along y (the Brazilian test loads it across the
              diameter that lies along z, between the two planar end walls zlo and zhi)

Placement: the shape is centred on the centre of the box, (box.x/2, box.y/2, box.z/2). Each compaction wall pair
moves inwards at one speed, so that point is the centre of the compacted box too.

Carving (run at fragmentation, before the bonds are made): a particle is kept when its CENTRE lies inside the
shape (the shape's boundary included), so the kept particles stand out of the nominal surface by up to one radius
and the solid per nominal volume is that of the compacted packing. The compacted box must contain the shape:
checked at validation against the smallest box the compaction can leave (box minus 2 v t of each wall pair, t the
compaction's length or its upper bound), and again at fragmentation against the compacted body.

Imports nothing of demspec above the generator; scipy only where the contact count needs it.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from demspec.errors import ScenarioError

SHAPES = ("prism", "cylinder", "disc")
#: the [specimen] length keys each shape needs (> 0); the others must stay 0
SHAPE_KEYS = {"prism": (), "cylinder": ("diameter", "height"), "disc": ("diameter", "thickness")}
#: the axis of each round shape (0 = x, 1 = y, 2 = z)
SHAPE_AXIS = {"cylinder": 2, "disc": 1}


def specimen(s: dict) -> dict:
    """The scenario's [specimen] table with every key (a scenario written before shapes existed: a prism)."""
    spec = dict((s or {}).get("specimen") or {})
    spec.setdefault("shape", "prism")
    for key in ("diameter", "height", "thickness"):
        spec[key] = float(spec.get(key, 0.0) or 0.0)
    return spec


def is_carved(s: dict) -> bool:
    return specimen(s)["shape"] != "prism"


def box_centre(box: dict) -> np.ndarray:
    """Where the shape is centred [m]: the centre of the box (and of the compacted box)."""
    return np.array([box["x"], box["y"], box["z"]], dtype=float) / 2.0


def extent(spec: dict) -> np.ndarray | None:
    """The shape's lengths along x, y, z [m] (None for the prism: the compacted box itself)."""
    if spec["shape"] == "cylinder":
        return np.array([spec["diameter"], spec["diameter"], spec["height"]])
    if spec["shape"] == "disc":
        return np.array([spec["diameter"], spec["thickness"], spec["diameter"]])
    return None


def volume(spec: dict) -> float | None:
    """Nominal volume [m^3]: cylinder pi D^2 H / 4, disc pi D^2 t / 4 (None for the prism)."""
    if spec["shape"] == "cylinder":
        return math.pi * spec["diameter"] ** 2 * spec["height"] / 4.0
    if spec["shape"] == "disc":
        return math.pi * spec["diameter"] ** 2 * spec["thickness"] / 4.0
    return None


def loading_area(spec: dict) -> float | None:
    """The cross-section A0 [m^2] normal to the load axis z of a uniaxial test: cylinder pi D^2 / 4 (the nominal cut,
    whose solid fraction is the compacted packing's); None for the prism (its bounding box, as before) and the disc
    (loaded across its diameter: the Brazilian test has its own stress, postprocess.brazilian)."""
    if spec["shape"] == "cylinder":
        return math.pi * spec["diameter"] ** 2 / 4.0
    return None


def inside(positions, spec: dict, centre) -> np.ndarray:
    """Boolean per particle: its centre lies inside the shape (boundary included); all True for the prism."""
    x = np.asarray(positions, dtype=float) - np.asarray(centre, dtype=float)
    if spec["shape"] == "prism":
        return np.ones(len(x), dtype=bool)
    axis = SHAPE_AXIS[spec["shape"]]
    across = [a for a in range(3) if a != axis]
    half = spec["height"] / 2.0 if spec["shape"] == "cylinder" else spec["thickness"] / 2.0
    radius = spec["diameter"] / 2.0
    return ((x[:, across[0]] ** 2 + x[:, across[1]] ** 2 <= radius ** 2) & (np.abs(x[:, axis]) <= half))


def radial_coordinates(positions, spec: dict, centre) -> tuple[np.ndarray, np.ndarray]:
    """(distance from the axis [m], angle about it [rad]) of each position, for the round shapes."""
    x = np.asarray(positions, dtype=float) - np.asarray(centre, dtype=float)
    axis = SHAPE_AXIS[spec["shape"]]
    a, b = [k for k in range(3) if k != axis]
    return np.hypot(x[:, a], x[:, b]), np.arctan2(x[:, b], x[:, a])


# ---- the box the compaction leaves ----------------------------------------------------------------------------------

def smallest_compacted_box(s: dict) -> np.ndarray:
    """The smallest box [m] the compaction can leave: box - 2 v t per axis, t the compaction's length (time rule),
    its upper bound max_time (pressure rule) or the time to the target density (density rule, from the estimated
    solid volume): generator.estimates.compaction_duration_upper_bound."""
    from demspec.generator import estimates

    t = estimates.compaction_duration_upper_bound(s)
    box = np.array([s["box"]["x"], s["box"]["y"], s["box"]["z"]], dtype=float)
    return box - 2.0 * np.asarray(s["compaction"]["wall_velocity"], dtype=float) * t


def loading_length(s: dict, prism_length: float, radius_max: float) -> float:
    """The body's length along z [m] before the loading stage: the prism's (prism_length, the compacted box's), or
    the shape's own plus the particles standing out of its two ends (H + 2 R_max for a cylinder, D + 2 R_max for a
    disc), at most the prism's."""
    ext = extent(specimen(s))
    if ext is None:
        return prism_length
    return min(prism_length, float(ext[2]) + 2.0 * radius_max)


# ---- the checks of validation ---------------------------------------------------------------------------------------

def check(s: dict) -> None:
    """The [specimen] keys against each other, the box and the test kind (ScenarioError: one line naming the key,
    its value and what is allowed). Called by generator.scenario's cross-checks, before the test kind's engines."""
    spec = specimen(s)
    shape, kind = spec["shape"], s["test"]["kind"]
    for key in ("diameter", "height", "thickness"):
        need = key in SHAPE_KEYS[shape]
        if need and spec[key] <= 0:
            raise ScenarioError(f"specimen.{key}", spec[key], f"must be > 0 (m) when specimen.shape = '{shape}'")
        if not need and spec[key] != 0:
            users = [f"'{k}'" for k, v in SHAPE_KEYS.items() if key in v]
            raise ScenarioError(f"specimen.{key}", spec[key],
                                f"is a length of specimen.shape = {' or '.join(users)}; with shape = '{shape}' "
                                "it must be 0 (or left out)")
    _check_test_kind(s, spec, kind)
    ext = extent(spec)
    if ext is None:
        return
    room = smallest_compacted_box(s)
    for axis, (need, have) in enumerate(zip(ext, room)):
        if need > have * (1.0 + 1e-12):
            key = "height" if shape == "cylinder" and axis == 2 else "thickness" if shape == "disc" and axis == 1 \
                else "diameter"
            raise ScenarioError(f"specimen.{key}", spec[key],
                                f"the {shape} ({_lengths(spec)}) must fit in the compacted box "
                                f"{room[0]:.4g} x {room[1]:.4g} x {room[2]:.4g} m (box minus the walls' travel "
                                f"2 v t): {key} must be <= {have:.4g} m along {'xyz'[axis]}")


def _lengths(spec: dict) -> str:
    return ", ".join(f"{k} {spec[k]:g} m" for k in SHAPE_KEYS[spec["shape"]])


def _check_test_kind(s: dict, spec: dict, kind: str) -> None:
    shape, engine, breakage = spec["shape"], s["engine"]["name"], s["fragmentation"]["breakage"]
    if kind == "confined_compression" and shape != "prism":
        raise ScenarioError("specimen.shape", shape, "must be 'prism' with test.kind = 'confined_compression': a "
                                                     "confined cylinder needs a membrane (the side walls are planar)")
    if shape == "disc" and kind in ("uniaxial_compression", "direct_tension"):
        raise ScenarioError("test.kind", kind, "is not supported on a disc (its axis is y and the load is along z, "
                                               "across its diameter): use test.kind = 'brazilian', or "
                                               "specimen.shape = 'prism' or 'cylinder'")
    if kind != "brazilian" and float(s["compression"].get("jaw_angle", 0.0)) != 0.0:
        raise ScenarioError("compression.jaw_angle", s["compression"]["jaw_angle"],
                            "is the Brazilian test's: with test.kind = '" + kind + "' it must be 0 (or left out)")
    if kind == "brazilian":
        if shape != "disc":
            raise ScenarioError("test.kind", kind, f"needs specimen.shape = 'disc' (not '{shape}'): the Brazilian "
                                                   "test splits a disc loaded across a diameter")
        if engine != "lammps":
            raise ScenarioError("test.kind", kind, f"needs engine.name = 'lammps' (not '{engine}'): the disc must "
                                                   "crack, and LIGGGHTS 3.8 has no breakable bond style")
        if breakage != "strength":
            raise ScenarioError("test.kind", kind, "needs fragmentation.breakage = 'strength': its result is the "
                                                   "peak load at which the disc splits, and unbreakable bonds "
                                                   "have none")


# ---- carving at fragmentation ---------------------------------------------------------------------------------------

def carve(frame, s_box: dict, spec: dict):
    """The compacted frame's particles whose centre lies inside the shape: (kept frame, report).

    frame : a dump frame (runner.readers.Frame: a dataclass of 1-d columns sorted by id); the kept frame is the same
    dataclass with the kept rows. s_box : the scenario's [box] (the centre). The report (fragmentation.json
    "specimen") names the shape, its centre, the ids kept and carved away, and the contacts among the kept particles
    (|x_ij| < R_i + R_j, each pair once: the z_before of the carved body). StageError-worthy problems (the shape
    sticks out of the compacted body) raise ValueError."""
    from demspec.generator.bonds import find_bond_pairs

    centre = box_centre(s_box)
    x, r = frame.positions(), np.asarray(frame["radius"], dtype=float)
    lo, hi = (x - r[:, None]).min(axis=0), (x + r[:, None]).max(axis=0)
    ext = extent(spec)
    for axis in range(3):
        if centre[axis] - ext[axis] / 2.0 < lo[axis] - 1e-12 or centre[axis] + ext[axis] / 2.0 > hi[axis] + 1e-12:
            raise ValueError(f"specimen.shape = '{spec['shape']}' ({_lengths(spec)}) sticks out of the compacted body "
                             f"along {'xyz'[axis]} ({lo[axis]:.6g} to {hi[axis]:.6g} m): the compaction left a box "
                             "smaller than the shape")
    keep = inside(x, spec, centre)
    kept = dataclasses.replace(frame, natoms=int(keep.sum()),
                               columns={k: np.asarray(v)[keep] for k, v in frame.columns.items()})
    pairs, _ = find_bond_pairs(x[keep], r[keep], 1.0)
    ids = np.asarray(frame.ids)
    report = {"shape": spec["shape"], **{k: spec[k] for k in SHAPE_KEYS[spec["shape"]]},
              "axis": "xyz"[SHAPE_AXIS[spec["shape"]]], "centre_m": centre.tolist(),
              "volume_m3": volume(spec), "n_compacted": int(len(x)), "n_kept": int(keep.sum()),
              "n_contacts_kept": int(len(pairs)),
              "carved_ids": [int(i) for i in ids[~keep]],
              "rule": "kept: the particles whose centre lies inside the shape (centred on the box centre)"}
    return kept, report
