"""`harness run`: one scenario from frames to a scored, gated report and a rerun recording.

Lockstep (the default): each frame is rendered, handed to the navigator, its estimate sent over
MAVLink through a real UDP socket on 127.0.0.1 to the sink, and the next frame waits until the sink
has seen it. Mission time stands still while the navigator works; the sink's LockstepClock adds the
wall time the navigator took (this host's compute + transport latency), or the navigator's latency on
the aircraft when the scenario declares it (``navigator.latency_ms``).

The score is computed from what the sink received, never from the navigator's return values.
Whatever happens (a navigator crash, a failed gate, an interrupt), the outputs already written stay
and the report is written: report.json, report.md, junit.xml, gt.tum, est.tum, mavlink.tlog,
sink_report.json/.md, plots/, recording.rrd. With the scenario's ``autopilot:`` section ArduPilot's
SITL flies in lockstep beside the navigator (harness/autopilot/loop.py) and its EKF's track is scored
too (harness/run/ekf_outputs.py): ekf.tum, plots/ekf.png, autopilot.tlog, sitl/, report.json "ekf".
"""

from __future__ import annotations

import math
import os
import sys
import time
import uuid
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.autopilot.loop import AutopilotFailure, AutopilotLoop, prepare_autopilot
from harness.core.errors import HarnessError
from harness.core.mission_clock import LockstepClock
from harness.core.poses import StampedPoses
from harness.core.trajectory_files import write_tum
from harness.core.versions import software_versions
from harness.frames.source import FrameSource
from harness.hosting.base import NavigatorFailure
from harness.hosting.hosts import make_host
from harness.hosting.realtime import RealtimeClock, realtime_steps
from harness.hosting.section import NavigatorSection
from harness.mavlink.sink import MavlinkSink
from harness.report import run_report as report_mod
from harness.report.bookmarks import find_bookmarks
from harness.report.gate import (
    RUN_COMPLETED,
    append_github_summary,
    check_result,
    evaluate_gate,
    flatten_metrics,
    frames_skipped_check,
    load_gate_file,
    render_stall_check,
    resolve_gate_profile,
    sink_check_results,
    write_junit,
)
from harness.report.recording import Recording, features_from_estimate, ground_landmarks
from harness.report.video import loggable_camera_stream
from harness.run.run_folder import RunFolder
from harness.run.stop_signals import EXIT_INTERRUPTED, StopSignals
from harness.scenario import Scenario

#: how long the runner waits for the sink to see one frame's messages before it moves on
SINK_WAIT_S = 2.0


@dataclass(frozen=True)
class RunResult:
    """exit_code: 0 gate passed, 1 gate failed (the navigator's failure included), 3 interrupted by a
    signal (the report says INTERRUPTED); report: the report dict."""

    exit_code: int
    out_dir: Path
    report: dict


def _stats_ms(values) -> dict:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if not len(v):
        return {"mean": None, "p95": None, "max": None, "n": 0}
    return {"mean": float(v.mean()), "p95": float(np.percentile(v, 95)), "max": float(v.max()), "n": int(len(v))}


@dataclass(frozen=True)
class GatePlan:
    """What the run is judged by: criteria (the profile files', then the scenario's inline ones), the
    profile names, and the score options (a profile's ``score:`` block under the scenario's own)."""

    criteria: list
    name: str | None
    score_options: object
    waivers: dict
    baseline: object = None  # harness.report.compare.RunData of --baseline DIR, or None


