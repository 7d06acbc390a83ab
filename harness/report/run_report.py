"""report.json (every number, for machines) and report.md (the same, for people) of a run.

report.json layout (schema "vo-harness.report/2"): status (COMPLETE, NAVIGATOR_FAILED, INTERRUPTED,
WRITE_FAILED; harness.run.runner.STATUSES), scenario (as loaded), scenario_file, seed, versions
(software + GL renderer), run (frames scheduled and flown, timing, tracking states, failures),
calibration, score (harness.scoring.evaluate with the scenario's options, anchored at the first
pose by default, the hindsight SE(3) / Sim(3) fits in its "hindsight" block; docs/scoring.md),
score_error (why there is no score, or null), metrics (the flat names the gate reads), gate (per
criterion and check: value, threshold, verdict), sink (the MAVLink checks, docs/mavlink.md), ekf (with
the autopilot in the loop: the EKF's track scored, its flags, messages and dataflash figures,
docs/ekf_in_the_loop.md; null otherwise), ahrs (the autopilot's attitude error over the frames:
AhrsFrameErrors.summary(), docs/missions.md), passed, bookmarks (the frames to look at first:
harness.report.bookmarks), baseline (the comparison with a baseline run, when ``--baseline`` gave one:
harness.report.compare), outputs (file names in the run directory). report.html
(harness.report.html_report) is the same for a browser, self-contained. Files are written to a
temporary name and renamed, so a report on disk is always whole; the run folder's RUN_INCOMPLETE marker
goes only after it.
"""

from __future__ import annotations

import json
import math
import os
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from harness.camera.calibration_error import calibration_summary
from harness.report.bookmarks import open_command
from harness.report.numbers import format_number

SCHEMA = "vo-harness.report/2"

OUTPUTS = {"report_json": "report.json", "report_md": "report.md", "report_html": "report.html",
           "junit": "junit.xml", "gt_tum": "gt.tum",
           "est_tum": "est.tum", "tlog": "mavlink.tlog", "sink_report_json": "sink_report.json",
           "sink_report_md": "sink_report.md", "recording": "recording.rrd", "navigator_log": "navigator.log",
           "ekf_tum": "ekf.tum", "autopilot_tlog": "autopilot.tlog", "sitl_log": "sitl/sitl.log"}


