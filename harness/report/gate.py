"""The acceptance gate: criteria like ``ate_rmse_m <= 3.4`` evaluated on a flat metrics dict.

- ``flatten_metrics(score, extra)`` names every number of a score dict (docs/scoring.md, "Gate
  metric names") and adds the runner's own (``latency_p95_ms``...).
- ``evaluate_gate(criteria, metrics)`` gives each criterion a verdict pass / fail / missing; a
  metric that was not measured fails, with the reason (and the closest known names).
- ``resolve_gate_profile(profile, scenario_path)`` finds a scenario's ``gate.profile``: beside the
  scenario or in the project's gates/, nowhere else (a file from elsewhere comes with ``--gate``).
- A criterion may compare with a baseline run instead of a number: ``ate_rmse_m <= baseline + 10%``
  (no worse than the baseline by 10 %), ``coverage >= baseline - 2%``, ``final_error_m <= baseline``;
  ``evaluate_gate(..., baseline=metrics of the baseline run)`` resolves it (``harness run --baseline DIR``),
  and without a baseline it is "missing".
- ``load_gate_file(path)`` reads a profile YAML (harness.core.yaml_files): ``name``, ``description``,
  ``criteria`` (a list of strings), an optional ``score`` block of ScoreOptions and ``waivers``
  (check name -> the reason it is waived); a malformed file is a HarnessError naming the file, the
  line and the field, never the file's content.
- Besides the metric criteria, a run is judged by checks that are not thresholds (``check_result``):
  ``run.completed`` (the navigator flew every scheduled frame: a crash, hang, non-zero exit or an
  interrupt fails it; never waivable) and ``mavlink.<check>`` for every check of the MAVLink sink
  (harness.mavlink.checks: a check that fails fails the gate unless a profile waives it by name, with
  a reason; waived checks are reported as such).
- ``write_junit`` (one testcase per criterion, read by GitLab and Jenkins), ``gate_markdown`` and
  ``append_github_summary`` (to ``$GITHUB_STEP_SUMMARY`` when set) report it.
"""

from __future__ import annotations

import datetime as _dt
import difflib
import math
import operator
import os
import re
import socket
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from harness.core.errors import HarnessError
from harness.core.yaml_files import load_yaml

OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt, "==": operator.eq, "!=": operator.ne}
VERDICTS = ("pass", "fail", "missing", "waived")
#: verdicts that let the gate pass
PASSING = frozenset({"pass", "waived"})
#: the run-completion check: never waivable
RUN_COMPLETED = "run.completed"
#: the check of a real-time run: no frame was late because rendering fell behind (harness.hosting.realtime)
REALTIME_RENDER_STALLS = "realtime.render_stalls"
#: ... and no frame was skipped by the harness because its delivery fell behind the camera clock
REALTIME_FRAMES_SKIPPED = "realtime.frames_skipped"
_CRIT_RE = re.compile(
    r"^\s*(?P<name>[A-Za-z_][A-Za-z0-9_.:\-]*)\s*(?:@\s*(?P<len>[0-9.eE+\-]+)\s*m?)?\s*"
    r"(?P<op><=|>=|==|!=|<|>)\s*(?P<thr>baseline(?:\s*[+-]\s*[0-9.eE+]+\s*%)?|\S+)\s*$")
_BASELINE_RE = re.compile(r"^baseline(?:\s*(?P<sign>[+-])\s*(?P<pct>[0-9.eE+]+)\s*%)?$")
_STATS = ("rmse", "mean", "median", "std", "min", "max", "p95")


def length_tag(length_m: float) -> str:
    """400.0 -> "400m", 12.5 -> "12.5m": the suffix of per-length metric names."""
    length_m = float(length_m)
    return f"{int(length_m)}m" if length_m.is_integer() else f"{length_m!r}m"


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]", "_", str(name))