def gate_plan(scenario: Scenario, scenario_path: Path | None, gate_file: Path | None,
              baseline_dir: Path | None = None) -> GatePlan:
    """The scenario's gate: its profile file, its inline criteria, --gate FILE, and the baseline run that
    criteria like ``ate_rmse_m <= baseline + 10%`` compare with (--baseline DIR, read here so that a bad
    folder is an error before anything runs)."""
    from harness.scoring import ScoreOptions

    criteria, names, score, waivers = [], [], {}, {}
    for path in ([resolve_gate_profile(scenario.gate.profile, scenario_path)] if scenario.gate.profile else []) + \
            ([Path(gate_file)] if gate_file else []):
        profile = load_gate_file(path)
        criteria += list(profile.criteria)
        names.append(profile.name)
        score.update(profile.score)
        waivers.update(profile.waivers)
    criteria += list(scenario.gate.criteria)
    try:
        options = ScoreOptions.from_dict({**score, **scenario.score})
    except (TypeError, ValueError) as exc:
        raise HarnessError(f"score options of gate {'+'.join(names)} and scenario {scenario.name!r}: {exc}") from None
    baseline = None
    if baseline_dir is not None:
        from harness.report.compare import load_run

        baseline = load_run(baseline_dir, label=f"baseline {Path(baseline_dir).name}")
    return GatePlan(criteria, "+".join(names) or None, options, {**waivers, **scenario.gate.waivers}, baseline)


#: run status -> what it means (report.json "status"; docs/reliability.md)
STATUSES = {
    "COMPLETE": "every scheduled frame was flown",
    "NAVIGATOR_FAILED": "the navigator crashed, exited, hung or failed to start",
    "AUTOPILOT_FAILED": "the autopilot's SITL could not be started, exited, hung or restarted (EKF in the loop)",
    "INTERRUPTED": "stopped by a signal after the frame in flight (SIGTERM, SIGINT or SIGHUP)",
    "WRITE_FAILED": "an output could not be written (disk full, unwritable): stopped to keep the files readable",
}
#: free space kept in reserve for the report, checked every few frames (bytes)
DISK_RESERVE_BYTES = 32 * 1024 * 1024
DISK_CHECK_EVERY_FRAMES = 10


def output_bytes_estimate(scenario: Scenario, calibration, n_frames: int) -> int:
    """A generous estimate of what a run of ``n_frames`` writes: the recording's H.264 frames (under 0.05
    bytes per logged pixel and channel at the default quality; docs/recording.md measures 0.01-0.02) and
    its lossless frames (PNG, 2 bytes per pixel and channel at most), the tlog, the TUM files and per-frame
    bookkeeping, plus plots."""
    per_frame = 2048
    fixed = 8 * 1024 * 1024
    rec = scenario.recording
    if rec.enabled:
        pixels = calibration.width_px * calibration.height_px * 3
        per_frame += int(pixels * rec.image_scale ** 2 * 0.05)
        fixed += pixels * 2 * rec.lossless_frames * 4  # two bookmark windows of frames before and after
    return DISK_RESERVE_BYTES + fixed + n_frames * per_frame


def run_scenario(scenario: Scenario, out_dir: str | Path, *, scenario_path: Path | None = None,
                 gate_file: Path | None = None, max_frames: int | None = None, progress: bool = True,
                 realtime: bool = False, source_factory=FrameSource, overwrite: bool = False,
                 folder: RunFolder | None = None, baseline: Path | None = None) -> RunResult:
    """Fly ``scenario`` and write every output into ``out_dir``. Raises HarnessError on bad input
    (before anything runs, the output folder included: harness.run.run_folder); a navigator failure,
    an interrupt or a failed gate is a result, not an exception (harness.run.stop_signals: a second
    signal raises RunAborted and leaves the folder marked incomplete).
    realtime: deliver frames at the camera rate to a navigator in its own process (harness/hosting/realtime.py).
    source_factory: builds the frame source from the scenario (harness.frames.cache.CachedFrameSource takes
    the frames from the frame cache, so several runs over one scenario render it once).
    overwrite: clear an earlier run in ``out_dir`` (a non-empty folder is refused otherwise); folder: a
    RunFolder the caller already created (and put its inputs in), instead of ``out_dir``.
    baseline: an earlier run folder (the last passing one): the gate's relative criteria compare with it and
    ``baseline/`` in the run folder holds the comparison (harness.report.compare)."""
    plan = gate_plan(scenario, scenario_path, gate_file, baseline)
    navigator = navigator_for_run(scenario.navigator)
    autopilot_plan = prepare_autopilot(scenario, scenario_path, realtime)
    folder = folder or RunFolder.create(out_dir, overwrite=overwrite)
    with StopSignals() as stop:
        return _fly(scenario, scenario_path, plan, navigator, folder, stop, max_frames, progress, realtime,
                    source_factory, autopilot_plan)