def _plain(value):
    """numpy and other values -> JSON-safe plain values (NaN/inf -> None)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    if isinstance(value, Path):
        return str(value)
    return value


def build_report(*, scenario, scenario_path, versions, run, score, score_error, sink, gate, metrics,
                 passed, out_dir: Path, plots, calibration, ekf: dict | None = None, ahrs: dict | None = None,
                 bookmarks=(), baseline: dict | None = None, calibration_truth=None) -> dict:
    """report.json's content. calibration: what the navigator was told; calibration_truth: the camera as
    simulated (None: the same; they differ with camera.calibration_error or reported_calibration)."""
    written_here = ("report_json", "report_md", "report_html")
    outputs = {k: v for k, v in OUTPUTS.items() if (out_dir / v).exists() or k in written_here}
    outputs["plots"] = [str(Path(p).relative_to(out_dir)) for p in plots]
    return _plain({
        "schema": SCHEMA,
        "status": run["status"],
        "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "scenario_name": scenario.name,
        "scenario_file": str(scenario_path) if scenario_path else None,
        "run_dir": str(out_dir),
        "seed": scenario.seed,
        "terrain_seed": scenario.terrain.seed,
        "scenario": scenario.model_dump(mode="json"),
        "versions": versions,
        "calibration": calibration_summary(calibration),
        "calibration_truth": calibration_summary(calibration_truth if calibration_truth is not None else calibration),
        "run": run,
        "score": score,
        "score_error": score_error,
        "metrics": metrics,
        "gate": gate.to_dict(),
        "passed": passed,
        "sink": sink,
        "ekf": ekf,
        "ahrs": ahrs,
        "bookmarks": [b.to_dict() for b in bookmarks],
        "baseline": baseline,
        "outputs": outputs,
    })


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(out_dir: Path, report: dict) -> None:
    """report.json, report.md and report.html into ``out_dir``."""
    from harness.report.html_report import report_html

    _atomic_write(out_dir / "report.json", json.dumps(report, indent=2, allow_nan=False) + "\n")
    _atomic_write(out_dir / "report.md", report_markdown(report))
    _atomic_write(out_dir / "report.html", report_html(report, out_dir))


def report_markdown(r: dict) -> str:
    """The report for people: verdict, gate, headline metrics, run, link checks, versions."""
    run, score = r["run"], r.get("score") or {}
    hind = score.get("hindsight") or {}
    se3, sim3 = hind.get("se3") or {}, hind.get("sim3") or {}
    lines = [f"# vo-harness run: {r['scenario_name']}", "",
             f"**{'PASSED' if r['passed'] else 'FAILED'}** ({r['status']}) — scenario "
             f"`{r.get('scenario_file') or r['scenario_name']}`, seed {r['seed']} (terrain seed {r['terrain_seed']}), "
             f"{r['created_utc']}", ""]
    failure = run.get("navigator_failure")
    if failure:
        lines += [f"> Navigator failure ({failure['kind']}): {failure['message']}"
                  + (f" — log: `{Path(failure['log']).name}`" if failure.get("log") else ""), ""]
    if run.get("interrupted"):
        lines += [f"> INTERRUPTED by {run['interrupted']} after {run['frames_run']} of {run['frames_scheduled']} "
                  "frames; the report covers the frames flown, scored against all that were scheduled.", ""]
    if run.get("write_error"):
        lines += [f"> Stopped: {run['write_error']}", ""]
    if r.get("score_error"):
        lines += [f"> No score: {r['score_error']}", ""]
    lines += ["## Gate", "", "| criterion | value | verdict | reason |", "|---|---|---|---|"]
    for c in r["gate"]["criteria"]:
        check = c["metric"].startswith(("mavlink.", "run."))
        value = "" if check else format_number(c.get("value"), 4)
        lines.append(f"| `{c['name']}` | {value} | {c['verdict']} | {str(c.get('reason', '')).replace('|', '/')} |")
    if not r["gate"]["criteria"]:
        lines.append("| (no criteria) | | | |")
    cov = score.get("coverage") or {}
    ape = score.get("ape_trans") or {}
    axes = score.get("ape_trans_axes") or {}
    rot = score.get("ape_rot_deg") or {}
    method = (score.get("alignment") or {}).get("method", "–")
    lines += ["", "## Accuracy (from the poses the MAVLink sink received)", "",
              f"The headline is what the aircraft lives with: the estimate anchored where it starts (`{method}`), "
              "no fit to the truth afterwards. The SE(3) / Sim(3) rows are hindsight fits over the whole run, "
              "for comparison with tools and papers only.", "",
              "| metric | value |", "|---|---|",
              f"| coverage (matched / scheduled frames) | {format_number(cov.get('ratio'), 4)} ({cov.get('matched', '–')} / "
              f"{cov.get('expected', '–')}) |",
              f"| distance flown | {format_number(run.get('distance_m'), 1, ' m')} in {format_number(run.get('duration_s'), 1, ' s')} |",
              f"| **ATE RMSE, {method} (GPS-denied)** | {format_number(ape.get('rmse'), 3, ' m')} "
              f"({format_number(r['metrics'].get('ate_rmse_pct_distance'), 3, ' %')} of distance), max {format_number(ape.get('max'), 3, ' m')} |",
              f"| ATE RMSE per axis x / y / z | {' / '.join(format_number((axes.get(a) or {}).get('rmse'), 3) for a in ('x', 'y', 'z'))} m |",
              f"| final position error | {format_number((score.get('final') or {}).get('ape_trans_m'), 3, ' m')} |",
              f"| rotation RMSE (geodesic) | {format_number(rot.get('rmse'), 3, ' deg')} |",
              f"| ATE RMSE, SE(3) fit (hindsight) | {format_number((se3.get('ape_trans') or {}).get('rmse'), 3, ' m')} |",
              f"| ATE RMSE, Sim(3) fit (hindsight) | {format_number((sim3.get('ape_trans') or {}).get('rmse'), 3, ' m')} "
              f"(scale {format_number((sim3.get('alignment') or {}).get('scale'), 4)}) |"]
    lines += _ekf_markdown(r.get("ekf"))
    lines += ["", "## Run", "", "| | |", "|---|---|",
              f"| status | {r['status']}: {run.get('status_meaning', '')} |",
              f"| frames | {run['frames_run']} of {run['frames_scheduled']} |",
              f"| tracking states | {', '.join(f'{k} {v}' for k, v in sorted(run['states'].items()))} |",
              f"| wall time | {format_number(run['wall_s'], 1, ' s')} ({format_number(run.get('fps_wall'), 2)} frames/s) |",
              f"| render + camera ms (mean / p95) | {format_number(run['render_ms']['mean'], 1)} / {format_number(run['render_ms']['p95'], 1)} |",
              f"| frames from | {frames_from_words(run.get('frames_from'))} |",
              f"| navigator ms (mean / p95) | {format_number(run['navigator_ms']['mean'], 1)} / {format_number(run['navigator_ms']['p95'], 1)} |",
              f"| MAVLink messages sent | {run['messages_sent']} |"]
    rt = run.get("realtime")
    if rt:
        lines.append(f"| real time at {format_number(rt['fps_camera'], 0)} fps | {rt['frames_delivered']} frames delivered, "
                     f"{rt['frames_dropped_by_navigator']} dropped by the navigator, {rt['frames_skipped_by_harness']} "
                     f"skipped by the harness, **{rt['render_stalls']} render stalls "
                     f"({format_number(rt['render_stall_s'], 2, ' s')})**; frames to the navigator over "
                     f"{rt.get('frame_path') or '–'} |")
    ahrs = (r.get("ahrs") or {}).get("error") or {}
    if ahrs:
        lines.append(f"| AHRS error ({r['ahrs']['filter']}), RMSE / max roll, pitch, yaw | "
                     + ", ".join(f"{format_number(ahrs.get(f'{a}_rmse_deg'), 2)} / {format_number(ahrs.get(f'{a}_max_deg'), 2)}"
                                 for a in ("roll", "pitch", "yaw")) + " deg |")
    sink = r.get("sink") or {}
    checks = sink.get("checks") or {}
    if checks:
        lat = sink.get("latency") or {}
        lines += ["", f"## MAVLink link: {sink.get('status', '–').upper()} (details in sink_report.md)", "",
                  f"Latency, exposure middle to arrival: mean {format_number(lat.get('mean_ms'), 1)} ms, "
                  f"p95 {format_number(lat.get('p95_ms'), 1)} ms, max {format_number(lat.get('max_ms'), 1)} ms "
                  f"(VISO_DELAY_MS {format_number(lat.get('viso_delay_ms'), 0)}).", "",
                  "| check | status | count | summary |", "|---|---|---|---|"]
        for name, c in checks.items():
            summary = str(c.get("summary", "")).replace("|", "/")
            lines.append(f"| {name} | {c.get('status')} | {c.get('count', '')} | {summary} |")
    lines += bookmarks_markdown(r)
    lines += baseline_markdown(r.get("baseline"))
    plots = r["outputs"].get("plots") or []
    if plots:
        lines += ["", "## Plots", ""] + [f"![{Path(p).stem}]({p})" for p in plots]
    v = r["versions"]
    lines += ["", "## Versions", "", f"GL renderer: {v.get('gl_renderer')} ({v.get('gl_version')})", "",
              ", ".join(f"{k} {val}" for k, val in v.items() if k not in ("gl_renderer", "gl_version") and val), "",
              "## Files", "", ", ".join(f"`{name}`" for key, name in r["outputs"].items() if key != "plots"), "",
              "Open the recording with `rerun recording.rrd`.", ""]
    return "\n".join(lines)


def frames_from_words(origin: dict | None) -> str:
    """report.json run.frames_from (FrameSource.origin()) in words."""
    if not origin or origin.get("kind") != "cache":
        return "rendered live"
    m = origin.get("manifest") or {}
    how = f", {m['workers']} workers ({m['mode']})" if m.get("workers") else ""
    return (f"read from the frame cache, entry {origin['key']} (rendered ahead in "
            f"{format_number(m.get('render_s'), 1, ' s')}{how})")


def _ekf_markdown(ekf: dict | None) -> list[str]:
    """The EKF in the loop's section: what flies the aircraft, scored like the estimate."""
    if not ekf:
        return []
    score = ekf.get("score") or {}
    ape = score.get("ape_trans") or {}
    flags = ekf.get("flags") or {}
    vs = ekf.get("vs_estimate") or {}
    visp = (ekf.get("dataflash") or {}).get("visp") or {}
    ratio = ((ekf.get("dataflash") or {}).get("innovations") or {}).get("pos_test_ratio") or {}
    sitl = ekf.get("sitl") or {}
    lines = ["", "## EKF in the loop (ArduPilot SITL)", ""]
    if ekf.get("failure"):
        lines += [f"> Autopilot failure: {ekf['failure']}", ""]
    if ekf.get("score_error"):
        lines += [f"> EKF track not scored: {ekf['score_error']}", ""]
    lines += ["| | |", "|---|---|",
              f"| **EKF ATE RMSE** (anchor: {ekf.get('anchor')}; docs/ekf_in_the_loop.md) | {format_number(ape.get('rmse'), 3, ' m')}, "
              f"max {format_number(ape.get('max'), 3, ' m')} |",
              f"| EKF poses scored | {ekf.get('n_poses')} from {format_number(ekf.get('t_start_s'), 3, ' s')} |",
              f"| flags healthy through the mission | {flags.get('healthy_throughout')} "
              f"({flags.get('unhealthy_reports')} unhealthy of {flags.get('reports_in_mission')} reports; "
              f"required {flags.get('required_mask')}, forbidden {flags.get('forbidden_mask')}) |",
              f"| EKF first healthy | {format_number(flags.get('first_healthy_t_s'), 2, ' s')} (mission time) |",
              f"| EKF minus its input, horizontal | RMSE {format_number(vs.get('xy_rmse_m'), 3, ' m')}, max {format_number(vs.get('xy_max_m'), 3, ' m')}, "
              f"ahead by {format_number(vs.get('along_track_mean_m'), 3, ' m')} ({format_number(vs.get('lead_s'), 3, ' s')}) |",
              f"| VISP lag (ArduPilot's, ms) | median {format_number((visp.get('lag_ms') or {}).get('median'), 1)}, "
              f"p95 {format_number((visp.get('lag_ms') or {}).get('p95'), 1)}; ignored {visp.get('ignored', '–')} |",
              f"| position test ratio | max {format_number(ratio.get('max'), 3)}, above 1 in {ratio.get('above_1', '–')} of {ratio.get('n', '–')} |",
              f"| STATUSTEXT | {ekf.get('statustext_total', 0)} (report.json ekf.statustext) |",
              f"| SITL | `{sitl.get('binary')}`, exit {sitl.get('exit_code')}, physics {((sitl.get('physics') or {}).get('frame_rate_hz'))} Hz, "
              f"lead {format_number(sitl.get('lead_s'), 2, ' s')} |"]
    if sitl.get("non_loopback_sockets"):
        lines.append(f"| SITL sockets bound beyond 127.0.0.1 | {', '.join(sitl['non_loopback_sockets'])} |")
    return lines