@dataclass(frozen=True)
class Criterion:
    """One gate criterion: ``metric op threshold`` (metric is the canonical flat name). baseline_pct: not
    None for ``metric op baseline [+-] P%``: the threshold is the baseline run's value times (1 + P/100),
    and ``threshold`` is unused."""

    metric: str
    op: str
    threshold: float
    text: str
    baseline_pct: float | None = None

    @classmethod
    def parse(cls, text: str) -> "Criterion":
        """'kitti_trans_pct@400m <= 2.0' -> Criterion; ValueError naming what is wrong."""
        if not isinstance(text, str):
            raise ValueError(f"expected a string like 'ate_rmse_m <= 3.4', got {type(text).__name__}")
        m = _CRIT_RE.match(text)
        if not m:
            raise ValueError(f"cannot parse {text!r}: expected 'metric OP number' with OP one of "
                             f"{', '.join(OPS)} (e.g. 'ate_rmse_m <= 3.4', 'kitti_trans_pct@400m <= 2.0'), or "
                             "'metric OP baseline [+-] P%' against a baseline run")
        name = m.group("name")
        if m.group("len") is not None:
            try:
                name = f"{name}@{length_tag(float(m.group('len')))}"
            except ValueError:
                raise ValueError(f"cannot parse {text!r}: {m.group('len')!r} is not a length in metres") from None
        rel = _BASELINE_RE.match(m.group("thr"))
        if rel:
            pct = float(rel.group("pct") or 0.0) * (-1.0 if rel.group("sign") == "-" else 1.0)
            if not math.isfinite(pct):
                raise ValueError(f"cannot parse {text!r}: the percentage must be finite")
            rel_text = "baseline" + (f" {rel.group('sign')} {rel.group('pct')}%" if rel.group("pct") else "")
            return cls(name, m.group("op"), 0.0, f"{name} {m.group('op')} {rel_text}", pct)
        try:
            threshold = float(m.group("thr"))
        except ValueError:
            raise ValueError(f"cannot parse {text!r}: threshold {m.group('thr')!r} is not a number "
                             "(or 'baseline', 'baseline + 10%')") from None
        if not math.isfinite(threshold):
            raise ValueError(f"cannot parse {text!r}: the threshold must be finite")
        return cls(name, m.group("op"), threshold, f"{name} {m.group('op')} {m.group('thr')}")


@dataclass(frozen=True)
class CriterionResult:
    """A criterion's outcome: value is None when the metric is missing."""

    name: str
    metric: str
    value: float | None
    op: str
    threshold: float
    verdict: str
    reason: str

    def to_dict(self) -> dict:
        return {"name": self.name, "metric": self.metric, "value": self.value, "op": self.op,
                "threshold": self.threshold, "verdict": self.verdict, "reason": self.reason}


@dataclass(frozen=True)
class GateResult:
    """All criteria of one gate; passed only when every criterion passed."""

    results: tuple[CriterionResult, ...]
    profile: str | None = None

    @property
    def passed(self) -> bool:
        return all(r.verdict in PASSING for r in self.results)

    def count(self, verdict: str) -> int:
        return sum(r.verdict == verdict for r in self.results)

    def failures(self) -> list[CriterionResult]:
        """The criteria and checks that failed (fail or missing), in order."""
        return [r for r in self.results if r.verdict not in PASSING]

    def to_dict(self) -> dict:
        """The "gate" block of report.json and of ``harness score --json``."""
        return {"profile": self.profile, "passed": self.passed, "verdict": "pass" if self.passed else "fail",
                "n_pass": self.count("pass"), "n_fail": self.count("fail"), "n_missing": self.count("missing"),
                "n_waived": self.count("waived"), "criteria": [r.to_dict() for r in self.results]}


@dataclass(frozen=True)
class GateProfile:
    """A gate profile file: its criteria and the score options it asks for."""

    name: str
    description: str
    criteria: tuple[Criterion, ...]
    score: dict = field(default_factory=dict)
    path: Path | None = None
    waivers: dict = field(default_factory=dict)


def _put(out: dict, name: str, value) -> None:
    if isinstance(value, bool) or value is None:
        return
    if isinstance(value, (int, float)) and math.isfinite(value):
        out[name] = float(value)


