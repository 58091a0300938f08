"""RUN_DIR/report.md and report.html (jinja2 templates in postprocess/templates/): our values beside the
paper's, the scenario's [reading] section verbatim, Table 2 layout, figures, provenance."""
from __future__ import annotations

import base64
import re
from pathlib import Path

import jinja2

from . import speed_verdict
from .marks import F_UNIT, PAPER_VALUES  # noqa: F401  (PAPER_VALUES: its owner is marks.py)

TEMPLATES = Path(__file__).resolve().parent / "templates"

# (key in summary / paper dict, label, unit, scale for display, note). Labels and notes are format strings: the
# scenario's own values fill them ({alpha}, {stabilisation_time}, see scenario_labels), never a paper value.
ROWS = [
    ("D_initial", "initial packing density D_0", "1", 1, ""),
    ("D_transition", "transition packing density D_1", "1", 1, "Section 4.1: D_1M ~ 0.60, D_1P ~ 0.61"),
    ("T_transition", "transition time T_1", "s", 1, "T_1M = 0.349 s, T_1P = 0.137 s"),
    ("T_transition_paper_speed", "T_1 at the paper's wall speed (T_1 x {wall_factor})", "s", 1,
     "this run's walls moved {wall_factor} x the paper's speed (speed preset): its T_1 x {wall_factor} compares"),
    ("Z_min", "coordination number at transition Z_min", "1", 1, ""),
    ("Z_max", "final coordination number Z_max", "1", 1, "paper: mono 6.9; poly not reported"),
    ("eq15_Z_0", "Eq. (15) Z_0", "1", 1, "D_i fixed at D_1 (only two constants are identifiable)"),
    ("eq15_C", "Eq. (15) C", "1", 1, ""),
    ("eq15_D_i", "Eq. (15) D_i", "1", 1, ""),
    ("D_c", "Eq. (16) D_c", "1", 1, "Table 2"),
    ("p_c", "Eq. (16) p_c", "Pa (ours); paper: unit not stated", 1, "Table 2"),
    ("f_MPa", "Eq. (17)-(18) quality factor f, p in MPa", "1 (p in " + F_UNIT + ")", 1,
     "delta^2 of Eq. 18 has the unit of p and the paper states none; with p in MPa ours compares (p in Pa: {f_Pa})"),
    ("Z_before_bonding", "Z before bonding", "1", 1, "paper text swaps mono/poly in places"),
    ("Z_after_bonding", "Z after bonding (alpha = {alpha})", "1", 1, "paper: alpha = 1.4"),
    ("distortion_percent", "shape distortion, {distortion_rule}", "%", 1,
     "largest face deviation from the compacted body, % of its length; {distortion_box}paper: after 0.06 s"),
    ("distortion_all_particles_percent", "shape distortion of every particle's bounding box (loose ones too)", "%",
     1, "secondary: the headline is the held body's (generator/loose.py); equal when no particle is loose"),
    ("distortion_robust_percent", "shape distortion at the end, robust (outer particle layers)", "%", 1,
     "largest displacement of the mean of a face's outer layer; one particle cannot drive it"),
    ("ke_translational_final_J", "final translational kinetic energy", "J", 1, "Fig. 7 (paper: curves only)"),
    ("ke_rotational_final_J", "final rotational kinetic energy", "J", 1, "Fig. 7 (paper: curves only)"),
    ("E_macro_Pa", "macroscopic Young's modulus E", "GPa", 1e-9, "E_m = 1.78 GPa, E_p = 3.7 GPa"),
    ("tensile_strength_Pa", "splitting tensile strength sigma_t = 2 P / (pi D t)", "MPa", 1e-6,
     "Brazilian test: P the peak load, D and t the disc's (docs/shapes.md); paper: no such test"),
    ("strength_Pa", "strength, peak axial stress ({stress_sense})", "MPa", 1e-6,
     "test run to failure; E above over the pre-peak window; paper: bonds do not break"),
    ("strain_at_peak", "axial strain at the peak", "1", 1, ""),
    ("crack_initiation_stress_Pa", "crack initiation stress", "MPa", 1e-6, "{crack_rule}"),
    ("n_bonds_broken", "broken bonds", "1", 1, "{broken_fraction} of the specimen's bonds; by mode: {modes}"),
    ("nu_macro", "macroscopic Poisson ratio nu", "1", 1,
     "lateral/axial strain of the outer particle layers over the E window; paper: not reported"),
    ("specimen_solid_fraction_interior", "carved specimen: solid fraction of the interior", "1", 1,
     "centres deeper than 2 R_max inside the cut, at bonding (docs/shapes.md)"),
    ("specimen_solid_fraction_shell", "carved specimen: solid fraction of the cut surface's shell", "1", 1,
     "centres within one mean diameter of the cut"),
    ("specimen_Z_interior", "carved specimen: bonds per particle, interior", "1", 1, ""),
    ("specimen_Z_shell", "carved specimen: bonds per particle, surface shell", "1", 1, ""),
]
#: rows shown only when the summary has the key (a test run to failure)
OPTIONAL_ROWS = {"strength_Pa", "strain_at_peak", "crack_initiation_stress_Pa", "n_bonds_broken",
                 "tensile_strength_Pa", "specimen_solid_fraction_interior", "specimen_solid_fraction_shell",
                 "specimen_Z_interior", "specimen_Z_shell"}


