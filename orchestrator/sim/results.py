"""Run folders: ``result.json`` (scenario, metrics, timings) and ``traces.csv`` (per step)."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from ringmpc.messages.names import PATH_CODES, PATH_NAMES, Exchange, QpPath
from ringmpc.messages.typed import to_jsonable
from ringmpc.orchestrator.sim.metrics import (
    input_totals,
    position_error_km,
    shell_position_error_km,
    timing_stats,
)  # fmt: skip
from ringmpc.orchestrator.sim.output import RunOutput
from ringmpc.orchestrator.sim.result_schema import RESULT_VERSION
from ringmpc.plant.shell import rows_by_plane

TRACE_COLUMNS = (
    "step", "t_s", "sat",
    "rho_m", "theta_rad", "z_m", "rho_dot_m_s", "theta_dot_rad_s", "z_dot_m_s",
    "x_eci_m", "y_eci_m", "z_eci_m", "vx_eci_m_s", "vy_eci_m_s", "vz_eci_m_s",
    "a_rho_m_s2", "a_t_m_s2", "a_z_m_s2", "setpoint_theta_rad", "solve_ms", "qp_path",
    "plans_missing", "rounds", "residual_rad",
)  # fmt: skip


def summarize(out: RunOutput) -> dict:
    """The result.json content for one run."""
    s, tr = out.scenario, out.traces
    kind = s.controller.kind
    dt_s = s.controller.dt_s
    total_input, delta_v = input_totals(tr.accel_rtn_m_s2, dt_s)
    # CentMPC solves one joint QP per step; the local controllers one per satellite and step.
    central = out.run.spec.central
    per_qp = tr.step_solve_s if central else tr.solve_s.ravel()
    paths = tr.qp_path[:, :1] if central else tr.qp_path
    counts = {name: int(np.sum(paths == code)) for name, code in PATH_CODES.items()}
    run = out.run
    shell = run.shell
    planes = shell.plane_of(tr.ids) if shell.planes > 1 else None
    radius_m = run.reference.radius_m
    final, per_plane = spacing_error(tr, -1, radius_m, planes)
    result = {
        "result_version": RESULT_VERSION,  # its layout (orchestrator/sim/result_schema.py)
        "controller": kind,
        "neighbors": s.controller.neighbors,
        "seed": s.ring.seed,
        "satellites": s.ring.satellites,
        "deorbited": sorted(out.deorbited + [sat for sat, _ in run.events.deorbits]),
        "deorbited_mid_run": [list(d) for d in run.events.deorbits],  # [sat, step]
        "survivors": tr.ring_ids(-1),
        "steps": tr.steps,  # as simulated (a stopped swarm has fewer)
        "dt_s": dt_s,
        "position_error_km": final,
        "position_error_history_km": error_history(tr, radius_m, planes),
        "total_input": total_input,
        "delta_v_m_s": delta_v,
        "optimization_time_s": float(np.sum(tr.step_solve_s)),
        "wall_time_s": out.wall_time_s,
        "qp": {
            "solves": int(per_qp.size),
            **timing_stats(per_qp),
            "failures": counts[QpPath.FALLBACK],
            "paths": counts,
        },
        "plans_missing": int(np.sum(tr.plans_missing)),
        "faults": faults_section(out.faults or {}, tr.ids, to_jsonable(run.links))
        | (out.run_faults or {}),
        "plant_rhs_evaluations": out.rhs_evaluations,
        "scenario": s.to_dict(),
    }
    if s.preset:  # what set the scenario's defaults (its values are in "scenario")
        result["preset"] = s.preset
    if run.forces.perturbed:  # beyond two-body: what holding the ring costs, and drag's share
        result["station_keeping"] = station_keeping(run, tr)
    result["guidance"] = run.world.guidance
    if tr.mean_cyl is not None:  # what the controllers were told: their error too
        told = MeanTraces(tr, run)
        result["mean_elements"] = {
            "position_error_km": spacing_error(told, -1, radius_m, planes)[0],
            "position_error_history_km": error_history(told, radius_m, planes),
        }
    if tr.links is not None:  # geometric links: what the plant announced
        result["links"] = links_section(tr.links, s.links)
    if out.run.spec.exchange == Exchange.ROUNDS:
        result["coop"] = coop_section(s, tr, out.run.spec.builtin)
    if planes is not None:
        result["shell"] = shell_section(run, tr, planes, per_plane)
    return result


def links_section(counts: np.ndarray, links) -> dict:
    """Geometric links: the links each satellite's sensing named, direct, relayed and out of
    sight (unreachable), in all and per step (messages.links.LINK_STATES)."""
    from ringmpc.messages.links import LINK_STATES

    named = {"direct": "direct", "relayed": "relayed", "out": "unreachable"}
    total = counts.sum(axis=0)
    per_step = counts.mean(axis=0) if len(counts) else np.zeros(3)
    return {
        "model": links.model,
        "relays": links.relays,
        "range_loss": links.range_loss,
        "links": {named[n]: int(total[i]) for i, n in enumerate(LINK_STATES)},
        "per_step": {named[n]: float(per_step[i]) for i, n in enumerate(LINK_STATES)},
        "unreachable_steps": int(np.sum(counts[:, 2] > 0)),  # steps with one out of sight
    }


def coop_section(s, tr, builtin: bool = True) -> dict:
    """dmpc-coop (or a plugin's rounds controller, ``builtin`` False): the exchanges each
    satellite took a step (at most ``iterations``, fewer when the tolerance, or the plugin,
    ended them) and the residual its last update saw, over the commands the plant got."""
    given = tr.rounds > 0  # a missing command, or a deorbited satellite, took no exchange
    rounds, residual = tr.rounds[given], tr.residual_rad[given]
    settings: dict = {"iterations": s.controller.iterations}
    if builtin:  # dmpc-coop's own stopping rule; a plugin has its own
        settings["tolerance"] = s.controller.tolerance
    if not rounds.size:
        return settings
    section = settings | {
        "rounds_per_step": {
            "mean": float(rounds.mean()),
            "median": float(np.median(rounds)),
            "p95": float(np.percentile(rounds, 95)),
            "max": int(rounds.max()),
        },
        "stopped_early": float(np.mean(rounds < s.controller.iterations)),
    }
    if builtin:  # a plugin reports no residual
        section["residual_rad"] = {
            "median": float(np.median(residual)),
            "p95": float(np.percentile(residual, 95)),
            "max": float(residual.max()),
        }
    return section


YEAR_S = 365.25 * 86400.0
KEEPING_SHARE = 0.25  # station keeping: the run's last quarter, after the re-spacing


def station_keeping(run, tr) -> dict:
    """The delta-v of the run's last quarter per satellite and year (the ring re-spaced by
    then: its cost is holding it), and what drag alone takes from the ring over the run and in
    that quarter: the integral of each ring satellite's drag deceleration, at each step's
    state (m/s; the make-up a perfect controller needs)."""
    dt_s = run.scenario.controller.dt_s
    first = int(round(tr.steps * (1.0 - KEEPING_SHARE)))
    window = tr.accel_rtn_m_s2[first:]
    held = tr.active[first:-1]
    sat_years = float(np.sum(held)) * dt_s / YEAR_S
    _, dv = input_totals(window * held[..., None], dt_s)
    out = {"from_step": first, "delta_v_m_s_per_sat_year": dv / sat_years if sat_years else None}
    if "drag" in run.forces.forces:
        drag = drag_delta_v_m_s(run, tr)
        out["drag_delta_v_m_s"] = float(drag.sum())
        out["drag_m_s_per_sat_year"] = float(drag[first:].sum()) / sat_years if sat_years else None
    return out


def drag_delta_v_m_s(run, tr) -> np.ndarray:
    """(steps,) the drag delta-v of the ring's satellites at each step (m/s)."""
    import dataclasses

    from ringmpc.plant.forces import Perturbations

    model = dataclasses.replace(run.forces, forces=("drag",))
    drag = Perturbations(model, run.craft, run.reference.mu_m3_s2)
    dt_s = run.scenario.controller.dt_s
    out = np.zeros(tr.steps)
    for k in range(tr.steps):  # every plant row (the craft's order), the ring's counted
        x = tr.eci_m[k]
        a = drag.accel(k * dt_s, x[:, :3], x[:, 3:])
        out[k] = float(np.sum(np.linalg.norm(a, axis=1)[tr.active[k]])) * dt_s
    return out