def flatten_metrics(score_dict: dict, extra: dict | None = None) -> dict[str, float]:
    """A score dict (harness.scoring.evaluate) -> {metric name: float}; ``extra`` (the runner's
    numbers, e.g. latency_p95_ms) is added and wins on a name clash. Nulls are left out, so a
    criterion on them reports "missing"."""
    s = score_dict or {}
    out: dict[str, float] = {}
    cov = s.get("coverage") or {}
    _put(out, "coverage", cov.get("ratio"))
    _put(out, "coverage_est", cov.get("est_ratio"))
    _put(out, "coverage_gt", cov.get("gt_ratio"))
    _put(out, "matched_frames", cov.get("matched"))
    _put(out, "max_abs_dt_s", cov.get("max_abs_dt_s"))
    _put(out, "align_scale", (s.get("alignment") or {}).get("scale"))
    _put(out, "align_degenerate", 1.0 if (s.get("alignment") or {}).get("degenerate") else 0.0 if s.get("alignment") else None)
    for method, block in ((s.get("hindsight") or {}).items()):
        if isinstance(block, dict) and "ape_trans" in block:  # hindsight fits: ate_se3_rmse_m, sim3_scale, ...
            for stat in _STATS:
                _put(out, f"ate_{method}_{stat}_m", block["ape_trans"].get(stat))
                _put(out, f"rot_{method}_{stat}_deg", block["ape_rot_deg"].get(stat))
            _put(out, f"{method}_scale", (block.get("alignment") or {}).get("scale"))
    for stat in _STATS:
        _put(out, f"ate_{stat}_m", (s.get("ape_trans") or {}).get(stat))
        _put(out, f"rot_{stat}_deg", (s.get("ape_rot_deg") or {}).get(stat))
        _put(out, f"rpe_trans_{stat}_m", (s.get("rpe_trans") or {}).get(stat))
        _put(out, f"rpe_rot_{stat}_deg", (s.get("rpe_rot_deg") or {}).get(stat))
        for axis, block in (s.get("ape_trans_axes") or {}).items():
            _put(out, f"ate_{axis}_{stat}_m", (block or {}).get(stat))
    for name in ("yaw", "pitch", "roll"):
        _put(out, f"{name}_rmse_deg", (s.get("euler_rmse_deg") or {}).get(name))
    _put(out, "rpe_pairs", (s.get("rpe") or {}).get("pairs"))
    for row in s.get("kitti") or []:
        tag = length_tag(row["length_m"])
        for key in ("trans_pct", "rot_deg_per_100m", "pos_only_pct"):
            _put(out, f"kitti_{key}@{tag}", row.get(key))
    for key in ("trans_pct", "rot_deg_per_100m", "pos_only_pct"):
        _put(out, f"kitti_{key}", (s.get("kitti_pooled") or {}).get(key))
    for row in s.get("drift") or []:
        tag = length_tag(row["length_m"])
        for key, name in (("mean_3d_m", "drift_3d_m"), ("mean_xy_m", "drift_xy_m"), ("mean_z_m", "drift_z_m"),
                          ("rmse_3d_m", "drift_3d_rmse_m"), ("max_3d_m", "drift_3d_max_m")):
            _put(out, f"{name}@{tag}", row.get(key))
    dm = s.get("drift_model") or {}
    _put(out, "drift_sigma_inc_m", dm.get("sigma_inc_m"))
    _put(out, "drift_degradation", dm.get("degradation_factor"))
    for row in dm.get("segments") or []:
        base = "drift" if row["name"] == "mission" else f"drift.{_slug(row['name'])}"
        sep = "_" if row["name"] == "mission" else "."
        _put(out, f"{base}{sep}ratio", row.get("ratio"))
        _put(out, f"{base}{sep}endpoint_m", row.get("measured_endpoint_m"))
    for row in ((s.get("protocols") or {}).get("segments")) or []:
        for proto in ("GS", "LR", "NL"):
            block = row.get(proto) or {}
            for key in ("ate_rmse_m", "ate_x_rmse_m", "ate_y_rmse_m", "ate_z_rmse_m", "rot_rmse_deg"):
                _put(out, f"{proto.lower()}.{_slug(row['name'])}.{key}", block.get(key))
    final = s.get("final") or {}
    _put(out, "final_error_m", final.get("ape_trans_m"))
    _put(out, "final_rot_deg", final.get("ape_rot_deg"))
    for name, value in (extra or {}).items():
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[str(name)] = float(value)
    return out


