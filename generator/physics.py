"""Physics of the specimen: contact stiffness, time steps, size classes, stage lengths and the granular rate
criteria. SI units. Imports nothing of demspec but generator.limits.

Each formula is one small function whose docstring names its equation in Maknickas, Kacianauskas & Kutas (2008),
"Simulation of solid specimen for compression tests by discrete particles", Mechanika (the paper), and its valid range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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


def bond_youngs_modulus(s: dict) -> float:
    """E_b [Pa] of the bond springs (Eq. 9-10 with E_b): fragmentation.bond_youngs_modulus, or material.youngs_modulus
    when it is 0 (the paper: the bonds are its contact law made bilateral)."""
    return float(s["fragmentation"]["bond_youngs_modulus"] or s["material"]["youngs_modulus"])


def bonded_time_step_factor(s: dict) -> float:
    """dt_bonded / dt [1] of the stages after bonding: sqrt(E / E_b) when the bonds are stiffer than the contacts
    (the critical step sqrt(m / k_n) scales as E^-1/2, Eq. 9), else 1; so the stiffest spring keeps the scenario's
    fraction of its critical step (fragmentation.bond_stiffness_ratio >= 1 keeps k_s <= k_n)."""
    e_b, e = bond_youngs_modulus(s), float(s["material"]["youngs_modulus"])
    return math.sqrt(e / e_b) if e_b > e else 1.0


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


def compaction_duration(s: dict, solid_volume: float | None = None) -> float:
    """Length [s] of the compaction stage by its stop rule (the pressure rule's upper limit is max_time). The density
    rule needs the solid volume [m^3] of the packing (estimates.estimated_solid_volume before it is built)."""
    c = s["compaction"]
    if c["stop"] == "time":
        return c["time"]
    if c["stop"] == "pressure":
        return c["max_time"]
    if solid_volume is None:
        raise ValueError("compaction.stop = 'density': the compaction's length needs the packing's solid volume")
    return time_to_density(s["box"], c["wall_velocity"], solid_volume, c["target_density"])


def compression_wall_gap(radius_min: float) -> float:
    """Start gap [m] between each end wall and the body's end in compression: 1 % of the smallest radius R_min [m],
    so that no particle touches a wall at the first step."""
    return 0.01 * radius_min


def compression_duration(s: dict, specimen_length: float, wall_gap: float) -> float:
    """Time [s] of the compression stage: each end wall, at v [m/s], first closes its start gap g [m], then both
    together shorten the body of length L [m] by final_strain: t = (g + strain L / 2) / v."""
    c = s["compression"]
    return (wall_gap + c["final_strain"] * specimen_length / 2.0) / c["wall_velocity"]


def bond_energy_scale(stiffness, rest_length, strain: float) -> float:
    """The bond energy scale [J] of a settled stabilisation: the energy the bonds would hold with every bond
    stretched by the compression's final axial strain eps [-], E_b = sum_b 1/2 k_b (eps r0_b)^2 (k_b [N/m] of
    Eq. (9), r0_b [m] the rest lengths). A body whose kinetic energy is a small fraction of it moves far less than
    the compression will deform it (fragmentation.stabilisation_stop = "settled")."""
    k = np.asarray(stiffness, dtype=float)
    r0 = np.asarray(rest_length, dtype=float)
    return float(0.5 * np.sum(k * (strain * r0) ** 2))


def grip_thickness(radius_max: float) -> float:
    """Thickness [m] of each grip of the direct tension test: the particles whose centre lies within 2 R_max of
    the body's end surface (at least one full particle layer whatever the size spread) move with their grip."""
    return 2.0 * radius_max


def tension_duration(s: dict, free_length: float) -> float:
    """Time [s] of the direct tension: the two grips, each at v [m/s] (compression.wall_velocity), lengthen the
    free length L_f [m] between them by final_strain: t = strain L_f / (2 v)."""
    c = s["compression"]
    return c["final_strain"] * free_length / (2.0 * c["wall_velocity"])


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


def steps(duration: float, dt: float) -> int:
    """Number of time steps to cover `duration` [s] with `dt` [s] (rounded up)."""
    return int(math.ceil(duration / dt - 1e-9))


# ---- granular rate criteria (the speed preset's, generator/speed.py) ------------------------------------------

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