class MeanTraces:
    """A run's traces as its controllers saw them under mean guidance: the mean cylindrical
    states, and the positions they place each satellite at on its plane's chief (made for
    the steps asked, as :func:`spacing_error` reads them)."""

    def __init__(self, tr, run):
        self.steps, self.active, self.cyl = tr.steps, tr.active, tr.mean_cyl
        shell, ref = run.shell, run.reference
        self.dt_s = run.scenario.controller.dt_s
        if shell.planes > 1:
            self.refs = shell.plane_orbits(ref)
            self.rows = rows_by_plane(shell.plane_of(tr.ids))
        else:
            self.refs, self.rows = (ref,), [np.arange(len(tr.ids))]
        self.eci_m = self  # eci_m[k]: made on demand

    def __getitem__(self, k: int) -> np.ndarray:
        from ringmpc.plant.frames import cylindrical_to_eci

        k = k % (self.steps + 1)
        out = np.empty_like(self.cyl[k])
        for ref, rows in zip(self.refs, self.rows, strict=False):
            if len(rows):
                out[rows] = cylindrical_to_eci(self.cyl[k][rows], k * self.dt_s, ref)
        return out


def spacing_error(tr, k: int, radius_m: float, planes) -> tuple[dict, list | None]:
    """Step k's position error (mean, max km) over the ring or the shell (``planes``: each
    trace column's plane, None for the one ring), and the shell's per plane."""
    ring = tr.active[k]
    r, theta = tr.eci_m[k][ring, :3], tr.cyl[k][ring, 1]
    if planes is None:
        return position_error_km(r, theta, radius_m), None
    return shell_position_error_km(r, theta, radius_m, planes[ring])