def _as_criteria(criteria) -> tuple[Criterion, ...]:
    if isinstance(criteria, GateProfile):
        return criteria.criteria
    if isinstance(criteria, (str, Criterion)):
        criteria = [criteria]
    return tuple(c if isinstance(c, Criterion) else Criterion.parse(c) for c in criteria)


def check_result(name: str, ok: bool, reason: str, waivers: dict | None = None) -> CriterionResult:
    """A check that is not a threshold (``run.completed``, ``mavlink.<check>``) as a gate result:
    pass, or fail unless ``waivers`` names it (then "waived", with the waiver's reason)."""
    waiver = (waivers or {}).get(name)
    if ok:
        verdict, why = "pass", reason
    elif waiver and name != RUN_COMPLETED:
        verdict, why = "waived", f"{reason} (waived: {waiver})"
    else:
        verdict, why = "fail", reason
    return CriterionResult(name, name, 1.0 if ok else 0.0, "==", 1.0, verdict, why)


def render_stall_check(realtime: dict, frames_from: str) -> CriterionResult:
    """``realtime.render_stalls`` of a real-time run (its run.realtime summary, harness.hosting.realtime):
    passes when no frame waited for its render, fails otherwise (not waivable: the navigator then saw
    gaps a vehicle's camera would not make). frames_from: where the frames came from, in words."""
    stalls = int(realtime["render_stalls"])
    return check_result(REALTIME_RENDER_STALLS, stalls == 0,
                        f"{stalls} render stalls ({float(realtime['render_stall_s']):.2f} s) in "
                        f"{realtime['frames_delivered']} frames delivered at {realtime['fps_camera']:g} fps; "
                        f"frames {frames_from}")


def frames_skipped_check(realtime: dict) -> CriterionResult:
    """``realtime.frames_skipped`` of a real-time run: passes when the harness delivered every frame it
    rendered, fails when its pacer skipped some because a send had fallen more than SKIP_BEHIND_S behind
    the camera clock (the transport or the frame client did not keep up: the navigator never saw those
    frames, as a stall it is the harness's fault, not the navigator's, and not waivable). Frames the
    navigator dropped itself (a newer one arrived before it took them) are its own behaviour, not this."""
    skipped = int(realtime["frames_skipped_by_harness"])
    p95 = (realtime.get("send_ms") or {}).get("p95")
    return check_result(REALTIME_FRAMES_SKIPPED, skipped == 0,
                        f"{skipped} frames skipped by the harness (delivery behind the camera clock) of "
                        f"{realtime['frames_rendered']} rendered; frame path {realtime.get('frame_path') or 'tcp'}"
                        + (f", send p95 {float(p95):.1f} ms" if p95 is not None else ""))


def sink_check_results(sink_report: dict | None, waivers: dict | None = None) -> list[CriterionResult]:
    """Every check of the MAVLink sink's report as ``mavlink.<check>``: it passes when the check passed,
    was skipped (nothing to check) or only warned (the warning stays in the reason); a failed check
    fails the gate unless waived."""
    out = []
    for name, c in ((sink_report or {}).get("checks") or {}).items():
        status = str(c.get("status"))
        reason = f"{status}: {c.get('summary', '')}"
        out.append(check_result(f"mavlink.{name}", status != "fail", reason, waivers))
    return out


def validate_waivers(waivers, where: str) -> dict[str, str]:
    """``{check name: reason}`` with every name a known check (``mavlink.<check>``) and every reason a
    non-empty string; ValueError naming ``where`` and the entry otherwise."""
    from harness.mavlink.checks import CHECKS

    if waivers is None:
        return {}
    if not isinstance(waivers, dict):
        raise ValueError(f"{where}: expected a mapping of check name -> reason")
    out = {}
    known = sorted(f"mavlink.{n}" for n in CHECKS)
    for name, reason in waivers.items():
        if name == RUN_COMPLETED:
            raise ValueError(f"{where}.{name}: a run that did not complete cannot be waived")
        if name not in known:
            close = difflib.get_close_matches(str(name), known, n=3)
            raise ValueError(f"{where}.{name}: not a check that can be waived (known: mavlink.<check>"
                             + (f"; closest: {', '.join(close)}" if close else "") + ")")
        if not isinstance(reason, str) or not reason.strip():
            raise ValueError(f"{where}.{name}: a waiver needs its reason (a non-empty string)")
        out[str(name)] = reason.strip()
    return out


