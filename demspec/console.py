"""What the `demspec` command prints beyond one line: the status tables of a chain and of a sweep, a sweep's table
(`demspec compare SWEEP_DIR`), the speed preset of `demspec info` and the bash completion script. The library
functions these read return data (runner.chain.status, runner.arrays.sweep_status); the printing is here."""
from __future__ import annotations

import argparse
from pathlib import Path

from demspec.errors import UsageError


def speed_lines(speed: dict) -> list[str]:
    """What speed.preset resolved to (generator/speed.py fast_speed), for `demspec info`."""
    if speed["preset"] != "fast":
        return ["speed preset        paper: the scenario's own wall speeds and time step"]
    f, g, c = speed["fast"], speed["given"], speed["criteria"]
    return [
        f"speed preset        fast: p_ref = {f['reference_pressure_Pa']:.4g} Pa (k_n/(kappa d), kappa = "
        f"{c['stiffness_level']:g}, d = {f['mean_diameter_m']:.4g} m)",
        f"  compaction walls  x{f['compaction_speed_factor']:.4g}: {g['compaction.wall_velocity']} -> "
        f"[{', '.join(f'{v:.4g}' for v in f['compaction_wall_velocity'])}] m/s, inertial number "
        f"{f['compaction_inertial_number']['scenario']:.3g} -> {f['compaction_inertial_number']['fast']:.3g}",
        f"  compression walls {g['compression.wall_velocity']:g} -> {f['compression_wall_velocity']:.4g} m/s, "
        + (f"a test to failure: {cap['round_trips']:g} elastic round trips per bond failure strain "
           f"{cap['bond_failure_strain']:.3g} (c = {cap['wave_speed_m_per_s']:.4g} m/s)"
           if (cap := f.get("compression_failure_cap")) and cap["wall_velocity"] <= f["compression_wall_velocity"]
           else f"inertial number {f['compression_inertial_number']['scenario']:.3g} -> "
                f"{f['compression_inertial_number']['fast']:.3g}"),
        f"  time step         {c['dt_fraction']:g} x the critical step (dt above); thermo every "
        f"{f['thermo_interval']} steps (was {g['output.thermo_interval']})",
    ]


def print_chain_status(run_dir: Path) -> int:
    """Each job step's state; exit code 1 when a step failed, else 0."""
    from demspec.runner import chain

    state = chain.status(run_dir)
    record = state["record"]
    head = f"{run_dir}"
    if record:
        head += f": chain submitted {record['submitted_at']} (jobs {', '.join(j['job_id'] for j in record['jobs'])})"
    else:
        head += ": no jobs submitted (markers only)"
    print(head)
    print(f"  {'stage':<14} {'state':<14} {'job':<8} detail")
    for r in state["rows"]:
        print(f"  {r['stage']:<14} {r['state']:<14} {r['job_id']:<8} {r['detail']}")
    for r in state["failed"]:
        print(f"failed: {r['stage']} (job {r['job_id']}): {r['detail']}")
    if not state["queryable"]:
        print("(scontrol not found: states of jobs come from the output files only)")
    return 1 if state["failed"] else 0


def print_sweep_status(sweep_dir: Path) -> int:
    """Each variant's state and stages; the sweep's Slurm arrays when it was submitted. Exit 1 when one failed."""
    from demspec.runner.arrays import sweep_status

    state = sweep_status(sweep_dir)
    study, record, jobs = state["study"], state["record"], state["jobs"]
    print(f"{sweep_dir}: sweep of {record['scenario_name']} over {', '.join(study.keys)}, "
          f"{len(study.variants)} variant(s)" + (f"; submitted {jobs['submitted_at']}" if jobs else ""))
    width = max(len(v.name) for v in study.variants)
    print(f"  {'variant':<{width}} {'state':<8} stages done")
    for v in state["variants"]:
        print(f"  {v['name']:<{width}} {v['state']:<8} {', '.join(v['done']) or '-'}"
              + (f"  ({v['error']})" if v["error"] else ""))
    if jobs:
        print(f"  {'array':<8} {'stage':<14} tasks")
        for a in state["arrays"]:
            summary = ", ".join(f"{c} {s}" for s, c in sorted(a["counts"].items())) or "finished (not in the queue)"
            print(f"  {a['job_id']:<8} {a['stage']:<14} {summary}" + (f": {a['line']}" if a["line"] and a["bad"] else ""))
    for name in state["failed"]:
        print(f"failed: {name}")
    return 1 if state["failed"] else 0