def ours_flat(summary: dict) -> dict:
    out = dict(summary)
    for k, v in ((summary.get("specimen") or {}).get("surface") or {}).items():   # a carved specimen
        out[f"specimen_{k}"] = v
    f15 = summary.get("fit_eq15") or {}
    for k in ("Z_0", "C", "D_i"):
        out[f"eq15_{k}"] = f15.get(k)
    f16 = summary.get("fit_eq16") or {}
    for k in ("D_c", "p_c", "f", "f_MPa"):
        out[k] = f16.get(k)
    return out


#: report rows whose paper value has another key
PAPER_KEY = {"T_transition_paper_speed": "T_transition", "f_MPa": "f"}


def fmt(v, scale=1.0) -> str:
    if v is None:
        return "—"
    if isinstance(v, (int, float)):
        x = v * scale
        if x == 0:
            return "0"
        if abs(x) >= 1e5 or abs(x) < 1e-3:
            return f"{x:.4g}"
        return f"{x:.5g}"
    return str(v)


def reading_section(scenario_text: str | None) -> str | None:
    """The [reading] table of the scenario file, verbatim (comments included), or None."""
    if not scenario_text:
        return None
    lines = scenario_text.splitlines()
    start = None
    for i, line in enumerate(lines):
        if re.match(r"^\s*\[reading\]\s*(#.*)?$", line):
            start = i
            break
    if start is None:
        return None
    end = len(lines)
    for j in range(start + 1, len(lines)):
        if re.match(r"^\s*\[", lines[j]):
            end = j
            break
    block = lines[start:end]
    while block and not block[-1].strip():
        block.pop()
    return "\n".join(block)


def scenario_labels(scenario: dict | None, summary: dict | None = None) -> dict:
    """The run's values that report labels show: {alpha}, {stabilisation_time} from the scenario ("?" when
    unknown); {wall_factor}, {f_Pa}, {distortion_band} from the summary ("—" when absent)."""
    frag = (scenario or {}).get("fragmentation") or {}
    s = summary or {}
    stat = s.get("distortion_statistic") or {}
    band = (f"{stat['min_percent']:.3g} to {stat['max_percent']:.3g}" if stat.get("min_percent") is not None
            else "—")
    brk = s.get("breakage") or {}
    frac = s.get("bonds_broken_fraction")
    return {"alpha": fmt(frag.get("overlap_factor_alpha", "?")),
            "stabilisation_time": fmt(frag.get("stabilisation_time", "?")),
            "wall_factor": fmt(s.get("compaction_wall_speed_factor") or 1.0, 1),
            "f_Pa": fmt((s.get("fit_eq16") or {}).get("f")), "distortion_band": band,
            "distortion_box": (f"the held body's bounding box {fmt(s['distortion_bounding_box_percent'])} % (mean over "
                               f"the last tenth, band {band} %); " if s.get("distortion_bounding_box_percent") is not None
                               else f"band over that window {band} %; "),
            "distortion_rule": distortion_rule(s, frag.get("stabilisation_time", "?")),
            "stress_sense": "tensile" if brk.get("test_kind") in ("direct_tension", "brazilian") else "compressive",
            "crack_rule": brk.get("crack_initiation_rule") or "—",
            "broken_fraction": "—" if frac is None else f"{100 * frac:.3g} %",
            "modes": ", ".join(f"{m} {n}" for m, n in (brk.get("modes") or {}).items() if n) or "—"}