def evaluate_gate(criteria, metrics: dict[str, float], profile: str | None = None,
                  checks: list[CriterionResult] | tuple = (), baseline: dict[str, float] | None = None) -> GateResult:
    """Evaluate criteria (strings, Criterion objects or a GateProfile) on flat ``metrics``, then append
    ``checks`` (check_result / sink_check_results). baseline: the flat metrics of a baseline run, for the
    criteria relative to it (``ate_rmse_m <= baseline + 10%``).

    A missing or non-finite metric gives verdict "missing", which fails the gate; so does a relative
    criterion without a baseline or whose metric the baseline lacks."""
    if isinstance(criteria, GateProfile) and profile is None:
        profile = criteria.name
    results = []
    for c in _as_criteria(criteria):
        if c.baseline_pct is not None:
            ref = (baseline or {}).get(c.metric)
            if ref is None or not math.isfinite(float(ref)):
                why = ("needs a baseline run (harness run --baseline DIR)" if baseline is None
                       else f"the baseline run has no {c.metric!r}")
                results.append(CriterionResult(c.text, c.metric, metrics.get(c.metric), c.op, 0.0, "missing", why))
                continue
            threshold = float(ref) + abs(float(ref)) * c.baseline_pct / 100.0
            c = Criterion(c.metric, c.op, threshold, c.text)
            relative = f" (baseline {float(ref):.6g})"
        else:
            relative = ""
        value = metrics.get(c.metric)
        if value is None or not math.isfinite(float(value)):
            close = difflib.get_close_matches(c.metric, list(metrics), n=3)
            hint = f"; closest measured: {', '.join(close)}" if close else ""
            why = "is NaN" if value is not None else "was not measured"
            results.append(CriterionResult(c.text, c.metric, None, c.op, c.threshold, "missing",
                                           f"metric {c.metric!r} {why}{hint}"))
            continue
        value = float(value)
        ok = OPS[c.op](value, c.threshold)
        reason = f"{c.metric} = {value:.6g} {'satisfies' if ok else 'violates'} {c.op} {c.threshold:g}{relative}"
        results.append(CriterionResult(c.text, c.metric, value, c.op, c.threshold, "pass" if ok else "fail", reason))
    return GateResult(tuple(results) + tuple(checks), profile)


_PROFILE_KEYS = {"name", "description", "criteria", "score", "waivers"}
#: the project's own gate profiles (a scenario's gate.profile may name them from anywhere)
GATES_DIR = Path(__file__).resolve().parents[2] / "gates"
#: what a gate profile's file name ends with
PROFILE_SUFFIXES = (".yaml", ".yml")


def resolve_gate_profile(profile: str, scenario_path: str | Path | None) -> Path:
    """A scenario's ``gate.profile`` -> the file to read: relative to the scenario's folder, then to
    the project's gates/ (``gates/x.yaml`` from the project root lands there too). A scenario is
    data: a profile outside those two folders (an absolute path, ``..``, a symbolic link out) or one
    whose name does not end in .yaml/.yml is refused, never opened; a profile from anywhere may be
    given on the command line instead (``harness run --gate FILE``). HarnessError naming the field."""
    where = f"{scenario_path}: gate.profile" if scenario_path is not None else "gate.profile"
    if not str(profile).lower().endswith(PROFILE_SUFFIXES):
        raise HarnessError(f"{where}: {profile!r} is not a gate profile (a .yaml or .yml file in the scenario's "
                           "folder or the project's gates/)")
    roots = ([Path(scenario_path).resolve().parent] if scenario_path is not None else []) + [GATES_DIR]
    for candidate in [root / profile for root in roots] + [GATES_DIR.parent / profile]:
        path = candidate.resolve()
        if any(path.is_relative_to(root) for root in roots) and path.is_file():
            return path
    if Path(profile).is_absolute() or any(not (root / profile).resolve().is_relative_to(root) for root in roots):
        raise HarnessError(f"{where}: {profile!r} lies outside the scenario's folder and the project's gates/; "
                           "a profile from elsewhere must be given on the command line (--gate FILE)")
    raise HarnessError(f"{where}: {profile!r}: no such file (looked in the scenario's folder and in {GATES_DIR})")