def _fly(scenario, scenario_path, plan, navigator, folder, stop, max_frames, progress, realtime,
         source_factory, autopilot_plan=None) -> RunResult:
    out = folder.path
    wall0 = time.perf_counter()
    source = source_factory(scenario)
    n_frames = len(source) if max_frames is None else min(len(source), int(max_frames))
    calibration = source.calibration
    try:
        folder.check_space(output_bytes_estimate(scenario, calibration, n_frames))
    except HarnessError:
        source.close()
        raise
    versions = software_versions(source.gl_renderer, source.gl_version)
    run_id = f"{scenario.name}-{uuid.uuid4().hex[:8]}"
    declared = scenario.navigator.latency_ms
    clock = RealtimeClock() if realtime else LockstepClock(0.0, None if declared is None else declared / 1e3)
    # EKF in the loop (harness/autopilot/loop.py): the bridge sends to the relay, which feeds the sink and SITL
    autopilot = (AutopilotLoop(autopilot_plan, scenario, source.trajectory, calibration, out, clock,
                               float(source.schedule.t_stamp_s[0])) if autopilot_plan is not None else None)
    mavlink = autopilot.mavlink_section() if autopilot is not None else scenario.mavlink
    sink = MavlinkSink(mavlink.sink, tlog_path=out / "mavlink.tlog", clock=clock).start()
    target = f"udpout:127.0.0.1:{sink.port}"
    if autopilot is not None:
        autopilot.open(("127.0.0.1", sink.port))
        target = autopilot.bridge_target
    host = make_host(navigator, mavlink.bridge, target, out / "navigator.log",
                     isolation="network" if realtime else None)
    recording = None
    if scenario.recording.enabled:
        rs = scenario.recording
        recording = Recording(out / "recording.rrd", calibration, recording_id=run_id, image_scale=rs.image_scale,
                              crf=rs.crf, gop_frames=rs.gop_frames, lossless_frames=rs.lossless_frames)
        recording.log_gt_path(source.camera_path_m(n_frames))
        # the camera's own H.264 samples go into the recording as they are when rerun can play them
        camera_stream = loggable_camera_stream(scenario.camera.effects.compression, source.camera.codec_delay_frames,
                                               (calibration.width_px, calibration.height_px), recording.size_px)
        if rs.gt_landmarks:
            recording.log_landmarks(ground_landmarks(source.camera_path_m(n_frames), source.terrain.height_m,
                                                     spacing_m=max(5.0, 0.1 * source.min_agl_m)))
    states: Counter = Counter()
    per_frame: list[dict] = []
    navigator_events: list[dict] = []
    failure: NavigatorFailure | None = None
    autopilot_failure: str | None = None
    last_t_s: float | None = None
    interrupted: str | None = None
    write_error: str | None = None
    frames_done = 0
    bar = None
    steps = None
    try:
        if autopilot is not None:
            autopilot.start()
        host.start(calibration)
        if progress:
            from tqdm import tqdm

            # A log (CI, a pipe) gets a line every 10 s instead of one per frame.
            bar = tqdm(total=n_frames, unit="frame", desc=scenario.name, dynamic_ncols=True, leave=True,
                       mininterval=0.1 if sys.stderr.isatty() else 10.0)
        steps = (realtime_steps(source.frames(0, n_frames), host, sink, clock, calibration.fps) if realtime
                 else lockstep_steps(source.frames(0, n_frames), host, sink, clock, autopilot))
        for sim, step in steps:  # step None: a real-time frame the navigator dropped
            est = step.estimate if step is not None else None
            state = est.state.value if est is not None else ("NO_OUTPUT" if step is not None else "DROPPED")
            navigator_ms = step.navigator_ms if step is not None else None
            states[state] += 1
            frames_done += 1
            last_t_s = sim.frame.t_s
            per_frame.append({"index": sim.frame.index, "t_s": sim.t_exposure_s, "state": state,
                              "tracked": est.num_tracked if est is not None else 0,
                              "reset_counter": est.reset_counter if est is not None else None,
                              "render_ms": sim.render_ms, "navigator_ms": navigator_ms})
            if recording is not None:
                recording.log_frame(sim.frame.index, sim.t_exposure_s, sim.world_from_cam, sim.frame.image,
                                    state=state, features=features_from_estimate(est),
                                    timings_ms={"render": sim.render_ms, "navigator": navigator_ms},
                                    navigator_scalars=_info_scalars(est), estimate=est,
                                    reset_counter=est.reset_counter if est is not None else None,
                                    encoded=sim.encoded[0] if camera_stream and sim.encoded else None)
            _record_navigator_events(est, sim, recording, navigator_events)
            if bar is not None:
                bar.set_postfix_str(state, refresh=False)
                bar.update(1)
            write_error = sink.write_error or (_disk_nearly_full(out) if frames_done % DISK_CHECK_EVERY_FRAMES == 0
                                               else None)
            if stop.requested or write_error:
                interrupted = stop.requested
                break
    except NavigatorFailure as exc:
        failure = exc
        if recording is not None and frames_done < n_frames:
            t_fail = float(source.schedule.t_exposure_s[frames_done])
            recording.log_navigator_failure(frames_done, t_fail, exc.kind, str(exc))
    except AutopilotFailure as exc:
        autopilot_failure = str(exc)
    except KeyboardInterrupt:  # a run outside the main thread, where StopSignals cannot listen
        interrupted = "SIGINT"
    except OSError as exc:  # an output the loop writes (the recording, a log) could not be written
        write_error = f"{getattr(exc, 'filename', None) or out}: {exc.strerror or exc}"
    finally:
        if bar is not None:
            bar.close()
        messages_sent = host.messages_sent
        host.close()
        sink.wait_for(messages_sent, SINK_WAIT_S)
        try:
            outcome = autopilot.finish(last_t_s) if autopilot is not None else None
        finally:
            if autopilot is not None:
                autopilot.kill()  # SITL never outlives the run, a second signal during finish() included
        sink.stop()
        source.close()
    ahrs = source.ahrs_frame_errors([r["index"] for r in per_frame])  # the attitude each frame was given
    interrupted = interrupted or stop.requested
    autopilot_failure = autopilot_failure or (outcome.failure if outcome is not None else None)
    status = ("INTERRUPTED" if interrupted else "WRITE_FAILED" if write_error
              else "NAVIGATOR_FAILED" if failure is not None else "AUTOPILOT_FAILED" if autopilot_failure
              else "COMPLETE")
    # Scored over every frame the scenario scheduled (not only those flown): a navigator that stops at
    # frame 20 of 61 covers 20/61.
    gt = source.ground_truth(n_frames)
    est_poses = sink.received_poses()
    write_tum(out / "gt.tum", gt)
    write_tum(out / "est.tum", est_poses)
    sink_report = sink.write_reports(out, gt=gt, body_from_cam=calibration.body_from_cam)
    score, score_error = _score(gt, est_poses, plan.score_options.replace(expected_poses=max(n_frames, 1)))
    wall_s = time.perf_counter() - wall0
    run_info = {
        "status": status, "status_meaning": STATUSES[status],
        "frames_scheduled": n_frames, "frames_in_scenario": len(source), "frames_run": frames_done,
        "frames_dropped_by_camera": int(getattr(source.schedule, "n_dropped", 0)), "wall_s": wall_s,
        "fps_wall": frames_done / wall_s if wall_s > 0 else None,
        "states": dict(states), "render_ms": _stats_ms(r["render_ms"] for r in per_frame),
        "navigator_ms": _stats_ms(r["navigator_ms"] for r in per_frame),
        "messages_sent": messages_sent, "distance_m": gt.path_length_m(),
        "duration_s": float(gt.t_s[-1] - gt.t_s[0]) if len(gt) > 1 else 0.0,
        "min_agl_m": source.min_agl_m, "texel_m": source.texel_m,
        "navigator_failure": failure.to_dict() if failure else None, "autopilot_failure": autopilot_failure,
        "interrupted": interrupted,
        "write_error": write_error,
        "renderer": source.renderer.stats(),
        "frames_from": source.origin(),
        "realtime": steps.summary(sink_report) if realtime and steps is not None else None,
        "frame_path": getattr(host, "frame_path", None),  # a frame client's: "shm" | "tcp" | "tcp+jpeg"
        "navigator_events": navigator_events[:MAX_NAVIGATOR_EVENTS],
        "navigator_events_total": len(navigator_events),
    }
    extra = _extra_metrics(run_info, sink_report, score)
    ekf_block = ekf_poses = None
    if outcome is not None:
        from harness.run.ekf_outputs import ekf_metrics, ekf_results

        ekf_block, ekf_poses, ekf_score = ekf_results(outcome, gt, est_poses, plan.score_options, n_frames)
        extra.update(ekf_metrics(ekf_block, ekf_score, run_info["distance_m"]))
    metrics = flatten_metrics(score or {}, extra)
    checks = [check_result(RUN_COMPLETED, status == "COMPLETE", _completion_reason(run_info))]
    if run_info["realtime"] is not None:  # a frame late because rendering fell behind is a fault of the run
        checks.append(render_stall_check(run_info["realtime"], report_mod.frames_from_words(run_info["frames_from"])))
        checks.append(frames_skipped_check(run_info["realtime"]))
    if scenario.gate.link:
        checks += sink_check_results(sink_report, plan.waivers)
    gate = evaluate_gate(plan.criteria, metrics, profile=plan.name, checks=checks,
                         baseline=plan.baseline.report.get("metrics") if plan.baseline is not None else None)
    passed = gate.passed
    ekf_plots = []
    if ekf_block is not None:
        from harness.run.ekf_outputs import write_ekf_outputs

        ekf_plots = write_ekf_outputs(out, gt, est_poses, ekf_poses, ekf_block, plan.score_options, recording)
    errors = _error_series(gt, est_poses, plan.score_options)
    bookmarks = find_bookmarks(per_frame, error_frame=errors[0] if errors else None,
                               error_m=errors[3] if errors else None, sink_report=sink_report,
                               failure=failure.to_dict() if failure else None, frame_t_s=gt.t_s)
    if recording is not None:
        if errors:
            recording.log_aligned(*errors)
        recording.log_ahrs_errors(ahrs.frame_index, ahrs.t_s, ahrs.error_deg)
        recording.log_link_checks(sink_report, gt.t_s)
        last = per_frame[-1] if per_frame else {"index": 0, "t_s": float(gt.t_s[0]) if len(gt) else 0.0}
        recording.log_gate(gate.to_dict(), last["index"], last["t_s"])
        recording.log_bookmarks(bookmarks)
        recording.close()
    plots = []
    if score is not None:
        from harness.report.plots import write_plots

        plots = write_plots(out / "plots", gt, est_poses, score)
    plots += ekf_plots
    write_junit(out / "junit.xml", gate, suite_name=f"vo-harness {scenario.name}")
    report = report_mod.build_report(
        scenario=scenario, scenario_path=scenario_path, versions=versions, run=run_info, score=score,
        score_error=score_error, sink=sink_report, gate=gate, metrics=metrics,
        passed=passed, out_dir=out, plots=plots, calibration=calibration, ekf=ekf_block,
        ahrs=ahrs.summary(), bookmarks=bookmarks, calibration_truth=source.camera.true_calibration())
    if plan.baseline is not None:
        report["baseline"] = _compare_with_baseline(plan.baseline, out, report, gt, est_poses)
    report_mod.write_report(out, report)
    folder.finish()
    append_github_summary(gate, title=f"vo-harness: {scenario.name}")
    return RunResult(EXIT_INTERRUPTED if interrupted else 0 if passed else 1, out, report)