def distortion_rule(summary: dict, stabilisation_time) -> str:
    """How the headline distortion is taken: a carved specimen's against its shape (postprocess.shapes), else the
    bounding box's mean over the last tenth."""
    if summary.get("distortion_shape_method"):
        return "against the specimen's shape (its faces' outer layers) at the end of the stabilisation"
    if summary.get("distortion_headline"):
        return f"its faces' outer particle layers after {fmt(stabilisation_time)} s"
    return f"bounding box, mean over the last 10 % of {fmt(stabilisation_time)} s"


def comparison_rows(summary: dict, scenario: dict | None = None) -> list[dict]:
    """Rows of the ours-beside-the-paper table; labels filled from the run's scenario (RUN_DIR/scenario.toml)."""
    ours = ours_flat(summary)
    paper = PAPER_VALUES.get(summary.get("material") or "", {})
    values = scenario_labels(scenario, summary)
    rows = []
    for key, label, unit, scale, note in ROWS:
        if key == "T_transition_paper_speed" and (summary.get("compaction_wall_speed_factor") or 1.0) == 1.0:
            continue                                           # the paper's wall speed: T_1 itself compares
        if key in OPTIONAL_ROWS and key not in ours:
            continue
        rows.append({"label": label.format(**values), "unit": unit, "ours": fmt(ours.get(key), scale),
                     "paper": fmt(paper.get(PAPER_KEY.get(key, key)), scale) if paper else "—",
                     "note": note.format(**values)})
    return rows


def headline_numbers(summary: dict, scenario: dict | None, run_dir: Path) -> dict:
    """The headline numbers of a post-processed run, as `demspec run`/`post` print them (also their --json).

    Read from summary.json (and the scenario for alpha and the stabilisation time); nu only when the summary has
    a `nu_macro` key. Wall times are those of each stage's stage.json (a skipped stage keeps its first run's)."""
    frag = (scenario or {}).get("fragmentation") or {}
    out = {
        "scenario": summary.get("scenario_name"),
        "run_dir": str(run_dir),
        "D_transition": summary.get("D_transition"),
        "T_transition_s": summary.get("T_transition"),
        "Z_before_bonding": summary.get("Z_before_bonding"),
        "Z_after_bonding": summary.get("Z_after_bonding"),
        "overlap_factor_alpha": frag.get("overlap_factor_alpha"),
        "distortion_percent": summary.get("distortion_percent"),   # mean over the last tenth (metrics.py)
        "distortion_band_percent": [(summary.get("distortion_statistic") or {}).get(k)
                                    for k in ("min_percent", "max_percent")],
        "distortion_all_particles_percent": summary.get("distortion_all_particles_percent"),
        "distortion_bounding_box_percent": summary.get("distortion_bounding_box_percent"),
        "distortion_layers": bool(summary.get("distortion_headline")),
        "distortion_shape": bool(summary.get("distortion_shape_method")),
        "n_loose": (summary.get("fragmentation") or {}).get("n_loose"),
        "loose_action": frag.get("loose_particles"),
        "stabilisation_time_s": frag.get("stabilisation_time"),
        "E_Pa": summary.get("E_macro_Pa"),
        "E_r2": summary.get("E_r2"),
        "E_window_strain": summary.get("E_window_strain"),
        "E_trust": summary.get("E_trust"),
    }
    if "nu_macro" in summary:
        out["nu"] = summary["nu_macro"]
    if "strength_Pa" in summary:                                           # a test run to failure
        brk = summary.get("breakage") or {}
        out.update({k: summary.get(k) for k in ("strength_Pa", "strain_at_peak", "crack_initiation_stress_Pa",
                                                "n_bonds_broken", "bonds_broken_fraction")})
        out["test_kind"] = brk.get("test_kind")
        out["broken_bonds_csv"] = brk.get("catalogue_csv")
    if summary.get("speed_verdict"):                                      # a run at the fast preset
        out["speed_verdict"] = dict(summary["speed_verdict"], sentence=speed_verdict.sentence(summary["speed_verdict"]))
    out["wall_time_s"] = {st: info.get("wall_time_s") for st, info in (summary.get("stages") or {}).items()}
    report = run_dir / "report.html"
    out["report_html"] = str(report) if report.is_file() else None
    out["summary_json"] = str(run_dir / "summary.json")
    out["warnings"] = list(summary.get("warnings") or [])
    out["errors"] = list(summary.get("errors") or [])                      # damaged files (post skipped a part)
    out["missing_headlines"] = dict(summary.get("missing_headlines") or {})
    return out