def _line_of(path: Path, *keys) -> str:
    """":LINE" of the node at ``keys`` (mapping keys and list indices) in the YAML file, or ""."""
    import yaml

    try:
        node = yaml.compose(path.read_text(), Loader=yaml.SafeLoader)
        for key in keys:
            if isinstance(node, yaml.MappingNode):
                node = next(v for k, v in node.value if isinstance(k, yaml.ScalarNode) and k.value == key)
            else:
                node = node.value[key]
        return f":{node.start_mark.line + 1}"
    except Exception:  # noqa: BLE001 - a position is a courtesy; the message stands without it
        return ""


def load_gate_file(path: str | Path) -> GateProfile:
    """Read a gate profile YAML; HarnessError ``FILE[:LINE]: field: what was expected`` on any problem.

    The messages never repeat what the file holds (no key, value or criterion text): a profile may be
    a file a scenario merely names, and the error must not disclose it (docs/reliability.md)."""
    path = Path(path)
    data = load_yaml(path, "gate", quote=False)
    if not isinstance(data, dict):
        raise HarnessError(f"{path}: expected a mapping with 'criteria' (a list of 'metric OP number' strings)")
    unknown = [key for key in data if key not in _PROFILE_KEYS]
    if unknown:
        raise HarnessError(f"{path}{_line_of(path, unknown[0])}: unknown field "
                           f"(allowed: {', '.join(sorted(_PROFILE_KEYS))})")
    items = data.get("criteria")
    if not isinstance(items, list) or not items:
        raise HarnessError(f"{path}: criteria: expected a non-empty list of strings like 'ate_rmse_m <= 3.4'")
    criteria = []
    for k, item in enumerate(items):
        try:
            criteria.append(Criterion.parse(item))
        except ValueError:
            what = ("expected a string like 'ate_rmse_m <= 3.4'" if not isinstance(item, str) else
                    f"cannot parse: expected 'metric OP number' with OP one of {', '.join(OPS)} and a finite "
                    "number (e.g. 'ate_rmse_m <= 3.4', 'kitti_trans_pct@400m <= 2.0')")
            raise HarnessError(f"{path}{_line_of(path, 'criteria', k)}: criteria[{k}]: {what}") from None
    score = data.get("score") or {}
    if not isinstance(score, dict):
        raise HarnessError(f"{path}{_line_of(path, 'score')}: score: expected a mapping of score options")
    _check_score_options(path, score)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise HarnessError(f"{path}{_line_of(path, key)}: {key}: expected a string")
    try:
        waivers = validate_waivers(data.get("waivers"), "waivers")
    except ValueError:  # said without the entry: a profile's content is never repeated (docs/reliability.md D5)
        raise HarnessError(f"{path}{_line_of(path, 'waivers')}: waivers: expected a mapping of check name "
                           "(mavlink.<check>, not run.completed) -> a non-empty reason") from None
    return GateProfile(str(data.get("name") or path.stem), str(data.get("description") or "").strip(),
                       tuple(criteria), dict(score), path, waivers)


def _check_score_options(path: Path, score: dict) -> None:
    """HarnessError naming the first score option of a profile that ScoreOptions refuses (by its
    name when it is a known option, by its line otherwise), without its value."""
    from dataclasses import fields

    from harness.scoring import ScoreOptions  # local: keeps the gate importable without numpy work

    known = {f.name for f in fields(ScoreOptions)}
    for key in score:
        if key not in known:
            raise HarnessError(f"{path}{_line_of(path, 'score', key)}: score: unknown score option "
                               "(docs/scoring.md lists them)")
    try:
        ScoreOptions.from_dict(score)
    except (ValueError, TypeError) as exc:
        named = re.match(r"score option (\w+)", str(exc))
        name = named.group(1) if named and named.group(1) in score else None
        field = f"score.{name}" if name else "score"
        raise HarnessError(f"{path}{_line_of(path, *field.split('.'))}: {field}: refused by the score options' "
                           "rules (docs/scoring.md, 'options')") from None


def _fmt(value) -> str:
    return "–" if value is None else f"{value:.6g}"