#: the folder inside a run folder that holds the comparison with --baseline
BASELINE_DIR = "baseline"


def _compare_with_baseline(baseline, out: Path, report: dict, gt: StampedPoses, est: StampedPoses) -> dict:
    """Compare this run with the baseline run into ``out/baseline/`` (table, plot, joint recording); the
    report's "baseline" block: the headline rows, the divergence, where the files are (or why not)."""
    from harness.report.compare import compare_runs, run_from_memory

    summary = {"baseline_dir": str(baseline.dir), "comparison_dir": BASELINE_DIR}
    try:
        this = run_from_memory(out, report, gt, est, label=f"this run {out.name}")
        result = compare_runs(baseline, this, out / BASELINE_DIR)
    except (OSError, ValueError, HarnessError) as exc:  # the run's own outputs stand; say why there is none
        return {**summary, "error": f"{type(exc).__name__}: {exc}", "comparison_dir": None}
    return {**summary, "metrics": result["metrics"], "divergence": result["divergence"],
            "scenario_diff": len(result["scenario_diff"]), "versions_diff": len(result["versions_diff"])}


def _completion_reason(run: dict) -> str:
    """Why the run did or did not fly every scheduled frame, in words (the run.completed check)."""
    done, due = run["frames_run"], run["frames_scheduled"]
    if run["status"] == "COMPLETE":
        return f"all {due} scheduled frames flown"
    if run["status"] == "INTERRUPTED":
        return f"interrupted by {run['interrupted']} after {done} of {due} frames"
    if run["status"] == "WRITE_FAILED":
        return f"stopped after {done} of {due} frames: {run['write_error']}"
    if run["status"] == "AUTOPILOT_FAILED":
        return f"autopilot failed after {done} of {due} frames: {run['autopilot_failure']}"
    f = run["navigator_failure"]
    return f"navigator {f['kind']} after {done} of {due} frames: {f['message'].splitlines()[0]}"