def format_headline(h: dict) -> str:
    """The closing block of `demspec run` and `demspec post` (a few lines, from :func:`headline_numbers`)."""
    def num(v, spec=".4g"):
        return "—" if v is None else format(v, spec)

    lines = [f"{h['scenario'] or 'run'}: headline numbers ({h['summary_json']})"]
    lines.append(f"  D_1 (transition)    {num(h['D_transition'])} at T_1 = {num(h['T_transition_s'])} s")
    lines.append(f"  Z bonding           {num(h['Z_before_bonding'])} before -> {num(h['Z_after_bonding'])} after "
                 f"(alpha = {num(h['overlap_factor_alpha'])})")
    band = h.get("distortion_band_percent") or (None, None)
    if h.get("distortion_shape"):                 # a carved specimen (postprocess.shapes)
        lines.append(f"  shape distortion    {num(h['distortion_percent'], '.3g')} % (against the specimen's shape: "
                     "its faces' outer layers at the end of the stabilisation)")
    elif h.get("distortion_layers"):              # a prism: its faces' outer particle layers
        lines.append(f"  shape distortion    {num(h['distortion_percent'], '.3g')} % (its faces' outer particle layers "
                     f"after {num(h['stabilisation_time_s'])} s; the held body's bounding box "
                     f"{num(h.get('distortion_bounding_box_percent'), '.3g')} %, band {num(band[0], '.3g')} to "
                     f"{num(band[1], '.3g')} %)")
    else:
        lines.append(f"  shape distortion    {num(h['distortion_percent'], '.3g')} % (mean over the last 10 % of "
                     f"{num(h['stabilisation_time_s'])} s of stabilisation; band {num(band[0], '.3g')} to "
                     f"{num(band[1], '.3g')} %)")
    if h.get("n_loose"):
        lines.append(f"  loose particles     {h['n_loose']} ({'removed' if h.get('loose_action') == 'remove' else 'kept'}"
                     + ("; bounding box of every particle, loose ones too, " if h.get("distortion_layers")
                        else "; distortion of the held body; all particles ")
                     + f"{num(h.get('distortion_all_particles_percent'), '.3g')} %)")
    if h["E_Pa"] is None:
        lines.append("  E                   — (no linear segment or no compression stage)")
    else:
        lo, hi = h["E_window_strain"] or (None, None)
        lines.append(f"  E                   {h['E_Pa'] / 1e9:.4g} GPa (R^2 = {num(h['E_r2'], '.5f')}, "
                     f"axial strain {num(lo, '.3g')} to {num(hi, '.3g')})")
    trust = h.get("E_trust") or {}
    if trust.get("trusted") is False:
        need = (f"; final_strain >= {trust['final_strain_needed']:.3g}" if "final_strain_needed" in trust else "")
        lines.append(f"  E NOT TRUSTED       {'; '.join(trust['reasons'])}; about {trust['more_strain']:.3g} more "
                     f"axial strain needed{need}")
    if "strength_Pa" in h:
        sense = "tensile" if h.get("test_kind") in ("direct_tension", "brazilian") else "compressive"
        if h["strength_Pa"] is None:
            lines.append("  strength            — (no stress-strain curve)")
        else:
            lines.append(f"  strength            {h['strength_Pa'] / 1e6:.4g} MPa {sense} at axial strain "
                         f"{num(h['strain_at_peak'], '.3g')} (E above: pre-peak window)")
        ci, frac = h.get("crack_initiation_stress_Pa"), h.get("bonds_broken_fraction")
        lines.append(f"  broken bonds        {num(h['n_bonds_broken'], 'd')}"
                     f"{'' if frac is None else f' ({100 * frac:.3g} % of the bonds)'}; crack initiation "
                     f"{'—' if ci is None else f'{ci / 1e6:.4g} MPa'}; "
                     f"catalogue {h.get('broken_bonds_csv') or '—'}")
    if "nu" in h:
        lines.append(f"  nu                  {num(h['nu'])}")
    if h.get("speed_verdict"):
        lines.append(f"  speed preset        {h['speed_verdict']['sentence']}")
    if h["wall_time_s"]:
        lines.append("  wall time           " + ", ".join(f"{st} {num(t, '.3g')} s"
                                                       for st, t in h["wall_time_s"].items()))
    for key, why in h.get("missing_headlines", {}).items():
        lines.append(f"  no {key:<16} {why}")
    if h.get("errors"):
        lines.append(f"  damaged files       {len(h['errors'])} (listed in summary.json and the report)")
    if h["warnings"]:
        lines.append(f"  warnings            {len(h['warnings'])} (listed in summary.json and the report)")
    lines.append(f"  report              {h['report_html'] or '— (not written)'}")
    return "\n".join(lines)


