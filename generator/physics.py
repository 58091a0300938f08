"""Derived physics of a scenario: contact stiffness, time step, size classes, stage lengths. SI units.

Each formula is one small function whose docstring names its equation in Maknickas, Kacianauskas & Kutas (2008),
"Simulation of solid specimen for compression tests by discrete particles", Mechanika (the paper), and its valid range.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from demspec.generator.limits import MAX_SIZE_CLASSES


def sphere_volume(radius):
    """V = 4/3 pi R^3 [m^3] for R [m] > 0."""
    return 4.0 / 3.0 * math.pi * np.asarray(radius, dtype=float) ** 3


def packing_density(radii, volume: float) -> float:
    """Solid fraction D = sum_i 4/3 pi R_i^3 / V [1] of spheres of radii R_i [m] that lie inside the volume V [m^3]
    (a box: V = Lx Ly Lz; the caller guarantees that the spheres are inside it)."""
    return float(sphere_volume(radii).sum() / volume)


def particle_mass(density: float, radius):
    """m = rho 4/3 pi R^3 [kg] for rho [kg/m^3] > 0, R [m] > 0."""
    return density * sphere_volume(radius)


def reduced_radius(radius_i, radius_j):
    """R_ij = R_i R_j / (R_i + R_j) [m], the reduced radius of Eq. (9)-(10). A wall is R_j -> inf: R_ij = R_i."""
    radius_i = np.asarray(radius_i, dtype=float)
    radius_j = np.asarray(radius_j, dtype=float)
    return radius_i * radius_j / (radius_i + radius_j)


def shear_modulus(youngs_modulus: float, poisson_ratio: float) -> float:
    """G = E / (2 (1 + nu)) [Pa], isotropic elasticity; -1 < nu < 0.5."""
    return youngs_modulus / (2.0 * (1.0 + poisson_ratio))


def normal_stiffness(youngs_modulus: float, poisson_ratio: float, reduced_radius_m):
    """Eq. (9): k_n = 2/3 E / (1 - nu^2) R_ij [N/m].

    E [Pa] > 0, -1 < nu < 0.5, R_ij [m] > 0 the reduced radius. The paper's Hooke contact uses it as a constant
    linear spring in Eq. (7).
    """
    return 2.0 / 3.0 * youngs_modulus / (1.0 - poisson_ratio ** 2) * np.asarray(reduced_radius_m, dtype=float)


def tangential_stiffness(youngs_modulus: float, poisson_ratio: float, reduced_radius_m):
    """Eq. (10): k_t = 8/3 G sqrt(R_ij) / (2 - nu) [N/m^1.5].

    Eq. (8) multiplies it by sqrt(h_ij), so k_t sqrt(h) is a stiffness in N/m (Mindlin-like). E [Pa] > 0,
    -1 < nu < 0.5, R_ij [m] > 0.
    """
    g = shear_modulus(youngs_modulus, poisson_ratio)
    return 8.0 / 3.0 * g * np.sqrt(np.asarray(reduced_radius_m, dtype=float)) / (2.0 - poisson_ratio)


def tangential_spring(youngs_modulus: float, poisson_ratio: float, reduced_radius_m, overlap_ratio: float):
    """Eq. (8) linearised: k_t sqrt(h_ref) [N/m] with h_ref = overlap_ratio * R_ij.

    The engines' Hooke tangential spring is constant, while Eq. (8) scales it with sqrt(h). We evaluate it at a
    reference overlap h_ref = overlap_ratio R_ij (scenario key material.tangential_overlap_ratio, 0 < ratio < 1;
    1e-3 is the order of the overlaps in the compacted specimens). Then k_t/k_n = 2 (1 - nu)/(2 - nu) sqrt(ratio).
    """
    h_ref = overlap_ratio * np.asarray(reduced_radius_m, dtype=float)
    return tangential_stiffness(youngs_modulus, poisson_ratio, reduced_radius_m) * np.sqrt(h_ref)


def time_step(density: float, youngs_modulus: float, poisson_ratio: float, smallest_radius: float, beta: float) -> float:
    """Eq. (14): dt = pi / (2 beta) sqrt(m / k_n) [s] for the smallest particle.

    m is the mass of the smallest particle and k_n is Eq. (9) for two smallest particles in contact
    (R_ij = R_min / 2): the stiffest, lightest contact of the specimen. beta > 0 (the paper uses 20).
    With rho 2300, E 13 GPa, nu 0.2, R 1.9 mm, beta 20 this gives 0.218 us (the paper states 0.295 us).
    """
    m = particle_mass(density, smallest_radius)
    k = normal_stiffness(youngs_modulus, poisson_ratio, smallest_radius / 2.0)
    return float(math.pi / (2.0 * beta) * math.sqrt(m / k))


def critical_time_step(density: float, youngs_modulus: float, poisson_ratio: float, smallest_radius: float,
                       pair_springs: int = 1) -> float:
    """dt_crit = sqrt(m / (n k_n)) [s]: the largest stable velocity-Verlet step of a particle pressed on both sides.

    Velocity Verlet (the engines' integrator) is stable for omega dt < 2 (e.g. Allen & Tildesley, Computer
    Simulation of Liquids, 2nd ed. 2017, Sec. 3.2; O'Sullivan & Bray 2004, Eng. Comput. 21, 278). A single
    contact of two smallest particles (k_n, reduced mass m/2) has omega = sqrt(2 k_n / m) and would allow
    2 sqrt(m/(2 k_n)); but in a compacted packing a particle is pressed by contacts on both sides: a chain of equal
    spheres has the highest mode omega = 2 sqrt(k_n / m), and so has the smallest particle between two walls
    (or two much larger particles: k -> 2 k_n each, R_ij -> R_min). Hence

        dt_crit = 2 / omega_max = sqrt(m / (n k_n)),

    m the mass of the smallest particle [kg], k_n Eq. (9) for two smallest particles (R_ij = R_min / 2) [N/m], and
    n = pair_springs the number of springs acting in parallel on one pair: 1 (contacts only, or bonds only:
    harmonic K = k_n/2 gives the force constant k_n), 2 when a bonded stage keeps the contacts on top of the bonds
    (fragmentation.contacts = "keep"). Measured on decks/tiny.toml (docs/engines.md): dt = 3.5e-6 s, below the
    one-contact 3.93e-6 s, loses atoms; 2.5e-6 s, below sqrt(m/k_n) = 2.78e-6 s, runs. Eq. (14) with beta = 20
    sits 2 beta / pi = 12.7 times below it (for n = 1).
    """
    m = particle_mass(density, smallest_radius)
    k = normal_stiffness(youngs_modulus, poisson_ratio, smallest_radius / 2.0)
    return float(math.sqrt(m / (pair_springs * k)))


def scenario_critical_time_step(s: dict, smallest_radius_m: float) -> float:
    """critical_time_step for a scenario: bonds and contacts in parallel when fragmentation.contacts = "keep"."""
    m = s["material"]
    springs = 2 if s["fragmentation"]["contacts"] == "keep" else 1
    return critical_time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"], smallest_radius_m, springs)


# ---- touching: one definition for file import, geometric counts, deck comments and the engine's count ------------

TOUCH_TOLERANCE = 1e-9
"""Relative tolerance of "touching": spheres i, j touch (or overlap) when |x_ij| <= (R_i + R_j)(1 + TOUCH_TOLERANCE),
and overlap (are refused in a file packing) when |x_ij| < (R_i + R_j)(1 - TOUCH_TOLERANCE). An exactly touching
lattice built with numpy lands its pairs ~1e-16 (R_i + R_j) either side of contact; 1e-9 absorbs that round-off
by seven orders of magnitude and is still ~5e5 times below the overlaps of a compacted packing (~1e-3 R).
The engine's own count takes an absolute skin (LIGGGHTS 3.8 `compute contact/atom skin S`: |x_ij| <= R_i + R_j + S):
contact_skin() gives S = TOUCH_TOLERANCE 2 R_max, the largest slack of the relative rule, so the engine counts every
pair this rule counts (for equal spheres exactly the same pairs)."""


def touching(distance, radius_i, radius_j):
    """True where two spheres touch or overlap: |x_ij| <= (R_i + R_j)(1 + TOUCH_TOLERANCE) (see TOUCH_TOLERANCE)."""
    return np.asarray(distance) <= (np.asarray(radius_i) + np.asarray(radius_j)) * (1.0 + TOUCH_TOLERANCE)


def contact_skin(radius_max: float) -> float:
    """The engine's absolute contact skin S = TOUCH_TOLERANCE 2 R_max [m] (see TOUCH_TOLERANCE)."""
    return TOUCH_TOLERANCE * 2.0 * float(radius_max)


# ---- size classes: the engines take stiffness per atom-type pair ---------------------------------------------------

@dataclass
class SizeClasses:
    radii: np.ndarray        # representative radius of each class [m]
    edges: np.ndarray        # class edges [m], len(radii) + 1
    bound: float             # largest relative error of any pair's k_n from using class radii (1)

    @property
    def count(self) -> int:
        return len(self.radii)

    def assign(self, radius) -> np.ndarray:
        """Atom type (1-based class index) of each radius."""
        idx = np.searchsorted(self.edges, np.asarray(radius, dtype=float), side="right") - 1
        return np.clip(idx, 0, self.count - 1) + 1


def size_class_count(radius_min: float, radius_max: float, tolerance: float) -> int:
    """Number of classes size_classes() makes (computed without allocating them): ceil(ln(R_max/R_min) / ln(s^2)),
    s = 1 + tolerance; 1 for equal radii."""
    if radius_max <= radius_min * (1.0 + 1e-12):
        return 1
    # ln(s^2) as 2 log1p(tolerance): exact also for tolerances below the float resolution of 1 + tolerance
    return max(1, math.ceil(math.log(radius_max / radius_min) / (2.0 * math.log1p(tolerance)) - 1e-12))


def size_classes(radius_min: float, radius_max: float, tolerance: float) -> SizeClasses:
    """Bin radii into classes so that no pair's k_n (Eq. 9) errs by more than `tolerance`.

    k_n is proportional to R_ij = R_i R_j / (R_i + R_j), which scales by at most s when both radii scale by at most s.
    Geometric classes of width ratio s^2 with the geometric mean as representative keep every radius within a factor
    s = 1 + tolerance of its class radius, so |k_n(class)/k_n(true) - 1| <= s - 1 = tolerance for every pair
    (particle-wall pairs too: R_ij = R_i). The bound returned is the worst case over the whole range; 0 < tolerance < 1.
    The count is limited to MAX_SIZE_CLASSES (the scenario check refuses more before anything is built).
    """
    count = size_class_count(radius_min, radius_max, tolerance)
    if count > MAX_SIZE_CLASSES:
        raise ValueError(f"timestep.size_class_tolerance = {tolerance!r}: {count} size classes for radii "
                         f"{radius_min:g}-{radius_max:g} m, more than {MAX_SIZE_CLASSES}")
    if count == 1 and radius_max <= radius_min * (1.0 + 1e-12):
        r = np.array([radius_min])
        return SizeClasses(radii=r, edges=np.array([radius_min, radius_min]), bound=0.0)
    edges = np.geomspace(radius_min, radius_max, count + 1)
    reps = np.sqrt(edges[:-1] * edges[1:])
    bound = float(math.sqrt(edges[1] / edges[0]) - 1.0)
    return SizeClasses(radii=reps, edges=edges, bound=bound)


def classes_for_radii(radii, tolerance: float) -> SizeClasses:
    radii = np.asarray(radii, dtype=float)
    return size_classes(float(radii.min()), float(radii.max()), tolerance)


def stiffness_table(classes: SizeClasses, material: dict) -> dict:
    """Per atom-type pair k_n, k_t (Eq. 9, Eq. 8/10 linearised) for particle classes 1..n and the wall type n+1.

    Returns square lists (n+1) x (n+1) in N/m. Wall-particle pairs use R_ij = R_i (a flat rigid wall).
    """
    E, nu = material["youngs_modulus"], material["poisson_ratio"]
    n = classes.count
    r = np.append(classes.radii, np.inf)
    ri, rj = np.meshgrid(r, r, indexing="ij")
    with np.errstate(invalid="ignore"):
        rij = np.where(np.isinf(ri) & np.isinf(rj), 0.0,
                       np.where(np.isinf(ri), rj, np.where(np.isinf(rj), ri, ri * rj / (ri + rj))))
    kn = normal_stiffness(E, nu, rij)
    kt = tangential_spring(E, nu, rij, material["tangential_overlap_ratio"])
    # the wall-wall entry is never used; keep it equal to a finite value for the engine's parser
    kn[n, n], kt[n, n] = kn[0, n], kt[0, n]
    return {"kn": kn.tolist(), "kt": kt.tolist()}


# ---- stage lengths --------------------------------------------------------------------------------------------------

def box_volume_at(box: dict, wall_velocity, t: float) -> float:
    """Volume inside six walls each moving inwards at v_axis [m/s] for t [s]: prod(L - 2 v t) [m^3]."""
    return float(np.prod([box[a] - 2.0 * v * t for a, v in zip("xyz", wall_velocity)]))


def time_to_density(box: dict, wall_velocity, solid_volume: float, target_density: float) -> float:
    """Time [s] at which solid_volume / box volume reaches target_density, walls at constant speed."""
    target_volume = solid_volume / target_density
    if box_volume_at(box, wall_velocity, 0.0) <= target_volume:
        return 0.0
    meet = min(box[a] / (2.0 * v) for a, v in zip("xyz", wall_velocity) if v > 0)
    from scipy.optimize import brentq   # here, not at the top: scipy.optimize alone takes ~1 s to import

    return float(brentq(lambda t: box_volume_at(box, wall_velocity, t) - target_volume, 0.0, meet * (1 - 1e-12)))


def file_packing_radii(path) -> np.ndarray:
    """Radii [m] of a file packing, read by the one checked CSV reader (generator.packing.read_packing_csv);
    read once per file version (path, size, modification time)."""
    path = Path(path)
    try:
        st = path.stat()
        version = (st.st_size, st.st_mtime_ns)
    except OSError:
        version = None
    return _file_packing_radii(str(path), version)


@functools.lru_cache(maxsize=8)
def _file_packing_radii(path: str, version) -> np.ndarray:
    from demspec.generator.packing_csv import read_packing_csv  # local import: packing_csv imports this module

    radii = read_packing_csv(path).radii
    radii.setflags(write=False)
    return radii


def smallest_radius(s: dict) -> float:
    p = s["packing"]
    if p["kind"] == "lattice":
        return p["radius"]
    if p["kind"] == "jiang":
        return p["radius_min"]
    return float(np.min(file_packing_radii(p["path"])))


def jiang_mean_volume(p: dict) -> float:
    """E[4/3 pi R^3] [m^3] of a jiang [packing] table's size law (generator.packing.mean_sphere_volume)."""
    from demspec.generator.sizes import mean_sphere_volume

    return mean_sphere_volume(p["size_law"], p["size_basis"], p["radius_min"], p["radius_max"], p["size_std"])


def estimated_particle_count(s: dict) -> int:
    """N [1] known before the packing is built: exact for lattice and file packings and for jiang with
    n_particles; for jiang with target_density, target x box volume / E[particle volume] (jiang_mean_volume)."""
    p, box = s["packing"], s["box"]
    if p["kind"] == "lattice" or (p["kind"] == "jiang" and p["n_particles"] > 0):
        return int(p["n_particles"])
    if p["kind"] == "jiang":
        return int(math.ceil(p["target_density"] * box["x"] * box["y"] * box["z"] / jiang_mean_volume(p)))
    return int(len(file_packing_radii(p["path"])))


def estimated_solid_volume(s: dict) -> float:
    """Solid volume [m^3] known before the packing is built (exact for lattice, target for jiang)."""
    p, box = s["packing"], s["box"]
    if p["kind"] == "lattice":
        return float(p["n_particles"] * sphere_volume(p["radius"]))
    if p["kind"] == "jiang" and p["target_density"] > 0:
        return p["target_density"] * box["x"] * box["y"] * box["z"]
    if p["kind"] == "jiang":
        mean_r = 0.5 * (p["radius_min"] + p["radius_max"])
        return float(p["n_particles"] * sphere_volume(mean_r))
    return float(np.sum(sphere_volume(file_packing_radii(p["path"]))))


def compaction_duration(s: dict, solid_volume: float | None = None) -> float:
    """Length [s] of the compaction stage by its stop rule (the pressure rule's upper limit is max_time)."""
    c = s["compaction"]
    if c["stop"] == "time":
        return c["time"]
    if c["stop"] == "pressure":
        return c["max_time"]
    if solid_volume is None:
        solid_volume = estimated_solid_volume(s)
    return time_to_density(s["box"], c["wall_velocity"], solid_volume, c["target_density"])


def compaction_duration_upper_bound(s: dict) -> float:
    try:
        return compaction_duration(s)
    except ValueError:
        return 0.0


def stage_time_step(s: dict, radius_min: float | None = None) -> float:
    """The scenario's dt [s]: explicit timestep.dt, else Eq. (14) for the smallest particle."""
    if s["timestep"]["dt"] > 0:
        return s["timestep"]["dt"]
    m = s["material"]
    return time_step(m["density"], m["youngs_modulus"], m["poisson_ratio"],
                     radius_min if radius_min is not None else smallest_radius(s), s["timestep"]["beta"])


def compression_wall_gap(radius_min: float) -> float:
    """Start gap [m] between each end wall and the body's end in compression: 1 % of the smallest radius R_min [m],
    so that no particle touches a wall at the first step."""
    return 0.01 * radius_min


def compression_duration(s: dict, specimen_length: float, wall_gap: float) -> float:
    """Time [s] of the compression stage: each end wall, at v [m/s], first closes its start gap g [m], then both
    together shorten the body of length L [m] by final_strain: t = (g + strain L / 2) / v."""
    c = s["compression"]
    return (wall_gap + c["final_strain"] * specimen_length / 2.0) / c["wall_velocity"]


def compression_dump_interval(s: dict, specimen_length: float, dt: float) -> int:
    """Steps between particle dumps in the compression: the two end walls, each at v [m/s], shorten the body of
    length L [m] by compression.strain_per_dump between dumps, dt_dump = strain_per_dump L / (2 v) [s]; or
    output.dump_interval when that is more often. nu (postprocess.metrics.poisson_ratio) is fitted to the dump
    frames inside the E window, so their number must not depend on the wall speed or dt (decks/poly.toml:
    strain_per_dump 5e-4 gives ~33 frames in a window of strain 0.0035-0.02)."""
    c = s["compression"]
    by_strain = steps(c["strain_per_dump"] * specimen_length / (2.0 * c["wall_velocity"]), dt)
    return max(1, min(by_strain, s["output"]["dump_interval"]))


def estimated_specimen_length(s: dict, positions, radii, compaction_time: float) -> float:
    """Length [m] along z of the body before compression, estimated from the packing before the run.

    The packing's z-extent of particle surfaces, clipped by the end walls' positions at the end of the compaction
    (each moved inwards by v_z t). Exact when the body does not move along z; the run measures the body after
    stabilisation instead, which also holds the particle-wall overlaps of the compaction and particles pushed
    ahead of a wall (decks/tiny.toml: 31.30 mm estimated, 31.20 mm run, 1611 vs 1606 compression steps)."""
    z = np.asarray(positions, dtype=float)[:, 2]
    r = np.asarray(radii, dtype=float)
    travel = s["compaction"]["wall_velocity"][2] * compaction_time
    lo = max(float(np.min(z - r)), travel)
    hi = min(float(np.max(z + r)), s["box"]["z"] - travel)
    return hi - lo


def estimated_stage_durations(s: dict) -> dict[str, float]:
    """Length [s] of each engine stage known before the packing is built (for the limits checked at validation).

    Compaction by its stop rule (compaction_duration, the density rule from estimated_solid_volume); stabilisation
    fragmentation.stabilisation_time; compression from the longest body the compaction can leave, box.z - 2 v_z t
    (an upper bound of estimated_specimen_length), and the start gap of the smallest particle."""
    t_comp = compaction_duration_upper_bound(s)
    length = s["box"]["z"] - 2.0 * s["compaction"]["wall_velocity"][2] * t_comp
    return {"compaction": t_comp,
            "stabilisation": s["fragmentation"]["stabilisation_time"],
            "compression": compression_duration(s, max(length, 0.0), compression_wall_gap(smallest_radius(s)))}


def steps(duration: float, dt: float) -> int:
    """Number of time steps to cover `duration` [s] with `dt` [s] (rounded up)."""
    return int(math.ceil(duration / dt - 1e-9))


# ---- speed presets: how fast the walls may move and how long a step may be ----------------------------------------
# speed.preset = "fast" replaces the scenario's wall speeds and time step by the values of three criteria. The
# criteria are dimensionless, so they carry over to other materials, sizes and boxes; their values live here only
# (the scenario's [speed] keys default to them) and are verified by the convergence study (docs/speed.md).

FAST_CRITERIA = {
    # largest inertial number I of the compaction's wall motion at the reference pressure (GDR MiDi 2004 and
    # da Cruz et al. 2005 put the quasi-static regime at I < ~1e-3): 8e-4 gives walls x10.3 on decks/poly.toml and
    # x13.2 on decks/mono.toml (verified by the convergence study, docs/speed.md section 2)
    "inertial_number_max": 8.0e-4,
    # the same bound for the end walls of the compression stage (E is read from it: kept lower; x1.5 on poly)
    "compression_inertial_number_max": 3.0e-4,
    # stiffness level kappa = k_n / (d p_ref) of the reference pressure: typical overlaps ~ d / kappa
    "stiffness_level": 1.0e3,
    # time step as a fraction of the critical step (critical_time_step); 0.3 of sqrt(m/k_n) is Eq. (14)'s beta ~ 5.2.
    # Verified by the convergence study (docs/speed.md section 2): on poly and mono the fast preset at 0.3 moves
    # D_1 by -0.00004 / -0.0011, Z after bonding by -0.06 / -0.31 %, E by -0.49 / -0.83 %, nu by +0.8 / -0.4 %
    "dt_fraction": 0.3,
}


def inertial_number(strain_rate: float, diameter: float, density: float, pressure: float) -> float:
    """I = eps_dot d sqrt(rho / p) [1], the inertial number of a granular deformation.

    GDR MiDi (2004), "On dense granular flows", Eur. Phys. J. E 14, 341-365, Eq. (1); da Cruz, Emam, Prochnow, Roux &
    Chevoir (2005), Phys. Rev. E 72, 021309, Eq. (2): the ratio of the time a grain needs to rearrange under the
    pressure p [Pa], d sqrt(rho/p), to the time of the imposed deformation, 1/eps_dot [1/s]. d [m] the (mean) grain
    diameter, rho [kg/m^3] the grain density. Quasi-static for I < ~1e-3, dense flow for 1e-3 < I < ~0.3.
    """
    return float(strain_rate * diameter * math.sqrt(density / pressure))


def strain_rate_for_inertial_number(inertial: float, diameter: float, density: float, pressure: float) -> float:
    """eps_dot [1/s] at which the inertial number equals `inertial` (the inverse of inertial_number)."""
    return float(inertial / (diameter * math.sqrt(density / pressure)))


def stiffness_level_pressure(kn: float, diameter: float, stiffness_level: float) -> float:
    """p = k_n / (kappa d) [Pa], the pressure of a packing of linear (Hooke) contacts at stiffness level kappa.

    Agnolin & Roux (2007), "Internal states of model isotropic granular packings. I.", Phys. Rev. E 76, 061302,
    Eq. (2): kappa = k_n / (a p) for linear contacts, with a the grain diameter; the typical contact overlap is
    h / a ~ 1 / kappa. k_n [N/m] (Eq. 9), d [m]; valid for kappa >> 1 (small overlaps), e.g. 1e3 <-> h ~ 1e-3 d.
    """
    return float(kn / (stiffness_level * diameter))


def wall_strain_rate(wall_speed: float, length: float) -> float:
    """eps_dot = 2 v / L [1/s]: two opposite walls, each moving inwards at v [m/s], L [m] apart."""
    return 2.0 * wall_speed / length


def mean_radius(s: dict) -> float:
    """Mean particle radius [m] known before the packing is built: the lattice radius, the centre of the jiang
    size law (the truncated normal law is symmetric about it), or the mean of the CSV radii."""
    p = s["packing"]
    if p["kind"] == "lattice":
        return p["radius"]
    if p["kind"] == "jiang":
        return 0.5 * (p["radius_min"] + p["radius_max"])
    return float(np.mean(file_packing_radii(p["path"])))


def reference_pressure(s: dict) -> float:
    """p_ref [Pa] of the speed criteria: stiffness_level_pressure for two mean-size particles (Eq. 9 with
    R_ij = R_mean / 2, d = 2 R_mean) at the scenario's speed.stiffness_level."""
    m, r = s["material"], mean_radius(s)
    kn = float(normal_stiffness(m["youngs_modulus"], m["poisson_ratio"], r / 2.0))
    return stiffness_level_pressure(kn, 2.0 * r, s["speed"]["stiffness_level"])


def fast_speed(s: dict, specimen_length: float) -> dict:
    """The numbers of speed.preset = "fast" for a validated scenario (read-only).

    - compaction: all wall speeds scaled by one factor (the loading path, i.e. the wall positions against the
      travelled distance, is unchanged) so that the fastest axis' strain rate 2 v / L has inertial number
      speed.inertial_number_max at p_ref (reference_pressure); the stage's time (or max_time) scaled by 1/factor,
      so the walls travel as far as in the scenario;
    - compression: the end-wall speed whose strain rate 2 v / L_specimen has inertial number
      speed.compression_inertial_number_max at p_ref; `specimen_length` [m] is the body's length before it;
    - time step: speed.dt_fraction x scenario_critical_time_step of the smallest particle (bonds and contacts in
      parallel when fragmentation.contacts = "keep").
    Returns the scenario's and the resolved values and the inertial numbers of both.
    """
    sp, m, c, box = s["speed"], s["material"], s["compaction"], s["box"]
    d, rho, p_ref = 2.0 * mean_radius(s), m["density"], reference_pressure(s)
    rates = [wall_strain_rate(v, box[a]) for a, v in zip("xyz", c["wall_velocity"])]
    rate_max = strain_rate_for_inertial_number(sp["inertial_number_max"], d, rho, p_ref)
    factor = rate_max / max(rates)
    v_comp = 0.5 * specimen_length * strain_rate_for_inertial_number(sp["compression_inertial_number_max"], d, rho,
                                                                     p_ref)
    dt = sp["dt_fraction"] * scenario_critical_time_step(s, smallest_radius(s))   # 2 springs with contacts kept
    return {
        "reference_pressure_Pa": p_ref, "mean_diameter_m": d,
        "compaction_speed_factor": factor,
        "compaction_wall_velocity": [v * factor for v in c["wall_velocity"]],
        "compaction_time": c["time"] / factor, "compaction_max_time": c["max_time"] / factor,
        "compaction_inertial_number": {"scenario": inertial_number(max(rates), d, rho, p_ref),
                                       "fast": inertial_number(rate_max, d, rho, p_ref)},
        "compression_wall_velocity": v_comp,
        "compression_inertial_number": {
            "scenario": inertial_number(wall_strain_rate(s["compression"]["wall_velocity"], specimen_length),
                                        d, rho, p_ref),
            "fast": sp["compression_inertial_number_max"]},
        "dt_s": dt,
    }


SPEED_KEYS = (("compaction", "wall_velocity"), ("compaction", "time"), ("compaction", "max_time"),
              ("compression", "wall_velocity"), ("timestep", "dt"), ("output", "thermo_interval"))


def apply_speed_preset(s: dict) -> None:
    """Resolve speed.preset in a validated scenario (in place); "paper" keeps the scenario's own rates.

    "fast" sets the keys of SPEED_KEYS to the values of fast_speed. output.thermo_interval is scaled by
    dt_scenario / dt_fast, so that every stage keeps its thermo rows per second of simulated time (poly: 1000 ->
    263 steps; 216 compaction rows, a density step of ~8e-4 at D_1), except with compaction.stop = "pressure" (the
    deck checks the pressure in runs of that many steps). Keeping the rows per unit of wall travel instead (the
    former rule: every 25 steps on poly) doubled the engine's time on 2 ranks (docs/speed.md section 2: a thermo
    row costs ~6 ms there); thermo rows do not change the dynamics. The scenario's own values are kept in
    s["speed_resolution"]["given"] (scenario.dumps_scenario writes
    those, so a resolved scenario.toml resolves to the same numbers again) and the numbers in
    s["speed_resolution"]["fast"].
    """
    if s["speed"]["preset"] == "paper":
        s["speed_resolution"] = {"preset": "paper"}
        return
    given = {f"{sec}.{key}": s[sec][key] for sec, key in SPEED_KEYS}
    travel_z = s["compaction"]["wall_velocity"][2] * compaction_duration_upper_bound(s)
    fast = fast_speed(s, s["box"]["z"] - 2.0 * travel_z)
    dt_ratio = fast["dt_s"] / stage_time_step(s)
    # stop = "pressure" runs the deck in chunks of thermo_interval steps (one `run` each): kept as given there
    fast["thermo_interval"] = (s["output"]["thermo_interval"] if s["compaction"]["stop"] == "pressure" else
                               max(1, int(round(s["output"]["thermo_interval"] / dt_ratio))))
    s["compaction"]["wall_velocity"] = fast["compaction_wall_velocity"]
    s["compaction"]["time"] = fast["compaction_time"]
    s["compaction"]["max_time"] = fast["compaction_max_time"]
    s["compression"]["wall_velocity"] = fast["compression_wall_velocity"]
    s["timestep"]["dt"] = fast["dt_s"]
    s["output"]["thermo_interval"] = fast["thermo_interval"]
    s["speed_resolution"] = {"preset": s["speed"]["preset"], "given": given, "fast": fast,
                             "criteria": {k: s["speed"][k] for k in FAST_CRITERIA}}