def _disk_nearly_full(out: Path) -> str | None:
    """A reason to stop when the run folder's file system is about to fill (the report still fits)."""
    import shutil

    try:
        free = shutil.disk_usage(out).free
    except OSError:
        return None
    if free < DISK_RESERVE_BYTES:
        return f"{out}: the disk is nearly full ({free / 1e6:.1f} MB free)"
    return None


def navigator_for_run(section: NavigatorSection) -> NavigatorSection:
    """The navigator section as this machine runs it: a navigator that loads an ORB vocabulary
    (``USES_ORB_VOCABULARY``) gets the harness-trained one (harness.vocab, trained once and cached)
    when neither its params nor $PYORBSLAM3_VOCAB name one; a named file is the navigator's to check,
    so that a bad one is a recorded failure. A remote frame client (``listen``) resolves its own."""
    cls = section.navigator_class()
    if (not getattr(cls, "USES_ORB_VOCABULARY", False) or section.listen is not None
            or section.params.get("vocabulary") or os.environ.get("PYORBSLAM3_VOCAB")):
        return section
    from harness.vocab.cache import resolve_vocabulary

    path = resolve_vocabulary(None)
    return section.model_copy(update={"params": {**section.params, "vocabulary": str(path)}})


def lockstep_steps(frames, host, sink: MavlinkSink, clock: LockstepClock, autopilot: AutopilotLoop | None = None):
    """Lockstep delivery: for each SimFrame, mission time is its stamp (+ the codec's delivery delay,
    SimFrame.delivery_delay_s) while the navigator works; the next frame waits until the sink has seen
    this one's messages. With the autopilot in the loop, its
    physics first runs to the frame's time and holds there (and may give the navigator the EKF's
    attitude). Yields (SimFrame, StepResult)."""
    for sim in frames:
        sensors = autopilot.sensors_for(sim.frame, sim.sensors) if autopilot is not None else sim.sensors
        clock.set(sim.frame.t_s + sim.delivery_delay_s)   # a codec that holds frames back delays the hand-over
        step = host.step(sim.frame, sensors)
        if step.sent:
            sink.wait_for(step.messages_sent, SINK_WAIT_S)
        yield sim, step


