"""The Brazilian test's deck (test.kind = "brazilian"): a disc ([specimen] shape = "disc", axis y, diameter D,
thickness t; generator.shapes) loaded across its diameter along z between the two planar end walls zlo and zhi,
which start just off the disc and move towards each other at compression.wall_velocity, as in uniaxial compression
(generator.decks.compression_deck renders it from templates/lammps/brazilian.in.j2).

The deck needs breakable bonds (fragmentation.breakage = "strength", LAMMPS bpm/rotational; the scenario's checks
refuse the rest): its result is the peak load P [N] at which the disc splits. compression.stop = "post_peak" stops
the run once the load has fallen below compression.post_peak_ratio x its peak; compression.final_strain caps the
walls' approach at final_strain x the disc's length along z.

The splitting tensile strength (postprocess.brazilian): sigma_t = 2 P / (pi D t) [Pa], P [N], D and t [m] the
nominal diameter and thickness (Hondros's elastic solution for a diametral line load, ISRM 1978).
"""
from __future__ import annotations

from pathlib import Path

from demspec.generator import physics, shapes
from demspec.generator.decks import compression_deck


def brazilian_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                   n_bonds: int, longest_bond: float, body_lo, body_hi, mesh_dir: str,
                   rest_state: dict | None = None, loose_ids=()) -> dict:
    """Render in.brazilian (the end walls of compression_deck on the disc); the context adds `disc` (D, t, the
    equation of sigma_t)."""
    spec = shapes.specimen(scenario)
    disc = {"diameter": spec["diameter"], "thickness": spec["thickness"],
            "centre": shapes.box_centre(scenario["box"]).tolist(),
            "equation": "sigma_t = 2 P / (pi D t) [Pa], P = the peak of the mean end-wall force [N]"}
    return compression_deck(scenario, classes, radii, deck_path, data_file, n_bonds, longest_bond, body_lo, body_hi,
                            mesh_dir, rest_state=rest_state, loose_ids=loose_ids, stage="brazilian",
                            extra={"disc": disc})
