"""One function per engine stage: the deck's context (every number it uses), rendered from templates/<engine>/.

    compaction_deck(...)     six walls move inwards (Section 4.1)
    stabilisation_deck(...)  bonded body, no walls (Section 4.2)
    compression_deck(...)    two end walls move towards each other (Section 4.3)
    tension_deck(...)        direct tension: the end layers (grips) move apart

fragmentation.breakage = "strength" (LAMMPS, bpm/rotational): the loading decks break bonds (breakage_context).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from demspec.generator import estimates, physics
from demspec.generator.render import render_to
from demspec.generator.scenario import scenario_hash
from demspec.generator.walls import inward_direction, wall_axis
from demspec.layout import END_WALLS, WALLS, mesh_name
from demspec.pipeline import STAGE_WALLS

BASE_COLUMNS = ["time_s", "ke_translational_J", "ke_rotational_J", "n_contacts"]
BBOX_COLUMNS = ["xmin_m", "xmax_m", "ymin_m", "ymax_m", "zmin_m", "zmax_m"]
#: the bounding box of the held body (the particles without the loose ones, generator.loose): stabilisation only
HELD_BBOX_COLUMNS = ["held_" + c for c in BBOX_COLUMNS]


def wall_columns(names) -> list[str]:
    """thermo.csv columns of the walls `names`: wall_<w>_position_m, wall_<w>_force_N."""
    return [c for w in names for c in (f"wall_{w}_position_m", f"wall_{w}_force_N")]


def _pair_table(n_types: int, particle_value: float, wall_value: float) -> list[list[float]]:
    table = np.full((n_types, n_types), particle_value, dtype=float)
    table[-1, :] = table[:, -1] = wall_value
    return table.tolist()


def processor_grid(box: dict) -> str:
    """The engine's `processors` grid: slabs along z when z is the long axis by 2x or more (the paper's 1:1:4 box).

    The walls move inwards symmetrically and the free body sits in the middle, so slabs cut at fixed planes stay
    equally loaded (LIGGGHTS 3.8 has no fix balance). Slabs stay thicker than the ghost cutoff (2 R_max + skin)
    up to box.z / cutoff ranks (~20 for the paper's poly); other boxes let the engine choose ("* * *")."""
    return "1 1 *" if box["z"] >= 2.0 * max(box["x"], box["y"]) else "* * *"


def dt_source(scenario: dict) -> str:
    """Where the stage's dt comes from, in words (deck headers, demspec info)."""
    if scenario["speed"]["preset"] == "fast":
        return f"speed.preset = fast: {scenario['speed']['dt_fraction']:g} x the critical step"
    if scenario["timestep"]["dt"] > 0:
        return "timestep.dt"
    return f"Eq. (14), beta = {scenario['timestep']['beta']:g}"


def tangential_law(material: dict) -> dict:
    """The LAMMPS tangential sub-model of the contacts (material.tangential_model).

    "linearised": `linear_history` with the constant k_t sqrt(h_ref) of Eq. (8) per type pair (the kt table).
    "mindlin": `mindlin` k_m: LAMMPS's force is k_m a xi with the contact radius a = sqrt(R_ij h) (hooke normal
    model; R_ij = R_i at a wall), and Eq. (8) with Eq. (10) is F_t = 8/3 G sqrt(R_ij)/(2 - nu) sqrt(h) xi, so
    k_m = 8/3 G/(2 - nu) [Pa], the same for every pair: Eq. (10) evaluated at R_ij = 1 m.
    """
    if material["tangential_model"] == "mindlin":
        k_m = float(physics.tangential_stiffness(material["youngs_modulus"], material["poisson_ratio"], 1.0))
        return {"model": "mindlin", "style": "mindlin", "mindlin_k": k_m}  # Eq. (10), N/m^1.5 at R = 1 m -> Pa
    return {"model": "linearised", "style": "linear_history", "mindlin_k": 0.0}


def common_context(scenario: dict, classes: physics.SizeClasses, n_particles: int, radii, stage: str) -> dict:
    """What every stage deck shares: system, contact tables, time step, output intervals."""
    material = scenario["material"]
    n_types = classes.count + 1
    table = physics.stiffness_table(classes, material)
    dt = estimates.stage_time_step(scenario, float(np.min(radii)))
    g = np.asarray(scenario["gravity"]["acceleration"], float)
    g_mag = float(np.linalg.norm(g))
    r_min, r_max = float(np.min(radii)), float(np.max(radii))
    return {
        "stage": stage,
        "scenario": scenario,
        "scenario_hash": scenario_hash(scenario),
        "n_particles": n_particles,
        "n_classes": classes.count,
        "n_types": n_types,
        "wall_type": n_types,
        "size_class_bound": classes.bound,
        "dt": dt,
        "dt_source": dt_source(scenario),
        "speed": scenario.get("speed_resolution", {"preset": scenario["speed"]["preset"]}),
        "kn": table["kn"],
        "kt": table["kt"],
        "gamman": _pair_table(n_types, material["damping_normal"], material["damping_normal"]),
        "gammat": _pair_table(n_types, material["damping_tangential"], material["damping_tangential"]),
        "friction": _pair_table(n_types, material["friction"], material["friction_wall"]),
        "tangential": tangential_law(material),
        "gravity": {"magnitude": g_mag, "direction": (g / g_mag).tolist()} if g_mag > 0 else None,
        "skin": 0.25 * r_min,
        "processors": processor_grid(scenario["box"]),
        "contact_skin": physics.contact_skin(r_max),   # the engine's contact count: physics.TOUCH_TOLERANCE
        "comm_cutoff": 2.0 * r_max + 0.25 * r_min,
        "atom_style": "granular",
        "bond_style": "",
        "exclude_contacts": False,
        "breakage": None,                  # fragmentation.breakage = "strength": breakage_context (loading decks)
        "bounding_box": False,
        "bond_model": "central",
        "integrator": "nve/sphere",
        "restart_file": "",
        # dumps at full precision: the next stage and the geometric contact count read them (default %g is 6 digits)
        "state_columns": "id type x y z radius vx vy vz omegax omegay omegaz",
        "state_format": '"%d %d' + " %.17g" * 10 + '"',
        "thermo_interval": scenario["output"]["thermo_interval"],
        "dump_interval": scenario["output"]["dump_interval"],
    }


def compaction_deck(scenario: dict, classes: physics.SizeClasses, radii, solid_volume: float, deck_path: Path,
                    data_file: str, mesh_dir: str) -> dict:
    """Render in.compaction: six mesh walls, each moving inwards at its axis speed, stopped by the scenario's rule."""
    box = scenario["box"]
    c = scenario["compaction"]
    ctx = common_context(scenario, classes, len(radii), radii, "compaction")
    walls = []
    for name in WALLS:
        axis = wall_axis(name)
        speed = inward_direction(name) * c["wall_velocity"][axis]
        velocity = [0.0, 0.0, 0.0]
        velocity[axis] = speed
        position = 0.0 if name.endswith("lo") else box["xyz"[axis]]
        u, v = [("xyz"[i]) for i in range(3) if i != axis]
        walls.append({"name": name, "axis": axis, "mesh": f"{mesh_dir}/{mesh_name(name)}", "velocity": velocity,
                      "speed": speed, "position": position,
                      "area_expression": f"(v_wall_{u}hi_position_m-v_wall_{u}lo_position_m)*"
                                         f"(v_wall_{v}hi_position_m-v_wall_{v}lo_position_m)"})
    duration = physics.compaction_duration(scenario, solid_volume)
    steps = physics.steps(duration, ctx["dt"])
    if c["stop"] == "time":
        stop_description = f"time: {c['time']:g} s"
    elif c["stop"] == "density":
        stop_description = (f"packing density {c['target_density']:g}, reached at t = {duration:.6g} s "
                            "(walls at constant speed: solid volume / box volume is known in advance)")
    else:
        stop_description = (f"mean side-wall pressure >= {c['target_pressure']:g} Pa, checked every "
                            f"{ctx['thermo_interval']} steps, at most {c['max_time']:g} s")
    unload = None
    if c["unload"] == "pressure":
        # the walls retrace their compaction paths at the same speeds; the cap is the compaction's own step count
        unload = {"pressure": c["unload_pressure"], "max_steps": steps}
        stop_description += (f"; then unloading: the walls back off at the same speeds until the mean pressure on "
                             f"the six walls is <= {c['unload_pressure']:g} Pa (checked every "
                             f"{ctx['thermo_interval']} steps, at most {steps} steps)")
    ctx.update({
        "walls": walls,
        "data_file": data_file,
        "steps": steps,
        "unload": unload,
        "stop": c["stop"],
        "target_pressure": c["target_pressure"],
        "stop_description": stop_description,
        "thermo_columns": BASE_COLUMNS + wall_columns(STAGE_WALLS["compaction"]),
    })
    render_to(deck_path, scenario["engine"]["name"], "compaction.in.j2", ctx)
    return ctx


def bond_damping(scenario: dict, classes: physics.SizeClasses) -> dict | None:
    """Mass-proportional viscous damping F = -c m v for the bonded stages (fix viscous, per-type scale).

    Eq. (7) damps the bilateral springs with gamma_n m_ij v_n; LIGGGHTS harmonic bonds have no dashpot, so the
    bonded body would ring for ever. With fragmentation.bond_damping = "viscous" each particle of class k gets
    c m_k with c = fragmentation.bond_damping_rate [1/s] (0 = gamma_n / 2: for two equal particles m_ij = m/2).
    Unlike Eq. (7) it damps absolute velocity (also rigid drift); "none" switches it off.
    """
    f = scenario["fragmentation"]
    if f["bond_damping"] == "none":
        return None
    rate = f["bond_damping_rate"] or scenario["material"]["damping_normal"] / 2.0
    masses = physics.particle_mass(scenario["material"]["density"], classes.radii)
    gamma = rate * float(masses[0])
    return {"rate": rate, "gamma": gamma, "scale": [(t + 1, float(masses[t] / masses[0])) for t in range(1, classes.count)]}


def bonded_context(scenario: dict, classes: physics.SizeClasses, radii, stage: str, data_file: str,
                   n_bonds: int, longest_bond: float) -> dict:
    """What the bonded stages add to the common context: hybrid atom style, harmonic bonds, contact handling."""
    ctx = common_context(scenario, classes, len(radii), radii, stage)
    breakage = scenario["fragmentation"]["breakage"] == "strength"
    factor = physics.bonded_time_step_factor(scenario)   # bonds stiffer than the contacts: a smaller step
    if factor < 1.0:
        ctx["dt"] *= factor
        ctx["dt_source"] += (f", x {factor:.4g} = sqrt(E / E_b) for bonds stiffer than the contacts "
                             f"(fragmentation.bond_youngs_modulus)")
    ctx.update({
        "atom_style": "hybrid granular molecular",
        "bond_style": "harmonic",
        "data_file": data_file,
        # with breakage the contacts inside the body are excluded by bond (special_bonds lj 0 1 1 alone), so that a
        # broken or never-bonded pair has its Hooke contact; without, the whole body (today's decks, bit-identical)
        "exclude_contacts": scenario["fragmentation"]["contacts"] == "exclude" and not breakage,
        "bounding_box": True,
        "n_bonds": n_bonds,
        "viscous": bond_damping(scenario, classes),
        "remove_rigid_motion": scenario["fragmentation"]["remove_rigid_motion"] == "yes",
        "release_at_rest": scenario["fragmentation"]["release_velocities"] == "zero",
        # fragmentation.bond_model = "rotational" (LAMMPS only): bpm/rotational bonds turn the particles, whose
        # orientations fix nve/bpm/sphere integrates
        "bond_model": scenario["fragmentation"]["bond_model"],
        "integrator": "nve/bpm/sphere" if scenario["fragmentation"]["bond_model"] == "rotational" else "nve/sphere",
        # bonds must survive on several MPI ranks: ghosts out to the longest bond (docs/engines.md)
        "comm_cutoff": max(ctx["comm_cutoff"], longest_bond * 1.05 + ctx["skin"]),
    })
    return ctx


def stabilisation_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                       n_bonds: int, longest_bond: float, loose_ids=(), bond_energy_scale: float | None = None
                       ) -> dict:
    """Render in.stabilisation: the bonded body, no walls, for fragmentation.stabilisation_time. loose_ids (1-based,
    generator.loose): loose particles the body keeps; the deck then also reports the held body's bounding box
    (thermo columns held_xmin_m..held_zmax_m), the headline distortion's. With fragmentation.stabilisation_stop =
    "settled" the deck runs in chunks of output.thermo_interval steps until the vibration energy (kinetic,
    translational + rotational, plus the bonds' elastic energy: the kinetic energy alone swings to near zero every
    half period of the body's ringing) is below settled_fraction x bond_energy_scale [J]
    (physics.bond_energy_scale), at most stabilisation_time."""
    ctx = bonded_context(scenario, classes, radii, "stabilisation", data_file, n_bonds, longest_bond)
    f = scenario["fragmentation"]
    rng = np.random.default_rng(scenario["seed"])
    n_sampled = min(f["trajectory_particles"], len(radii))
    sampled = np.sort(rng.choice(len(radii), size=n_sampled, replace=False)) + 1 if n_sampled else []
    steps = physics.steps(f["stabilisation_time"], ctx["dt"])
    ctx.update({
        "steps": steps,
        "sampled_ids": [int(i) for i in sampled] or [1],
        "trajectory_interval": max(1, min(ctx["thermo_interval"], steps // 200 or 1)),
        "thermo_columns": BASE_COLUMNS + ["bond_energy_J"] + BBOX_COLUMNS + (HELD_BBOX_COLUMNS if loose_ids else []),
        "loose_ids": [int(i) for i in loose_ids],
        "settled": None,
    })
    if f["stabilisation_stop"] == "settled":
        if bond_energy_scale is None:
            raise ValueError("stabilisation_stop = settled needs the bond energy scale")
        ctx["settled"] = {"threshold_J": f["settled_fraction"] * bond_energy_scale, "fraction": f["settled_fraction"],
                          "scale_J": bond_energy_scale}
    render_to(deck_path, scenario["engine"]["name"], "stabilisation.in.j2", ctx)
    return ctx


BROKEN_BOND_COLUMNS = ("id1", "id2", "time", "x", "y", "z", "x/ref", "y/ref", "z/ref")   # bond style store/local
BROKEN_BOND_NAMES = ("id1", "id2", "time", "x", "y", "z", "xref", "yref", "zref")       # broken_bonds.dump header
QUATERNION_COLUMNS = ("quatw", "quati", "quatj", "quatk")                              # particles.dump, breakage


def breakage_context(scenario: dict, radii, interval: int, force_expression: str) -> dict | None:
    """What a loading deck needs to break bonds (fragmentation.breakage = "strength"; None otherwise).

    interval [steps]: the bond style's store/local interval = the `dump local` interval of broken_bonds.dump = the
    fix halt check of compression.stop = "post_peak" (LAMMPS clears the records every interval, and the run must
    end on such a step or the last breaks are lost), the thermo interval. force_expression: the axial force [N]
    the post-peak stop follows (a LAMMPS equal-style formula of the wall or grip force variables).
    The limits (generator.bonds.bond_strength_limits) of the smallest and largest bond go into the deck header.
    """
    from demspec.generator.bonds import bond_strength_limits

    f, c = scenario["fragmentation"], scenario["compression"]
    if f["breakage"] != "strength":
        return None
    r = np.array([float(np.min(radii)), float(np.max(radii))])
    lim = bond_strength_limits(r, r, f["bond_tensile_strength"], f["bond_shear_strength"], f["bond_radius_ratio"])
    return {
        "interval": int(interval),
        "store_columns": " ".join(BROKEN_BOND_COLUMNS),
        "names": list(BROKEN_BOND_NAMES),
        "quaternions": list(QUATERNION_COLUMNS),
        "limits": {k: [float(v) for v in lim[k]] for k in ("r_b", "f_rc", "f_sc", "tau_bc", "tau_tc")},
        "stop": c["stop"],
        "ratio": c["post_peak_ratio"],
        "force_expression": force_expression,
    }


#: axial strain [-] between two thermo rows (and broken-bond records) of a loading stage with breakage: a peak near
#: 1e-3 of strain (the paper's poly specimen) gets ~50 rows before it, and modulus_trust asks for 20 loaded rows
FAILURE_ROW_STRAIN = 2.0e-5


def failure_row_interval(scenario: dict, length: float, dt: float, thermo_interval: int) -> int:
    """The thermo interval [steps] of a loading stage with breakage: at most output.thermo_interval, and at most the
    steps in which the two ends (each at compression.wall_velocity v [m/s]) strain the length L [m] by
    FAILURE_ROW_STRAIN: n = floor(FAILURE_ROW_STRAIN L / (2 v dt))."""
    v = scenario["compression"]["wall_velocity"]
    n = int(FAILURE_ROW_STRAIN * length / (2.0 * v * dt))
    return max(1, min(int(thermo_interval), n))


def _breakage_steps(steps: int, interval: int) -> int:
    """The stage's steps rounded up to a whole number of breakage intervals (the run ends on a dump local step)."""
    return -(-steps // interval) * interval


def _loading_columns(stage: str, breakage: dict | None) -> list[str]:
    columns = BASE_COLUMNS + ["bond_energy_J"] + wall_columns(STAGE_WALLS[stage]) + BBOX_COLUMNS
    return columns + (["n_bonds", "n_bonds_broken", "n_atoms"] if breakage else [])


def compression_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                     n_bonds: int, longest_bond: float, body_lo, body_hi, mesh_dir: str,
                     rest_state: dict | None = None, loose_ids=(), stage: str = "compression",
                     extra: dict | None = None) -> dict:
    """Render in.compression: end walls start just off the body's ends and move towards each other.

    Each wall starts `wall_gap` = 1 % of the smallest radius away from the body and moves at
    compression.wall_velocity; the stage ends when the axial strain (both walls together) reaches final_strain.
    rest_state (LAMMPS BPM only): {"dump": path, "step": timestep} of the bonding positions, loaded for one force
    computation so that BPM stores the fragmentation rest lengths (the LIGGGHTS decks write r0 into the data file).
    loose_ids (1-based, generator.loose): loose particles the body keeps; the end walls then act on the held
    particles only, and the deck also reports the held body's bounding box (held_xmin_m..), which the axial strain
    and the cross-section of E are measured on.
    stage, extra: another stage of the same end walls (the Brazilian test, generator.brazilian), its deck
    templates/<engine>/<stage>.in.j2 with `extra` added to the context.
    """
    from demspec.generator.walls import write_wall_meshes

    ctx = bonded_context(scenario, classes, radii, stage, data_file, n_bonds, longest_bond)
    c = scenario["compression"]
    lo, hi = np.asarray(body_lo, float), np.asarray(body_hi, float)
    length = float(hi[2] - lo[2])
    gap = physics.compression_wall_gap(float(np.min(radii)))
    margin = 0.25 * (hi - lo)
    margin[2] = 0.0
    wall_lo = lo - margin - np.array([0, 0, gap])
    wall_hi = hi + margin + np.array([0, 0, gap])
    write_wall_meshes(Path(deck_path).parent / mesh_dir, wall_lo, wall_hi, walls=END_WALLS)
    steps = physics.steps(physics.compression_duration(scenario, length, gap), ctx["dt"])
    walls = []
    for name, position, speed in (("zlo", wall_lo[2], c["wall_velocity"]), ("zhi", wall_hi[2], -c["wall_velocity"])):
        walls.append({"name": name, "axis": 2, "mesh": f"{mesh_dir}/{mesh_name(name)}", "velocity": [0.0, 0.0, speed],
                      "speed": speed, "position": float(position)})
    if scenario["fragmentation"]["breakage"] == "strength":
        ctx["thermo_interval"] = failure_row_interval(scenario, length, ctx["dt"], ctx["thermo_interval"])
    breakage = breakage_context(scenario, radii, ctx["thermo_interval"],
                                "(abs(v_wall_zlo_force_N)+abs(v_wall_zhi_force_N))/2")
    ctx.update({
        "walls": walls,
        "steps": _breakage_steps(steps, breakage["interval"]) if breakage else steps,
        "wall_gap": gap,
        "specimen_length": length,
        "rest_state": rest_state,
        "dump_interval": physics.compression_dump_interval(scenario, length, ctx["dt"]),
        # bpm/rotational keeps its reference state (and the particles their orientations) only in a restart:
        # the rotational compression starts from the stabilisation's (specimen.data is then unused)
        "restart_file": "../stabilisation/final.restart" if ctx["bond_model"] == "rotational" else "",
        "breakage": breakage,
        "thermo_columns": _loading_columns(stage, breakage) + (HELD_BBOX_COLUMNS if loose_ids else []),
        "loose_ids": [int(i) for i in loose_ids],
        **(extra or {}),
    })
    render_to(deck_path, scenario["engine"]["name"], f"{stage}.in.j2", ctx)
    return ctx


def tension_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                 n_bonds: int, longest_bond: float, body_lo, body_hi, rest_state: dict | None = None) -> dict:
    """Render in.tension: direct tension (test.kind = "direct_tension"; YADE's uniax.py).

    The grips are the particles whose centre lies within physics.grip_thickness = 2 R_max of each end of the body
    (z below body_lo + 2 R_max: grip zlo; above body_hi - 2 R_max: grip zhi). Each grip moves rigidly (fix move:
    no rotation) outwards at compression.wall_velocity; the rest of the body is integrated. The thermo columns
    wall_<g>_position_m are the grips' inner planes (body end -/+ 2 R_max, moving with the grip), so their
    distance is the free length L_f that stretches; wall_<g>_force_N is the z force the body exerts on grip g (sum
    of the forces on its particles: the bonds inside a grip cancel): < 0 at zhi and > 0 at zlo in tension, the
    same convention as the compression's end walls (the force the specimen exerts on the wall, along +z). The
    stage ends at an axial strain final_strain of L_f (or, compression.stop = "post_peak", past the peak).
    """
    ctx = bonded_context(scenario, classes, radii, "tension", data_file, n_bonds, longest_bond)
    c = scenario["compression"]
    lo, hi = np.asarray(body_lo, float), np.asarray(body_hi, float)
    grip = physics.grip_thickness(float(np.max(radii)))
    planes = (float(lo[2] + grip), float(hi[2] - grip))
    free_length = planes[1] - planes[0]
    if free_length <= 0:
        raise ValueError(f"the body ({hi[2] - lo[2]:g} m long) is shorter than its two grips (2 x {grip:g} m)")
    steps = physics.steps(physics.tension_duration(scenario, free_length), ctx["dt"])
    walls = [{"name": name, "axis": 2, "velocity": [0.0, 0.0, speed], "speed": speed, "position": position}
             for name, position, speed in (("zlo", planes[0], -c["wall_velocity"]), ("zhi", planes[1], c["wall_velocity"]))]
    if scenario["fragmentation"]["breakage"] == "strength":
        ctx["thermo_interval"] = failure_row_interval(scenario, free_length, ctx["dt"], ctx["thermo_interval"])
    breakage = breakage_context(scenario, radii, ctx["thermo_interval"], "(v_wall_zlo_force_N-v_wall_zhi_force_N)/2")
    ctx.update({
        "walls": walls,
        "grip_thickness": grip,
        "free_length": free_length,
        "specimen_length": float(hi[2] - lo[2]),
        "steps": _breakage_steps(steps, breakage["interval"]) if breakage else steps,
        "rest_state": rest_state,
        "dump_interval": physics.compression_dump_interval(scenario, free_length, ctx["dt"]),
        "restart_file": "../stabilisation/final.restart" if ctx["bond_model"] == "rotational" else "",
        "breakage": breakage,
        "thermo_columns": _loading_columns("tension", breakage),
    })
    render_to(deck_path, scenario["engine"]["name"], "tension.in.j2", ctx)
    return ctx
