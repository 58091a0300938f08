"""The confined compression's deck (test.kind = "confined_compression"; docs/confined.md): six walls around the
stabilised body, the four side walls servo-held at sigma_3 = test.confining_stress (generator/servo.py).

Two phases in one deck:
1. consolidation (sigma_3 > 0): all six walls start on the body's faces (zero overlap) and servo to sigma_3
   (isotropic); it ends when every wall's stress is within servo.CONSOLIDATION_TOLERANCE of sigma_3 and the kinetic
   energy is below servo.consolidation_ke_limit, checked every output.thermo_interval steps, at most
   servo.consolidation_cap_steps;
2. loading: the end walls move towards each other at compression.wall_velocity each (as the uniaxial
   compression), the side walls keep sigma_3 on the current face area, to compression.final_strain (or, with
   breakage, compression.stop = "post_peak" on the deviatoric force).
At sigma_3 = 0 there is no consolidation and no servo (LIGGGHTS's servo refuses a zero target): the side walls stay
parked R_max off the body's faces and the deck is the uniaxial compression's loading.
The thermo column `phase` is 0 in the consolidation and 1 in the loading.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from demspec.generator import physics, servo
from demspec.generator.decks import (_breakage_steps, _loading_columns, bonded_context, breakage_context,
                                     failure_row_interval)
from demspec.generator.render import render_to
from demspec.generator.walls import inward_direction, wall_axis, wall_rectangle, stl_text
from demspec.layout import END_WALLS, SIDE_WALLS, WALLS, mesh_name

#: LIGGGHTS vel_max of the side walls as a multiple of K_v sigma_3 (the speed (S1) starts with): never reached
#: in normal operation, so both engines realise (S1) unclipped
SIDE_VEL_MAX_FACTOR = 10.0
#: LIGGGHTS's end walls in the loading: servo walls saturated at vel_max = compression.wall_velocity by a target
#: this many times E_est A_z (no axial force comes near it: their speed is wall_velocity (1 - F / F_t))
END_TARGET_FACTOR = 1.0e6


def _write_mesh(directory: Path, wall: str, lo, hi) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / mesh_name(wall)).write_text(stl_text(f"wall_{wall}", wall_rectangle(wall, lo, hi)))


def confined_deck(scenario: dict, classes: physics.SizeClasses, radii, deck_path: Path, data_file: str,
                  n_bonds: int, longest_bond: float, body_lo, body_hi, mesh_dir: str,
                  rest_state: dict | None = None, network_moduli=None, loose_ids=()) -> dict:
    """Render in.confined (see the module docstring). body_lo, body_hi [m]: the stabilised body's extent (particle
    surfaces). network_moduli: the bonds' E_est along x, y, z [Pa] (servo.network_modulus, Eq. S0; None:
    material.youngs_modulus). loose_ids (1-based, generator.loose): loose particles the body keeps; the walls then
    act on the held particles only (as in the uniaxial compression), body_lo/body_hi being the held body's extent.
    ValueError when the time step is too long for the servo (servo.SERVO_STEP_FRACTION_MAX)."""
    ctx = bonded_context(scenario, classes, radii, "confined", data_file, n_bonds, longest_bond)
    c, m = scenario["compression"], scenario["material"]
    sigma3 = float(scenario["test"]["confining_stress"])
    lo, hi = np.asarray(body_lo, float), np.asarray(body_hi, float)
    size = hi - lo
    r_min, r_max = float(np.min(radii)), float(np.max(radii))
    length = float(size[2])
    dt = ctx["dt"]
    solid = float(np.sum(physics.sphere_volume(np.asarray(radii, float))))
    volume = float(np.prod(size))
    phi = min(1.0, solid / volume)
    servoed = sigma3 > 0
    gap = 0.0 if servoed else physics.compression_wall_gap(r_min)
    park = 0.0 if servoed else r_max
    # the meshes reach 25 % beyond the body in their own plane (the body expands, the walls move)
    margin = 0.25 * size
    mesh_dir_path = Path(deck_path).parent / mesh_dir
    factor = 2.0 if scenario["fragmentation"]["contacts"] == "keep" else 1.0
    if network_moduli is None:
        e_est = [float(m["youngs_modulus"])] * 3
    else:
        e_est = [min(factor * float(e), factor * float(m["youngs_modulus"])) for e in network_moduli]
    gains = {name: servo.servo_gains(e_est[wall_axis(name)], m["density"], phi, float(size[wall_axis(name)]), dt)
             for name in WALLS}
    worst = max(g["step_fraction"] for g in gains.values())
    if servoed and worst > servo.SERVO_STEP_FRACTION_MAX:
        raise ValueError(f"dt / tau_s = {worst:.3g} > {servo.SERVO_STEP_FRACTION_MAX:g}: the body is too thin for "
                         f"its time step to be servo-held (docs/confined.md)")
    skin_speed = 0.5 * ctx["skin"] / (2.0 * dt)          # LIGGGHTS: vel_max < skin / (2 dt)
    walls = []
    for name in WALLS:
        a = wall_axis(name)
        sign = inward_direction(name)
        offset = (gap if name in END_WALLS else park)
        position = float((lo[a] - offset) if sign > 0 else (hi[a] + offset))
        mlo, mhi = lo - margin, hi + margin
        mlo[a] = mhi[a] = position
        _write_mesh(mesh_dir_path, name, mlo, mhi)
        com = (mlo + mhi) / 2.0
        u, v = [i for i in range(3) if i != a]
        axis = [0.0, 0.0, 0.0]
        axis[a] = float(sign)
        g = gains[name]
        k_v, t_i = g["K_v_m_per_s_Pa"], g["T_i_s"]
        if name in END_WALLS:
            vel_max = float(c["wall_velocity"])
        else:
            vel_max = float(min(SIDE_VEL_MAX_FACTOR * k_v * sigma3, skin_speed)) if servoed else 0.0
        kp = k_v * sigma3 / vel_max if servoed else 0.0
        walls.append({
            "name": name, "axis": a, "sign": sign, "position": position, "com": com.tolist(), "axis_vector": axis,
            "mesh": f"{mesh_dir}/{mesh_name(name)}", "side": name in SIDE_WALLS,
            "u": "xyz"[u], "v": "xyz"[v],
            "gains": g, "K_v": k_v, "T_i": t_i, "ki_lammps": 1.0 / t_i,
            "layer_filter_s": servo.LAYER_FILTER * g["tau_s"],                   # (S10)
            "vel_max": vel_max, "kp": kp, "ki": kp / t_i,
            "speed": (sign * c["wall_velocity"]) if name in END_WALLS else 0.0,
        })
    area_z = float(size[0] * size[1])
    rate = 2.0 * c["wall_velocity"] / length
    lag = (max(servo.loading_lag(m["poisson_ratio"], rate, e_est[wall_axis(w)], gains[w]["tau_s"], sigma3)
               for w in SIDE_WALLS) if servoed else 0.0)
    duration = physics.compression_duration(scenario, length, gap)
    steps = physics.steps(duration, dt)
    coupled = servoed and scenario["engine"]["name"] == "lammps"      # the servo-coupled loading rate (S9)
    # the cap: CONSOLIDATION_TAU_CAP tau_s of the widest pair with material.youngs_modulus (as before the run)
    cap = (servo.consolidation_cap_steps(servo.servo_gains(m["youngs_modulus"], m["density"], 0.6, float(size.max()),
                                                           dt)["tau_s"], dt) if servoed else 0)
    if scenario["fragmentation"]["breakage"] == "strength":      # rows every FAILURE_ROW_STRAIN at most
        ctx["thermo_interval"] = failure_row_interval(scenario, length, dt, ctx["thermo_interval"])
    check = int(ctx["thermo_interval"])
    deviator_force = "(abs(v_wall_zlo_force_N)+abs(v_wall_zhi_force_N))/2" + (
        f"-{sigma3!r}*v_wall_zlo_area_m2" if servoed else "")
    breakage = breakage_context(scenario, radii, ctx["thermo_interval"], deviator_force)
    if breakage and servoed:          # the post-peak stop is armed at the start of the loading (LAMMPS template)
        breakage.update({"stop_in_loading": True, "broken_before": "v_n_bonds_broken_consolidation"})
    tau_max = max(g["tau_s"] for g in gains.values())
    ramp = servo.consolidation_ramp_steps(tau_max, dt) if servoed else 0
    if coupled:                       # the loading's cap: LOADING_TIME_CAP x its full-speed steps
        steps = int(round(servo.LOADING_TIME_CAP * steps))
    steps = _breakage_steps(steps, breakage["interval"]) if breakage else steps
    ctx.update({
        "walls": walls,
        "sigma3": sigma3,
        "servoed": servoed,
        "wall_gap": gap,
        "park": park,
        "specimen_length": length,
        "solid_fraction": phi,
        "expected_lag": lag,                    # (S7), with nu = material.poisson_ratio
        "strain_rate": rate,
        "consolidation": {
            "tolerance": servo.CONSOLIDATION_TOLERANCE,
            "ke_limit_J": servo.consolidation_ke_limit(sigma3, volume, max(e_est)) if servoed else 0.0,
            "ke_fraction": servo.CONSOLIDATION_KE_FRACTION,
            "check_interval": check,
            "cap_steps": -(-cap // check) * check if servoed else 0,
            "ramp_steps": ramp,
            "ramp_start": min(1.0, check / ramp) if servoed else 0.0,      # sigma_t / sigma_3 at step 0 (S8)
            "ramp_factor": servo.CONSOLIDATION_RAMP_FACTOR,
        },
        "loading": {
            "coupled": coupled,
            "error_free": servo.LOADING_ERROR_FREE,
            "error_stop": servo.LOADING_ERROR_STOP,
            "time_cap": servo.LOADING_TIME_CAP if coupled else 1.0,
            "travel_m": float(c["final_strain"]) * length / 2.0,
            "filter_s": servo.LOADING_RATE_FILTER * gains["zlo"]["tau_s"],      # tau_f of (S9)
            "layer_band_m": servo.layer_band(r_max),                            # (S10)
            "check_interval": check,
        },
        "end_target_N": END_TARGET_FACTOR * max(e_est + [float(m["youngs_modulus"])]) * area_z,
        "E_est": e_est,
        "E_est_source": ("the bonds' network modulus (generator/servo.py, Eq. S0)" if network_moduli is not None
                         else "material.youngs_modulus"),
        "steps": steps,
        "rest_state": rest_state,
        "dump_interval": physics.compression_dump_interval(scenario, length, dt),
        "restart_file": "../stabilisation/final.restart" if ctx["bond_model"] == "rotational" else "",
        "breakage": breakage,
        "loose_ids": [int(i) for i in loose_ids],
        "thermo_columns": _loading_columns("confined", breakage) + ["phase"] + (["axial_rate_factor"] if coupled else []),
    })
    render_to(deck_path, scenario["engine"]["name"], "confined.in.j2", ctx)
    return ctx