def _img_b64(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(path.read_bytes()).decode("ascii")


#: one caption per figure key of summary["plots"] (format strings filled by :func:`figure_caption`)
FIGURE_CAPTIONS = {
    "fig4": "Fig. 4 — compaction: mean side- and end-wall pressure (a) and packing density (b) vs time; red dashed: "
            "our transition T_1 and D_1; green: the paper's T_1 and D_1 ({material}){speed}.",
    "fig5": "Fig. 5 — coordination number vs packing density: engine contact count (thermo), dump c_contacts, "
            "geometric overlap count, our Eq. (15) fit (D_i fixed at our D_1) and the paper's Eq. (15) curve with "
            "its Z_0, C, D_i ({material}).",
    "fig6": "Fig. 6 — side-wall pressure vs packing density with our Eq. (16) fit and the paper's Eq. (16) curve "
            "({material}, its p_c read in MPa). f of Eqs. (17)–(18) is given with p in MPa, the unit in which ours "
            "compares with the paper's (it states none; with p in Pa our f is {f_Pa}).",
    "fig7": "Fig. 7 — translational and rotational kinetic energy during stabilisation (log scale).{inert}",
    "fig8": "Fig. 8 — shape distortion during stabilisation: each face of the bounding box (of the held particles "
            "when the body keeps loose ones), the largest (black), the outer-layer measure (red; the headline is its "
            "last point), the bounding box's mean over the last 10 % of the stage (purple, with its min–max band) "
            "and the paper's final value ({material}, green). Log axis when the paper's value is more than 5x ours.",
    "fig9": "Fig. 9 — trajectories of sampled particles during stabilisation (x-z and y-z projections): each "
            "particle's path from its start (dot) to its end (cross), displacements magnified by the factor in "
            "the title so that they show at mm scale.",
    "fig9b": "Fig. 9b — distance of the sampled particles from their start vs time during stabilisation: 10–90 % "
             "band, median and largest.",
    "fig10": "Fig. 10 — end-wall pressure vs axial strain in compression: the fitted linear segment and our E "
             "(red), and a line of the paper's E ({material}) through the start of our segment (green).",
    "fig_confined": "Confined compression (docs/confined.md) — left: the deviatoric stress q = sigma_1 - sigma_3 "
                    "against the axial strain, the E fit in red; right: the volumetric strain (compaction > 0) and "
                    "the lateral strain (expansion > 0).",
    "fig_servo": "Confined compression — each side wall's (sigma_w - sigma_3) / sigma_3 through the consolidation "
                 "and the loading; dashed: the servo's 2 % goal.",
    "fig11": "Fig. 11 (not in the paper) — lateral vs axial strain of the body's outer particle layers per "
             "compression dump frame; the frames inside the E window and the fitted Poisson ratio nu.",
    "fig10t": "Fig. 10 (direct tension) — the grips' stress (tensile positive) vs the elongation between them: the "
              "fitted linear segment and our E in tension.",
    "fig12": "Fig. 12 (not in the paper) — the stress-strain curve to the stop of the test run to failure, its peak "
             "(the strength), the crack initiation ({crack_rule}) and E over the pre-peak window; dashed, right "
             "axis: the count of broken bonds.",
    "fig13": "Fig. 13 (not in the paper) — where the bonds broke: the midpoints of the broken bonds at their break "
             "in the x-z and y-z projections, coloured by the axial strain then, over the particles at the bonding "
             "state (grey).",
    "fig14": "Fig. 14 (not in the paper) — the angle between each broken bond and the load axis (0° along the load, "
             "90° across it), stacked by failure mode (the dominant term of LAMMPS's criterion), against the "
             "distribution of all the specimen's bonds scaled to the same count: a bar above the line is an "
             "orientation that breaks more than its share.",
    "fig15": "Fig. 15 (not in the paper) — the cumulative count of broken bonds against the axial strain, by failure "
             "mode; dotted: the strain at the peak stress.",
    "shape": "The specimen carved from the compacted packing (the particles whose centre lies inside the shape), at "
             "the start of the stabilisation, across and along its axis; dashed: the nominal outline, whose area and "
             "volume the measures use.",
    "brazilian": "The Brazilian test — the load (mean force of the two walls) against the walls' approach; the peak "
                 "load P gives the splitting tensile strength σ_t = 2 P / (π D t).",
}


def figure_caption(key: str, summary: dict) -> str:
    """The report's caption of figure ``key``, filled from the summary (specimen, wall factor, Fig. 7 note)."""
    k = summary.get("compaction_wall_speed_factor") or 1.0
    inert = summary.get("ke_rotational_inert")
    values = {"material": summary.get("material") or "no paper specimen",
              "speed": (f"; walls {k:.4g} x the paper's speed, top axis = time at the paper's speed, on which the "
                        f"paper's T_1 is drawn" if k != 1 else ""),
              "f_Pa": fmt((summary.get("fit_eq16") or {}).get("f")),
              "crack_rule": (summary.get("breakage") or {}).get("crack_initiation_rule") or "—",
              "inert": f" {inert['note'][0].upper()}{inert['note'][1:]}." if inert else ""}
    return FIGURE_CAPTIONS[key].format(**values) if key in FIGURE_CAPTIONS else f"Figure {key}"


def write_report(run_dir: Path, summary: dict, artefacts: dict) -> tuple[Path, Path]:
    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=False,
                             keep_trailing_newline=True, trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = fmt
    figures = [{"key": k, "path": p, "caption": figure_caption(k, summary)}
               for k, p in (summary.get("plots") or {}).items()]
    t2 = artefacts.get("table2")
    table2 = [] if t2 is None else t2.to_dict("records")
    verdict = summary.get("speed_verdict")
    ctx = {"s": summary, "rows": comparison_rows(summary, artefacts.get("scenario")),
           "speed_verdict": speed_verdict.sentence(verdict) if verdict else None,
           "speed_verdict_holds": bool(verdict and verdict.get("path") and verdict["holds"] and verdict["same_scenario"]),
           "reading": reading_section(artefacts.get("scenario_text")),
           "figures": figures, "table2": table2, "stages": summary.get("stages") or {},
           "paper_material": summary.get("material")}
    md = env.get_template("report.md.j2").render(**ctx)
    html_env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                                  trim_blocks=True, lstrip_blocks=True)
    html_env.filters["fmt"] = fmt
    for f in figures:
        f["src"] = _img_b64(run_dir / f["path"])
    html = html_env.get_template("report.html.j2").render(**ctx)
    md_path, html_path = run_dir / "report.md", run_dir / "report.html"
    md_path.write_text(md)
    html_path.write_text(html)
    return md_path, html_path
