"""The shipped seed scenarios: their trajectory, camera and sensors sections parse with the models and
fly the missions the seeds describe."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from harness.camera import CameraModel, CameraSection
from harness.flight.sensors import SensorsSection
from harness.flight.trajectory import TrajectorySection, build_trajectory

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
NAMES = ["fpv_strike_forest", "isr_orbit_boreal", "vtol_stepped_altitude"]
FLAT = lambda x, y: np.zeros_like(np.asarray(x, dtype=float))  # noqa: E731


def _load(name):
    data = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    return data, build_trajectory(TrajectorySection.model_validate(data["trajectory"]), FLAT)


@pytest.mark.parametrize("name", NAMES + [n + "_short" for n in NAMES])
def test_sections_parse(name):
    data = yaml.safe_load((SCENARIOS / f"{name}.yaml").read_text())
    assert data["name"] == name and data["navigator"]["kind"] == "reference_vo" and data["gate"]["criteria"]
    assert data["terrain"]["kind"] in ("boreal", "forest_canopy", "snow", "water", "dem")
    camera = CameraModel(CameraSection.model_validate(data["camera"]))
    SensorsSection.model_validate(data["sensors"])
    assert camera.fps == 30 and camera.calibration().fx_px == pytest.approx(6e-3 / 3.1e-6 * camera.width_px / 2028)
    if name.endswith("_short"):
        assert camera.width_px == 508


def test_fpv_strike_two_km_one_way_in_five_minutes():
    _, traj = _load("fpv_strike_forest")
    assert traj.duration_s == pytest.approx(300.0, abs=10.0)
    end = traj.position_world_m([traj.duration_s])[0]
    assert math.hypot(end[0], end[1]) == pytest.approx(2000.0, abs=50.0)
    assert traj.section.vehicle == "multirotor"
    assert traj.agl_m([100.0])[0] == pytest.approx(120.0, abs=0.1)


def test_isr_orbit_3_km_radius_6_min_period_5_laps():
    _, traj = _load("isr_orbit_boreal")
    assert traj.duration_s == pytest.approx(1800.0, abs=1.0)
    laps = [leg for leg in traj.legs if "_lap" in leg[0]]
    assert len(laps) == 5 and all(b - a == pytest.approx(360.0, abs=0.5) for _, a, b in laps)
    t = np.linspace(0.0, 1800.0, 400)
    radius = np.linalg.norm(traj.position_world_m(t)[:, :2], axis=1)   # the orbit is centred on the origin
    assert np.abs(radius - 3000.0).max() < 1.0
    assert np.allclose(traj.position_world_m([360.0 * k for k in range(6)])[:, :2], [0.0, -3000.0], atol=1.0)


def test_vtol_stepped_descent_at_85_kmh():
    _, traj = _load("vtol_stepped_altitude")
    speed = np.linalg.norm(traj.velocity_world_mps(np.linspace(10, traj.duration_s - 10, 200))[:, :2], axis=1)
    assert np.median(speed) == pytest.approx(85 / 3.6, abs=0.1)
    steps = {name: (a, b) for name, a, b in traj.legs if "loiter" not in name}
    assert list(steps) == ["step_250m", "step_200m", "step_150m", "step_100m"]
    for name, (a, b) in steps.items():
        alt = float(name.split("_")[1][:-1])
        assert traj.agl_m(np.linspace(a + 8, b - 8, 20)) == pytest.approx(np.full(20, alt), abs=0.01)
    assert sum(1 for name, _, _ in traj.legs if "loiter" in name) == 3


def test_the_papers_whole_mission_is_66_48_km_at_85_kmh_in_four_altitude_steps():
    """scenarios/vtol_stepped_altitude_66km.yaml is the seed paper's mission at its length: 66.48 km
    (over its own terrain: the legs follow the ground at constant AGL), 85 km/h, four steps at
    250/200/150/100 m AGL, and at 30 fps the ~84,400 frames docs/scaling.md's arithmetic uses."""
    from harness.scenario import load_scenario
    from terrains import make_terrain

    scenario = load_scenario(SCENARIOS / "vtol_stepped_altitude_66km.yaml")
    terrain = make_terrain(scenario.terrain, texel_m=1.0)
    traj = build_trajectory(scenario.trajectory, terrain.height_m)
    assert traj.path_length_m == pytest.approx(66_480.0, rel=1e-3)
    speed = np.linalg.norm(traj.velocity_world_mps(np.linspace(10, traj.duration_s - 10, 400))[:, :2], axis=1)
    assert np.median(speed) == pytest.approx(85 / 3.6, abs=0.1)
    steps = [name for name, _, _ in traj.legs if "loiter" not in name]
    assert steps == ["step_250m", "step_200m", "step_150m", "step_100m"]
    assert scenario.camera.fps == 30 and traj.duration_s * 30 == pytest.approx(84_430, abs=30)
