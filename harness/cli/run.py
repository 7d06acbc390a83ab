"""`harness run SCENARIO.yaml --out DIR`: fly, feed, receive, score, gate, record."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from harness.cli import add_plugin_option, allow_command_line_kind


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("run", help="run a scenario end to end and gate its score",
                              description="Fly a scenario: render each frame, feed the navigator under test, "
                                          "receive its estimates over MAVLink, score, gate and record. "
                                          "Exit 0: gate passed; 1: gate failed (a navigator failure included); "
                                          "2: error (bad input, before anything runs); 3: interrupted by SIGTERM, "
                                          "SIGINT or SIGHUP (the report says INTERRUPTED); 4: aborted by a second "
                                          "signal (no report; the folder keeps its RUN_INCOMPLETE marker).")
    p.add_argument("scenario", type=Path, help="scenario YAML file")
    p.add_argument("--out", type=Path, required=True,
                   help="run directory (created; a non-empty one is refused unless --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="clear an earlier run in --out first (never a folder of other files)")
    p.add_argument("--backend", choices=("osmesa", "egl"), help="OpenGL platform (default: the scenario's, osmesa)")
    p.add_argument("--navigator", help="navigator kind or 'module:Class' (default: the scenario's; a module named "
                                       "here is allowed as a --plugin is)")
    p.add_argument("--gate", type=Path, help="a gate profile YAML whose criteria are added to the scenario's")
    p.add_argument("--baseline", type=Path, metavar="DIR",
                   help="an earlier run folder (e.g. the last passing CI run): compare with it at the end (DIR/baseline/ "
                        "in --out: table, plot, joint recording) and let criteria like 'ate_rmse_m <= baseline + 10%%' "
                        "judge against it")
    p.add_argument("--frames", type=int, help="fly only the first N frames")
    p.add_argument("--render-scale", type=float, help="render at this fraction of the camera mode's resolution")
    p.add_argument("--seed", type=int, help="override the scenario's master seed")
    p.add_argument("--vocabulary", type=Path, metavar="FILE",
                   help="ORB-SLAM3 navigator: a DBoW2 text vocabulary (e.g. ORBvoc.txt) instead of the "
                        "harness-trained one ($PYORBSLAM3_VOCAB does the same)")
    p.add_argument("--autopilot-binary", type=Path, metavar="PATH",
                   help="fly ArduPilot's EKF3 in the loop: this SITL binary (e.g. build/sitl/bin/arducopter) with "
                        "its JSON physics backend; adds an autopilot section to a scenario without one "
                        "(docs/ekf_in_the_loop.md)")
    p.add_argument("--no-recording", action="store_true", help="do not write recording.rrd")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--realtime", action="store_true",
                   help="deliver frames at the camera rate in wall-clock time to the navigator in its own process, "
                        "dropping what it cannot keep up with (default: lockstep; docs/frame_transport.md)")
    p.add_argument("--render-workers", type=int, metavar="N",
                   help="render the frames ahead into the frame cache in N parallel chunks on a local Ray (1: here, "
                        "in order), then fly them from the cache; frames identical to a live render "
                        "(docs/scaling.md)")
    p.add_argument("--listen", metavar="HOST:PORT",
                   help="wait for an external frame client (e.g. on a Jetson) on this address instead of starting "
                        "the navigator here (navigator isolation 'network')")
    add_plugin_option(p)
    p.set_defaults(func=run)


def overrides_from_args(args: argparse.Namespace) -> dict:
    """The command-line options that change the scenario, as a nested dict merged on top of it."""
    out: dict = {}
    if args.backend:
        out.setdefault("renderer", {})["backend"] = args.backend
    if args.navigator:
        out["navigator"] = {"kind": args.navigator, "params": {}}
    if args.render_scale:
        out.setdefault("camera", {})["render_scale"] = args.render_scale
    if args.seed is not None:
        out["seed"] = args.seed
    if args.vocabulary:
        out.setdefault("navigator", {}).setdefault("params", {})["vocabulary"] = str(args.vocabulary.resolve())
    if args.no_recording:
        out.setdefault("recording", {})["enabled"] = False
    if getattr(args, "autopilot_binary", None):
        out.setdefault("autopilot", {})["binary"] = str(args.autopilot_binary.expanduser().resolve())
    if args.listen:
        out.setdefault("navigator", {}).update(isolation="network", listen=args.listen)
    return out


def run(args: argparse.Namespace) -> int:
    from harness.run.runner import run_scenario
    from harness.scenario import load_scenario

    allow_command_line_kind(args.navigator)
    scenario = load_scenario(args.scenario, overrides_from_args(args))
    from harness.run.stop_signals import EXIT_ABORTED, RunAborted

    extra = {}
    if args.render_workers is not None:
        from harness.core.errors import HarnessError
        from harness.frames.chunks import chunked_source_factory

        if args.render_workers < 1:
            raise HarnessError(f"--render-workers: expected 1 or more, got {args.render_workers}")
        extra["source_factory"] = chunked_source_factory(args.render_workers, args.frames, plugins=tuple(args.plugin),
                                                         progress=not args.no_progress)
    try:
        result = run_scenario(scenario, args.out, scenario_path=args.scenario, gate_file=args.gate,
                              max_frames=args.frames, progress=not args.no_progress, realtime=args.realtime,
                              overwrite=args.overwrite, baseline=args.baseline, **extra)
    except RunAborted as exc:
        print(f"harness: aborted: {exc}; {args.out} is marked incomplete (RUN_INCOMPLETE), no verdict",
              file=sys.stderr)
        return EXIT_ABORTED
    r = result.report
    score = r.get("score") or {}
    ate = (score.get("ape_trans") or {}).get("rmse")
    cov = (score.get("coverage") or {}).get("ratio")
    verdict = "PASSED" if r["passed"] else "INTERRUPTED" if r["status"] == "INTERRUPTED" else "FAILED"
    lines = [f"{verdict}: {scenario.name}: coverage {cov:.3f}, ATE RMSE {ate:.3f} m "
             f"({r['metrics'].get('ate_rmse_pct_distance', float('nan')):.2f} % of {r['run']['distance_m']:.0f} m)"
             if ate is not None and cov is not None else f"{verdict}: {scenario.name}: no score ({r.get('score_error')})"]
    for c in r["gate"]["criteria"]:
        if c["verdict"] != "pass":
            lines.append(f"  gate {c['verdict']}: {c['name']} ({c['reason']})")
    hind = score.get("hindsight") or {}
    if ate is not None:
        se3 = ((hind.get("se3") or {}).get("ape_trans") or {}).get("rmse")
        sim3 = ((hind.get("sim3") or {}).get("ape_trans") or {}).get("rmse")
        lines.append(f"  hindsight fits (not what the aircraft has): SE(3) ATE {se3 if se3 is not None else float('nan'):.3f} m, "
                     f"Sim(3) ATE {sim3 if sim3 is not None else float('nan'):.3f} m")
    rt = r["run"].get("realtime")
    if rt:
        lat = rt["latency_ms"]
        lines.append(f"  real time at {rt['fps_camera']:g} fps: {rt['frames_delivered']} frames delivered, "
                     f"{rt['frames_processed']} processed, {rt['frames_dropped_by_navigator']} dropped by the navigator, "
                     f"{rt['frames_skipped_by_harness']} skipped by the harness, {rt['render_stalls']} render stalls; "
                     f"latency mean {lat['mean'] if lat['mean'] is not None else float('nan'):.1f} ms, "
                     f"p95 {lat['p95'] if lat['p95'] is not None else float('nan'):.1f} ms; "
                     f"frames over {rt.get('frame_path') or '?'}"
                     + (f" ({rt['frame_path_note']})" if rt.get("frame_path_note") else ""))
    if r["run"].get("navigator_failure"):
        f = r["run"]["navigator_failure"]
        lines.append(f"  navigator {f['kind']}: {f['message']}")
    out = result.out_dir
    ekf = r.get("ekf")
    if ekf is not None:
        ekf_ate = ((ekf.get("score") or {}).get("ape_trans") or {}).get("rmse")
        healthy = (ekf.get("flags") or {}).get("healthy_throughout")
        lines.append(f"  EKF in the loop: ATE RMSE {ekf_ate:.3f} m, flags healthy throughout: {healthy}"
                     if ekf_ate is not None else f"  EKF in the loop: no score ({ekf.get('score_error')})")
        if ekf.get("failure"):
            lines.append(f"  autopilot: {ekf['failure']}")
    lines += [f"outputs: {out}/ (report.md, report.json, junit.xml, gt.tum, est.tum, mavlink.tlog, plots/"
              + (", ekf.tum, autopilot.tlog, sitl/" if ekf is not None else "") + ")"]
    if (out / "recording.rrd").exists():
        lines.append(f"open the recording: rerun {out}/recording.rrd")
    print("\n".join(lines), file=sys.stdout)
    return result.exit_code