def shell_section(run, tr, planes: np.ndarray, per_plane: list) -> dict:
    """The Walker shell's geometry and each plane's metrics (result.json "shell")."""
    s = run.scenario
    w = s.shell
    rows = []
    for j, (error, cols) in enumerate(zip(per_plane, rows_by_plane(planes), strict=False)):
        total, dv = input_totals(tr.accel_rtn_m_s2[:, cols], s.controller.dt_s)
        rows.append({
            "plane": j,
            "survivors": int(np.sum(tr.active[-1][cols])),
            "position_error_km": error,
            "total_input": total,
            "delta_v_m_s": dv,
        })  # fmt: skip
    return {
        "walker": f"{s.orbit.inclination_deg:g}: {s.ring.satellites}/{w.planes}/{w.phasing}",
        "planes": w.planes,
        "per_plane": run.shell.per_plane,
        "phasing": w.phasing,
        "raan_spread_deg": w.raan_spread_deg,
        "failures": w.failures,
        "per_plane_metrics": rows,
    }


HISTORY_EVERY_STEPS = 25


def error_history(tr, radius_m: float, planes=None, every: int = HISTORY_EVERY_STEPS) -> dict:
    """The mean position error (km) every ``every`` steps and at the end: how fast the ring
    (or the shell, ``planes`` as in :func:`spacing_error`) converges, not only where it ends
    (docs/LINKS.md reads rates off it)."""
    sampled = sorted({*range(0, tr.steps + 1, every), tr.steps})
    means = {k: spacing_error(tr, k, radius_m, planes)[0]["mean"] for k in sampled}
    known = [k for k in sampled if np.isfinite(means[k])]  # a step no truth came of: left out
    return {"steps": known, "mean": [means[k] for k in known]}


FAULT_KEYS = (
    "dropped", "delayed", "rejected", "plan_shifted", "plan_sensed", "deadline_misses",
    "crashes", "restarts", "resent",
)  # fmt: skip


def faults_section(per_sat: dict, ids, model: dict) -> dict:
    """Fault counters per satellite and in total; absent counters are zero."""
    rows = {str(i): {k: int(per_sat.get(i, {}).get(k, 0)) for k in FAULT_KEYS} for i in ids}
    total = {k: sum(r[k] for r in rows.values()) for k in FAULT_KEYS}
    return {"model": model, "total": total, "per_sat": rows}


def write_traces(path: Path, out: RunOutput) -> None:
    tr = out.traces
    dt_s = out.scenario.controller.dt_s
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRACE_COLUMNS)
        nan3 = [float("nan")] * 3
        for k in range(tr.steps + 1):
            last = k == tr.steps
            for col, sat in enumerate(tr.ids):
                cmd = nan3 if last else tr.accel_rtn_m_s2[k, col].tolist()
                extra = (
                    [float("nan"), float("nan"), "", 0, 0, float("nan")]
                    if last
                    else [
                        tr.setpoint[k, col],
                        tr.solve_s[k, col] * 1e3,
                        PATH_NAMES[int(tr.qp_path[k, col])],
                        int(tr.plans_missing[k, col]),
                        int(tr.rounds[k, col]),
                        tr.residual_rad[k, col],
                    ]
                )
                w.writerow(
                    [
                        k,
                        k * dt_s,
                        sat,
                        *tr.cyl[k, col].tolist(),
                        *tr.eci_m[k, col].tolist(),
                        *cmd,
                        *extra,
                    ]
                )