def compare_sweeps(a: Path, b: Path | None, out: Path | None) -> int:
    """One sweep directory: its variants side by side (sweep.csv, plots, report; the table printed). Two sweep
    directories: every variant they share compared as two runs (postprocess.compare) into OUT/<variant>/."""
    from demspec.layout import REPORT_HTML, SWEEP_CSV
    from demspec.postprocess import compare as run_compare
    from demspec.postprocess.sweep_report import HEADLINE, write_sweep_outputs
    from demspec.runner.sweep import is_study_dir, read_record

    a = Path(a)
    if b is None:
        if not is_study_dir(a):
            raise UsageError("RUN_A", str(a), "is not a sweep directory (no sweep.json)")
        table = write_sweep_outputs(a)
        keys = read_record(a)["keys"]
        columns = ["variant", *keys, "status", *[m for m in HEADLINE if m in table]]
        print(table[columns].to_string(index=False))
        print(f"compare: {len(table)} variants of {a} in {a / SWEEP_CSV}, {a / REPORT_HTML}")
        return 0
    b = Path(b)
    if not (is_study_dir(a) and is_study_dir(b)):
        raise UsageError("RUN_B", str(b), "a sweep directory is compared alone (its variants) or with another "
                                          "sweep directory (variant by variant), not with a run directory")
    names_b = {v["name"] for v in read_record(b)["variants"]}
    common = [v["name"] for v in read_record(a)["variants"] if v["name"] in names_b]
    if not common:
        raise UsageError("RUN_B", str(b), f"has no variant in common with {a}")
    out = Path(out) if out is not None else a / f"compare-{b.name}"
    for name in common:
        run_compare.compare(a / name, b / name, out / name)
    print(f"compare: {len(common)} common variant(s) of {a} and {b} in {out}/<variant>/")
    return 0


def bash_completion(parser: argparse.ArgumentParser) -> str:
    """A bash completion script for `demspec`, generated from the argument parser: commands, each command's
    options, the choices of options that have them and the scenario keys after --set; files otherwise."""
    from demspec.generator.scenario import SCHEMA

    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    top = [o for a in parser._actions for o in a.option_strings]
    lines = ["# bash completion for demspec, generated by `demspec completion bash`",
             '# use: eval "$(demspec completion bash)"  (e.g. in ~/.bashrc)',
             "_demspec() {",
             '    local cur="${COMP_WORDS[COMP_CWORD]}" prev="${COMP_WORDS[COMP_CWORD-1]}" opts=""',
             "    if [[ $COMP_CWORD -eq 1 ]]; then",
             f'        COMPREPLY=($(compgen -W "{" ".join(list(sub.choices) + top)}" -- "$cur")); return',
             "    fi",
             '    case "$prev" in',
             "        --set)",
             "            compopt -o nospace 2>/dev/null",
             f'            COMPREPLY=($(compgen -W "{" ".join(_set_keys(SCHEMA))}" -- "$cur")); return;;',
             "    esac",
             '    case "${COMP_WORDS[1]}" in']
    for name, p in sub.choices.items():
        opts = [o for a in p._actions for o in a.option_strings]
        lines.append(f'        {name}) opts="{" ".join(opts)}"')
        for a in p._actions:
            if a.choices and a.option_strings:
                lines.append(f'            [[ "$prev" == {a.option_strings[-1]} ]] && '
                             f'{{ COMPREPLY=($(compgen -W "{" ".join(map(str, a.choices))}" -- "$cur")); return; }}')
            elif a.choices and not a.option_strings:
                lines.append(f'            [[ $COMP_CWORD -eq 2 ]] && '
                             f'{{ COMPREPLY=($(compgen -W "{" ".join(map(str, a.choices))}" -- "$cur")); return; }}')
        lines.append("            ;;")
    lines += ["    esac",
              '    if [[ "$cur" == -* ]]; then COMPREPLY=($(compgen -W "$opts" -- "$cur")); return; fi',
              "    COMPREPLY=()   # files and folders (complete -o default)",
              "}",
              "complete -o default -F _demspec demspec", ""]
    return "\n".join(lines)


def _set_keys(schema: dict) -> list[str]:
    """`section.key=` for every scalar key of the scenario schema (the values --set accepts)."""
    keys = []
    for section, entries in schema.items():
        for key, spec in entries.items():
            if getattr(spec, "kind", "") != "table":
                keys.append(f"{section}.{key}=" if section else f"{key}=")
    return keys