def bookmarks_markdown(r: dict) -> list[str]:
    """The bookmarks table of report.md: each with its frame, what happened, and how to open the recording
    there (``harness open``; the rerun URL fragment for viewers that honour it, docs/recording.md)."""
    marks = r.get("bookmarks") or []
    if not marks:
        return []
    has_rrd = "recording" in (r.get("outputs") or {})
    lines = ["", "## Bookmarks", "",
             "The frames to look at first. Open the recording there with the command (rerun's viewer, paused at "
             "that frame); the link names the same time as a rerun URL fragment. In the recording they are rows "
             "of the *bookmarks* view: click one to jump.", "",
             "| # | kind | frame | t (s) | what | open |", "|---|---|---|---|---|---|"]
    for k, b in enumerate(marks, 1):
        link = (f" · [recording.rrd#when=frame@{b['frame']}](recording.rrd#when=frame@{b['frame']})" if has_rrd else "")
        lines.append(f"| {k} | {b['kind']} | {b['frame']} | {format_number(b['t_s'], 2)} | {str(b['label']).replace('|', '/')} | "
                     f"`{open_command(r.get('run_dir'), k)}`{link} |")
    return lines


def baseline_markdown(baseline: dict | None) -> list[str]:
    """report.md's comparison with the baseline run (``harness run --baseline DIR``)."""
    if not baseline:
        return []
    lines = ["", f"## Against the baseline `{baseline.get('baseline_dir')}`", ""]
    if baseline.get("error"):
        return lines + [f"> No comparison: {baseline['error']}"]
    lines += ["| metric | baseline | this run | change | change % |", "|---|---|---|---|---|"]
    for row in baseline.get("metrics") or []:
        lines.append(f"| `{row['name']}` | {format_number(row['a'], 4)} | {format_number(row['b'], 4)} | {_signed(row['change'])} | "
                     f"{_signed(row['change_pct'], ' %')} |")
    div = baseline.get("divergence") or {}
    if div.get("frame") is not None:
        lines += ["", f"The estimates first diverge by more than {div['threshold_m']:g} m at frame {div['frame']} "
                      f"(t = {div['t_s']:.2f} s)."]
    if baseline.get("comparison_dir"):
        lines += ["", f"Table, plot and joint recording: `{baseline['comparison_dir']}/`."]
    return lines


def _signed(value, unit: str = "") -> str:
    if value is None:
        return "–"
    return f"{value:+.4g}{unit}"