def read_traces(path) -> dict[str, np.ndarray]:
    """traces.csv -> columns as arrays (qp_path as strings)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    cols = {}
    for k, name in enumerate(header):
        values = [r[k] for r in body]
        if name == "qp_path":
            cols[name] = np.array(values)
        elif name in ("step", "sat", "plans_missing", "rounds"):
            cols[name] = np.array(values, dtype=int)
        else:
            cols[name] = np.array(values, dtype=float)
    return cols


class WriteError(RuntimeError):
    """A run folder that could not be written (a full disk, a quota, permissions): one line
    naming the path and what failed, and where what could be kept went."""


def write_run(out_dir: Path, out: RunOutput, extra: dict | None = None, adjust=None) -> dict:
    """Write result.json and traces.csv atomically (a half-written folder never looks done);
    ``adjust(result)``: a last say on the summary (what a partial run cannot know).

    When traces.csv cannot be written, its partial file is removed (which frees the space it
    took) and result.json is written without it, saying so; when result.json cannot be
    written either, it goes to the temporary folder. Either way WriteError names the path, what
    failed and where the result is."""
    out_dir.mkdir(parents=True, exist_ok=True)
    result = summarize(out)
    if extra:
        result.update(extra)
    if adjust is not None:
        result = adjust(result)
    traces = out_dir / "traces.csv"
    try:
        _atomic(traces, lambda path: write_traces(path, out))
    except OSError as exc:
        failed = f"cannot write {traces}: {exc.strerror or exc}"
        result["traces_csv"] = f"not written: {exc.strerror or exc}"
        where = _write_result_somewhere(out_dir, result)
        raise WriteError(f"{failed} ({where})") from None
    try:
        _atomic(out_dir / "result.json", lambda path: path.write_text(_json(result)))
    except OSError as exc:
        where = _write_result_somewhere(out_dir, result, tried=True)
        raise WriteError(
            f"cannot write {out_dir / 'result.json'}: {exc.strerror} ({where})"
        ) from None
    return result


def _json(result: dict) -> str:
    return json.dumps(result, indent=2) + "\n"


def _atomic(path: Path, write) -> None:
    """``write(tmp)``, then the rename: a reader sees the whole file or none; a failed write
    leaves nothing behind."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError:
        tmp.unlink(missing_ok=True)
        raise


def _write_result_somewhere(out_dir: Path, result: dict, tried: bool = False) -> str:
    """result.json in the run folder, else in the temporary folder: where it went, said."""
    import tempfile

    if not tried:
        try:
            _atomic(out_dir / "result.json", lambda path: path.write_text(_json(result)))
            return f"{out_dir / 'result.json'} written without it"
        except OSError:
            pass
    try:
        rescue = Path(tempfile.mkdtemp(prefix=f"ringmpc-result-{out_dir.name}-"))
        (rescue / "result.json").write_text(_json(result))
        return f"the result went to {rescue / 'result.json'}"
    except OSError as exc:
        return f"and no result could be written anywhere: {exc.strerror}"


def human_summary(result: dict) -> str:
    pe, qp = result["position_error_km"], result["qp"]
    total, dv, opt = result["total_input"], result["delta_v_m_s"], result["optimization_time_s"]
    return (
        f"{result['controller']}  p={result['neighbors']}  {len(result['survivors'])}/"
        f"{result['satellites']} satellites (deorbited {result['deorbited']})  "
        f"{result['steps']} steps\n"
        f"  position error   mean {pe['mean']:.3f} km   max {pe['max']:.3f} km\n"
        + (
            f"  total input      {total:.4f} m/s^2   delta-v {dv:.2f} m/s\n"
            if total is not None
            else "  total input      unknown (the commands died with the plant)\n"
        )
        + shell_summary(result.get("shell"))
        + links_summary(result.get("links"))
        + (
            f"  optimization     {opt:.2f} s   QP median {_ms(qp['median_ms'])}"
            f"  p95 {_ms(qp['p95_ms'])}  ({qp['solves']} solves, {qp['failures']} fallbacks)\n"
            if opt is not None
            else "  optimization     unknown (the commands died with the plant)\n"
        )
        + f"  wall time        {result['wall_time_s']:.2f} s"
    )


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f} ms"


def links_summary(links: dict | None) -> str:
    """One line on geometric links: per step, the links named by state."""
    if not links:
        return ""
    per = links["per_step"]
    return (
        f"  links            {links['model']}, relays {links['relays']}: per step "
        f"{per['direct']:.1f} direct, {per['relayed']:.1f} relayed, "
        f"{per['unreachable']:.1f} unreachable\n"
    )


def shell_summary(shell: dict | None) -> str:
    """One line on the planes: the best and worst plane's mean error."""
    if not shell:
        return ""
    rows = [r for r in shell["per_plane_metrics"] if r["position_error_km"] is not None]
    best = min(rows, key=lambda r: r["position_error_km"]["mean"])
    worst = max(rows, key=lambda r: r["position_error_km"]["mean"])
    return (
        f"  shell            {shell['walker']}  plane mean error from "
        f"{best['position_error_km']['mean']:.3f} km (plane {best['plane']}) to "
        f"{worst['position_error_km']['mean']:.3f} km (plane {worst['plane']})\n"
    )
