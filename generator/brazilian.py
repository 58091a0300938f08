"""The Brazilian test's deck (test.kind = "brazilian"): a disc ([specimen] shape = "disc", axis y, diameter D,
thickness t; generator.shapes) loaded across its diameter along z between the two planar end walls zlo and zhi,
which start just off the disc and move towards each other at compression.wall_velocity, as in uniaxial compression
(generator.decks.compression_deck renders it from templates/lammps/brazilian.in.j2).

The deck needs breakable bonds (fragmentation.breakage = "strength", LAMMPS bpm/rotational; the scenario's checks
refuse the rest): its result is the peak load P [N] at which the disc splits. compression.stop = "post_peak" stops
the run once the load has fallen below compression.post_peak_ratio x its peak, armed only once more bonds have
broken than SPLIT_ARM_FRACTION of the bonds that cross the loaded diameter at bonding (split_arm): a split through
the diameter breaks all of those, a contact crushed under a wall a few, and the first load drop of a granular disc
is such a contact event. compression.final_strain caps the walls' approach at final_strain x the disc's length
along z. The walls' friction is compression.platen_friction (the particles against the platens; the compaction's
walls keep material.friction_wall): frictionless walls let the disc roll, since the two particles that touch
them first are not on one diameter and their loads make a couple about the axis y (the D = 100 mm poly disc
turned at up to 17 rad/s and the load fell back to 0 before a bond broke, docs/results); with friction mu the
walls hold it while the contacts' offset across the load is below ~mu D.

compression.jaw_angle 2 alpha > 0 replaces the walls by two curved jaws (ISRM 1978's loading jaws, a contact arc of
2 alpha): the disc's rim particles under the arc at each end of the loaded diameter (jaw_ids) are moved rigidly
towards the centre (fix move, as direct tension's grips), the load is the z force the disc exerts on them, and the
tensile stress at the centre is arc_factor(2 alpha) x 2 P / (pi D t) (Hondros 1959).

The splitting tensile strength (postprocess.brazilian): sigma_t = 2 P / (pi D t) [Pa], P [N], D and t [m] the
nominal diameter and thickness (Hondros's elastic solution for a diametral line load, ISRM 1978).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from demspec.generator import physics, shapes
from demspec.generator.decks import compression_deck


#: the post-peak stop of the Brazilian test is armed once more bonds have broken than this fraction of the bonds
#: that cross the loaded diameter at bonding: a split along the whole diameter breaks them all (1), a crushed wall
#: contact of the poly disc a few (2 of ~250 stopped the D = 50 mm disc on its first load drop, docs/results)
SPLIT_ARM_FRACTION = 0.5


def crossing_bonds(positions, pairs, centre_x: float) -> int:
    """The bonds that cross the loaded diameter: the plane x = centre_x [m] through the disc's axis (y) and the load
    axis (z); pairs are 0-based rows of positions [m]. A bond crosses when its two centres lie on either side."""
    x = np.asarray(positions, dtype=float)[:, 0] - float(centre_x)
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return int(np.count_nonzero(x[p[:, 0]] * x[p[:, 1]] < 0.0))


def split_arm(n_crossing: int) -> int:
    """The broken-bond count [-] the post-peak stop waits for: floor(SPLIT_ARM_FRACTION x n_crossing); the stop
    is armed once more bonds than this have broken (0: after the first break, the rule of the other tests)."""
    return int(math.floor(SPLIT_ARM_FRACTION * max(int(n_crossing), 0)))


def arc_factor(jaw_angle_deg: float) -> float:
    """k = (sin 2 alpha - alpha) / alpha [-] of a disc loaded by a uniform radial pressure over the arc 2 alpha at each
    end of a diameter (Hondros 1959): the tensile stress at the centre is k x 2 P / (pi D t), P ~ p alpha D t the
    load [N]; k -> 1 as alpha -> 0 (the line load). 2 alpha = 20 deg: 0.960; 30 deg: 0.910."""
    a = math.radians(jaw_angle_deg) / 2.0
    return 1.0 if a <= 0.0 else (math.sin(2.0 * a) - a) / a


def jaw_ids(ids, positions, radii, centre, diameter: float, jaw_angle_deg: float, exclude=()) -> dict:
    """The particles each curved jaw grips: the disc's outer layer, centres within R_max (the largest radius) of the
    rim r = D / 2, under the arc of 2 alpha about each end of the loaded diameter (the angle of the centre from the
    +z or -z axis in the x-z plane <= alpha). {"zlo": [...], "zhi": [...]} of ids (loose ids excluded); positions [m]."""
    x = np.asarray(positions, dtype=float) - np.asarray(centre, dtype=float)
    r = np.hypot(x[:, 0], x[:, 2])
    depth = float(np.max(radii))
    rim = r >= diameter / 2.0 - depth
    off = np.arctan2(np.abs(x[:, 0]), np.abs(x[:, 2]))           # angle from the z axis [rad]
    under = off <= math.radians(jaw_angle_deg) / 2.0
    ids = np.asarray(ids, dtype=np.int64)
    ok = ~np.isin(ids, np.asarray(list(exclude), dtype=np.int64))
    return {"zlo": [int(i) for i in ids[rim & under & (x[:, 2] < 0) & ok]],
            "zhi": [int(i) for i in ids[rim & under & (x[:, 2] > 0) & ok]], "depth": depth}


def brazilian_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                   n_bonds: int, longest_bond: float, body_lo, body_hi, mesh_dir: str,
                   rest_state: dict | None = None, loose_ids=(), n_crossing: int = 0,
                   jaws: dict | None = None) -> dict:
    """Render in.brazilian (the end walls of compression_deck on the disc); the context adds `disc` (D, t, the
    equation of sigma_t) and `split` (n_crossing, the bonds that cross the loaded diameter at bonding:
    crossing_bonds; the post-peak stop's arming count split_arm) and `jaws` (compression.jaw_angle > 0: the ids of
    jaw_ids, gripped and moved rigidly instead of the planar walls; None: the walls)."""
    spec = shapes.specimen(scenario)
    disc = {"diameter": spec["diameter"], "thickness": spec["thickness"],
            "centre": shapes.box_centre(scenario["box"]).tolist(),
            "equation": "sigma_t = 2 P / (pi D t) [Pa], P = the peak of the mean end-wall force [N]"}
    angle = float(scenario["compression"].get("jaw_angle", 0.0))
    if angle > 0.0:
        if not jaws or not jaws.get("zlo") or not jaws.get("zhi"):
            raise ValueError(f"compression.jaw_angle = {angle:g} deg: a jaw grips no particle (the disc's rim under "
                             "the arc holds none)")
        jaws = {**jaws, "angle_deg": angle, "k": arc_factor(angle)}
    else:
        jaws = None
    if jaws:
        disc["equation"] = (f"sigma_t = k 2 P / (pi D t) [Pa], k = (sin 2 alpha - alpha) / alpha = {jaws['k']:.6g} "
                            "(Hondros 1959), P = the peak of the mean jaw force [N]")
    split = {"crossing_bonds": int(n_crossing), "arm_broken": split_arm(n_crossing), "fraction": SPLIT_ARM_FRACTION}
    return compression_deck(scenario, classes, radii, deck_path, data_file, n_bonds, longest_bond, body_lo, body_hi,
                            mesh_dir, rest_state=rest_state, loose_ids=loose_ids, stage="brazilian",
                            extra={"disc": disc, "split": split,
                                   "platen_friction": float(scenario["compression"]["platen_friction"]),
                                   "jaws": jaws})