def write_junit(path: str | Path, gate_result: GateResult, suite_name: str = "vo-harness gate") -> Path:
    """Write ``gate_result`` as JUnit XML: one <testcase> per criterion, <failure> for fail and
    missing. Written to a temporary name and renamed."""
    path = Path(path)
    n, fails = len(gate_result.results), gate_result.count("fail") + gate_result.count("missing")
    skipped = gate_result.count("waived")
    stamp = _dt.datetime.now().replace(microsecond=0).isoformat()
    root = ET.Element("testsuites", name=suite_name, tests=str(n), failures=str(fails), errors="0", time="0")
    suite = ET.SubElement(root, "testsuite", name=suite_name, tests=str(n), failures=str(fails), errors="0",
                          skipped=str(skipped), time="0", timestamp=stamp, hostname=socket.gethostname() or "localhost")
    props = ET.SubElement(suite, "properties")
    ET.SubElement(props, "property", name="profile", value=str(gate_result.profile or ""))
    ET.SubElement(props, "property", name="verdict", value="pass" if gate_result.passed else "fail")
    classname = "gate." + _slug(gate_result.profile or suite_name)
    for r in gate_result.results:
        case = ET.SubElement(suite, "testcase", name=r.name, classname=classname, time="0")
        if r.verdict == "waived":
            ET.SubElement(case, "skipped", message=r.reason)
        elif r.verdict != "pass":
            kind = ("MissingMetric" if r.verdict == "missing" else "RunIncomplete" if r.metric == RUN_COMPLETED
                    else "RenderStalled" if r.metric == REALTIME_RENDER_STALLS
                    else "FramesSkipped" if r.metric == REALTIME_FRAMES_SKIPPED
                    else "CheckFailed" if r.metric.startswith("mavlink.") else "ThresholdExceeded")
            failure = ET.SubElement(case, "failure", message=r.reason, type=kind)
            failure.text = (r.reason if kind in ("RunIncomplete", "RenderStalled", "FramesSkipped", "CheckFailed")
                            else f"{r.metric} = {_fmt(r.value)}, required {r.op} {r.threshold:g}")
        out = ET.SubElement(case, "system-out")
        out.text = f"value={_fmt(r.value)} threshold={r.threshold:g} op={r.op} verdict={r.verdict}"
    ET.indent(root)
    tmp = path.with_name(path.name + ".tmp")
    ET.ElementTree(root).write(tmp, encoding="UTF-8", xml_declaration=True)
    os.replace(tmp, path)
    return path


def gate_markdown(gate_result: GateResult, title: str | None = None) -> str:
    """A Markdown section: the verdict and one table row per criterion."""
    verdict = "PASS" if gate_result.passed else "FAIL"
    mark = "✅" if gate_result.passed else "❌"
    head = title or f"Gate {gate_result.profile or ''}".strip()
    lines = [f"### {mark} {head}: {verdict}", "",
             f"{gate_result.count('pass')} passed, {gate_result.count('fail')} failed, "
             f"{gate_result.count('missing')} missing, {gate_result.count('waived')} waived", "",
             "| criterion | value | verdict | reason |", "|---|---:|---|---|"]
    icons = {"pass": "✅ pass", "fail": "❌ fail", "missing": "⚠️ missing", "waived": "➖ waived"}
    for r in gate_result.results:
        lines.append(f"| `{r.name}` | {_fmt(r.value)} | {icons[r.verdict]} | {r.reason.replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def append_github_summary(gate_result: GateResult, title: str | None = None, path: str | Path | None = None,
                          extra_markdown: str | None = None) -> Path | None:
    """Append ``gate_markdown`` (and ``extra_markdown``) to ``path`` or $GITHUB_STEP_SUMMARY;
    returns the file written, or None when neither is set."""
    target = path or os.environ.get("GITHUB_STEP_SUMMARY")
    if not target:
        return None
    target = Path(target)
    text = gate_markdown(gate_result, title) + ("\n" + extra_markdown.rstrip() + "\n" if extra_markdown else "") + "\n"
    try:
        with target.open("a", encoding="utf-8") as fh:
            fh.write(text)
    except OSError as exc:
        raise HarnessError(f"{target}: cannot append the GitHub step summary: {exc.strerror}") from None
    return target