def _score(gt: StampedPoses, est: StampedPoses, options):
    """(score with the run's options, error text) from the received poses. The headline alignment is the
    run's (origin by default: anchored where the estimate starts); the score's "hindsight" block holds
    the SE(3) and Sim(3) fits over the whole run beside it."""
    from harness.scoring import evaluate

    try:
        return evaluate(gt, est, options), None
    except (ValueError, ArithmeticError) as exc:  # too few poses, coverage below the minimum
        return None, f"{type(exc).__name__}: {exc}"


def _extra_metrics(run: dict, sink: dict, score: dict | None) -> dict:
    """Metrics the gate may name besides the score's: distance, ATE in % of it, fps, latency, link."""
    extra = {"distance_m": run["distance_m"], "fps_wall": run["fps_wall"],
             "navigator_ms_p95": run["navigator_ms"]["p95"], "navigator_failed": float(run["navigator_failure"] is not None)}
    ate = ((score or {}).get("ape_trans") or {}).get("rmse")
    if ate is not None and run["distance_m"] > 0:
        extra["ate_rmse_pct_distance"] = 100.0 * ate / run["distance_m"]
    if run.get("realtime"):  # real-time mode: gate on what the navigator dropped, its latency, render stalls
        extra["realtime_drop_ratio"] = run["realtime"]["drop_ratio"]
        extra["realtime_latency_p95_ms"] = run["realtime"]["latency_ms"]["p95"]
        extra["realtime_render_stalls"] = run["realtime"]["render_stalls"]
        extra["realtime_render_stall_s"] = run["realtime"]["render_stall_s"]
    latency = (sink or {}).get("latency") or {}
    for key in ("mean_ms", "p95_ms", "max_ms"):
        if latency.get(key) is not None:
            extra[f"latency_{key}"] = latency[key]
    return {k: v for k, v in extra.items() if v is not None}