def info_lines(s: dict, d: dict) -> list[str]:
    """What `demspec info` prints of a scenario `s` and its derived physics `d` (generate.derived_physics)."""
    out = []
    c = d["size_classes"]
    out.append(f"scenario            {s['name']}: {s['description']}")
    out.append(f"particles           {d['n_particles']} ({s['packing']['kind']})")
    out.append(f"initial density     D0 = {d['initial_packing_density']:.4f} (solid volume / box volume)")
    spec = s.get("specimen") or {}
    if spec.get("shape", "prism") != "prism":     # a carved specimen (generator.shapes)
        from demspec.generator import shapes

        lengths = ", ".join(f"{k} {spec[k]:g} m" for k in shapes.SHAPE_KEYS[spec["shape"]])
        out.append(f"specimen            {spec['shape']} ({lengths}, axis {'xyz'[shapes.SHAPE_AXIS[spec['shape']]]}), "
                   "carved at fragmentation: the particles whose centre lies inside, centred on the box")
    out.append(f"size classes        {c['count']} (atom types 1..{c['count']}; walls type {c['count'] + 1}); "
          f"k_n of any pair within {100 * c['kn_bound']:.2f} % of its exact Eq. (9) value "
          f"(tolerance {100 * c['tolerance']:.1f} %)")
    out.append(f"  {'class':>5} {'radius [m]':>12} {'k_n [N/m] Eq.9':>15} {'k_t [N/m] Eq.10':>16} {'k_n wall [N/m]':>15}")
    for i in range(c["count"]):
        out.append(f"  {i + 1:>5} {c['radii_m'][i]:>12.5g} {c['kn_N_per_m'][i]:>15.5g} {c['kt_N_per_m'][i]:>16.5g} "
              f"{c['kn_wall_N_per_m'][i]:>15.5g}")
    if d["dt_source"] == "Eq. (14)":
        source = "Eq. (14), smallest particle"
    else:
        source = f"{d['dt_source']}; Eq. (14) would give {d['dt_eq14_s']:.5g} s"
    out.append(f"time step           dt = {d['dt_s']:.5g} s ({source}; critical {d['dt_critical_s']:.5g} s)")
    for stage, steps in d["stage_steps"].items():
        # compression: the run measures the body after stabilisation; the packing's z-extent stands in for it here
        note = " (estimated from the packing's length)" if stage == "compression" else ""
        out.append(f"  {stage:<17} {d['stage_time_s'][stage]:.6g} s = {steps} steps{note}")
    return out + speed_lines(d["speed"])


# What the gas-phase loop rate (the first 2000 compaction steps) says of each engine stage, as (low, high) factors on
# the loop time it predicts. The compaction ends dense: contacts and their history add to the six moving wall
# meshes, so its loop runs up to ~3x longer per particle-step (x2.3 on mono at the fast preset). The stabilisation
# has no walls and, with fragmentation.contacts = "exclude", bonds in place of contacts: its loop runs 2-4x faster
# per particle-step than the gas phase. The compression has two walls and the bonds: up to 1.5x faster. With
# contacts = "keep" the bonded stages also carry every contact (around the gas rate). Each stage also pays the
# measured start-up once (reading the data file and meshes, the first neighbour lists): on tiny, most of its time.
# The ranges held every stage of tiny and of mono at the fast preset, on 1 rank.
RATE_FACTORS = {"compaction": (1.0, 3.0), "stabilisation": (0.15, 1.0), "compression": (0.3, 1.0)}
RATE_FACTORS_KEEP = {"stabilisation": (0.5, 1.5), "compression": (0.5, 1.5)}
_RATE_WHY = {"compaction": "contacts form as it densifies: slower",
             "stabilisation": "no walls, bonds in place of contacts: faster",
             "compression": "two walls, bonds in place of contacts: faster"}


def rate_lines(s: dict, d: dict, rate: float, ranks: int, startup_s: float = 0.0) -> list[str]:
    """What `demspec info --rate` prints: the measured loop rate and start-up, then each engine stage's time as a
    range: start-up + steps x N / rate x RATE_FACTORS (the measurement is the compaction's first steps, the gas
    phase, not the stage's own)."""
    out = [f"measured rate       {rate:.3g} particle-steps/s in the time-step loop, start-up {startup_s:.2g} s "
           f"({s['engine']['name']}, {ranks} rank(s), first 2000 steps of compaction: the gas phase)"]
    keep = s["fragmentation"]["contacts"] == "keep"
    for stage, steps in d["stage_steps"].items():
        lo, hi = (RATE_FACTORS_KEEP if keep else {}).get(stage, RATE_FACTORS.get(stage, (1.0, 1.0)))
        loop = steps * d["n_particles"] / rate
        out.append(f"  {stage:<17} ~{_duration(startup_s + loop * lo)} to {_duration(startup_s + loop * hi)} "
                   f"(start-up + {_duration(loop)} of loop at the gas-phase rate x {lo:g}-{hi:g}: "
                   f"{_RATE_WHY.get(stage, 'as measured')})")
    return out


def _duration(seconds: float) -> str:
    return f"{seconds:.2g} s" if seconds < 90 else f"{seconds / 60:.2g} min"