def _error_series(gt: StampedPoses, est: StampedPoses, options):
    """(frame indices, times s, (M, 3) aligned world ENU positions, position errors m, rotation errors deg)
    of the scored pairs under the run's alignment, or None when they cannot be aligned."""
    from harness.scoring import aligned_pairs
    from harness.scoring.metrics import rotation_errors_deg

    try:
        pairs = aligned_pairs(gt, est, options.replace(force=True))
    except (ValueError, ArithmeticError):
        return None
    error_m = np.linalg.norm(pairs.est_xyz - pairs.gt_xyz, axis=1)
    return (pairs.association.gt_index, pairs.gt_t, pairs.est_xyz, error_m,
            rotation_errors_deg(pairs.gt_rot, pairs.est_rot))


# ---- the navigator's own per-frame info (Estimate.info): events and scalars ----------------------------
#: at most this many navigator events are kept in report.json (run.navigator_events)
MAX_NAVIGATOR_EVENTS = 1000


def _info_scalars(est) -> dict:
    """Estimate.info["scalars"] (name -> number, e.g. ORB-SLAM3's scale_m_per_unit) for the recording's
    /metrics/navigator/<name> time series."""
    scalars = (est.info or {}).get("scalars") if est is not None else None
    return {str(k): float(v) for k, v in (scalars or {}).items() if isinstance(v, (int, float))}


def _record_navigator_events(est, sim, recording, events: list) -> None:
    """Estimate.info["events"] (short strings: loop closures, new maps, IMU initialisation) onto the
    recording's /log/navigator timeline and into report.json's run.navigator_events."""
    for text in ((est.info or {}).get("events") or ()) if est is not None else ():
        events.append({"index": sim.frame.index, "t_s": sim.t_exposure_s, "text": str(text)})
        if recording is not None:
            recording.log_event(sim.frame.index, sim.t_exposure_s, f"navigator: {text}", "INFO")
