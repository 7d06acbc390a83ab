"""The reference VO's use of the IMU: rotations from the integrated gyro, and which way is down
(levelled on the accelerometer in steady flight, carried by the gyro through manoeuvres)."""

import math

import numpy as np
import pytest

from harness.flight.sensors import SensorsSection, SensorSuite
from harness.flight.trajectory import TrajectorySection, build_trajectory
from nav_under_test.contract.conventions import NED_FROM_ENU
from nav_under_test.reference_vo import ReferenceVoParams, _Gravity, _GyroIntegrator

FLAT = lambda x, y: 0.0 * np.asarray(x)  # noqa: E731


@pytest.fixture(scope="module")
def turn():
    """10 s straight, a 90 deg right turn at 25 deg bank (7.6 s), 25 s straight."""
    return build_trajectory(TrajectorySection.model_validate({
        "start": {"altitude_m": 120.0, "heading_deg": 0.0, "speed_mps": 22.0},
        "segments": [{"kind": "straight", "duration_s": 10.0}, {"kind": "turn", "angle_deg": 90.0, "bank_deg": 25.0},
                     {"kind": "straight", "duration_s": 25.0}]}), FLAT)


def _frames(traj, sensors_section, fps=30.0):
    suite = SensorSuite(SensorsSection.model_validate(sensors_section), traj, seed=3)
    t = np.arange(1, int(traj.duration_s * fps)) / fps
    prev = np.r_[0.0, t[:-1]]
    return t, [suite.at_frame(a, b, b + 0.01) for a, b in zip(prev, t)]


def test_the_integrated_gyro_gives_the_rotation_between_frames(turn):
    """Ideal IMU: the gyro's rotation between any two frames matches the truth's to 0.01 deg, through
    the turn (the autopilot's attitude would be off by the levelling error)."""
    t, frames = _frames(turn, "ideal")
    gyro = _GyroIntegrator()
    g_from_body = [gyro.at(ti, f.imu) for ti, f in zip(t, frames)]
    truth = NED_FROM_ENU @ turn.rotation_world_from_body(t)
    for i, j in [(0, 300), (290, 520), (100, 900)]:
        rel = g_from_body[j].T @ g_from_body[i]
        rel_true = truth[j].T @ truth[i]
        angle = math.degrees(np.arccos(np.clip((np.trace(rel.T @ rel_true) - 1) / 2, -1, 1)))
        assert angle < 0.01, (i, j, angle)
    assert _GyroIntegrator().at(1.0, np.zeros((0, 7))) is None


def _downs(traj, t, frames, start=0):
    """Feed the frames from ``start`` to a _Gravity: (N, 3) its down, (N,) trusted, (N, 3) the AHRS's
    down, (N, 3) the true down (body FRD)."""
    gravity, gyro = _Gravity(ReferenceVoParams()), _GyroIntegrator()
    out = [gravity.update(ti, f.imu, f.attitude_ned_from_body, gyro.at(ti, f.imu)) for ti, f in zip(t[start:], frames[start:])]
    ahrs = np.array([f.attitude_ned_from_body.T @ [0.0, 0.0, 1.0] for f in frames[start:]])
    truth = np.einsum("nji,j->ni", NED_FROM_ENU @ traj.rotation_world_from_body(t[start:]), [0.0, 0.0, 1.0])
    return np.array([d for d, _ in out]), np.array([ok for _, ok in out]), ahrs, truth


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0)))


def test_down_is_levelled_on_the_accelerometer_in_steady_flight_and_carried_by_the_gyro_through_a_turn(turn):
    """Consumer IMU and an AHRS levelling on the raw specific force (no airspeed, as a multirotor's
    or a fixed-wing's without a pitot): through the turn the VO's down stays within 3 deg of the truth
    (the gyro's cross-axis and bias) while the AHRS's is off by more than 8 deg; 5 s after the turn it
    is within 0.6 deg again, while the AHRS's is still off by more than 1.5 deg (its integrator)."""
    t, frames = _frames(turn, {"ahrs": {"centripetal": "none"}})
    down, trusted, ahrs, truth = _downs(turn, t, frames)
    _, (_, t_in, t_out), _ = turn.legs
    err, ahrs_err = _angle_deg(down, truth), _angle_deg(ahrs, truth)
    before = (t > 1.5) & (t < t_in - 0.5)
    manoeuvre = (t > t_in + 3.0) & (t < t_out)
    after = (t > t_out + 5.0) & (t < t_out + 12.0)
    assert trusted.all()
    assert err[t < t_in - 0.5].max() < 0.5 and err[before].max() < 0.5
    assert ahrs_err[manoeuvre].max() > 8.0 and err[manoeuvre].max() < 3.0
    assert err[after].max() < 0.6 and ahrs_err[after].min() > 1.5


def test_a_start_in_a_turn_trusts_no_gravity_until_the_first_steady_second(turn):
    """The VO switched on mid-turn has only the AHRS's tilt, pulled by the turn: untrusted (the prior
    off) until a second of steady flight after the turn has levelled it on the accelerometer."""
    t, frames = _frames(turn, {})
    _, (_, t_in, t_out), _ = turn.legs
    start = int(np.searchsorted(t, t_in + 2.0))
    down, trusted, _, truth = _downs(turn, t, frames, start)
    tt = t[start:]
    assert not trusted[(tt > tt[0] + 1.0) & (tt < t_out)].any()
    late = tt > t_out + 4.0
    assert trusted[late].all() and _angle_deg(down, truth)[late].max() < 0.6
    # without an IMU the autopilot's attitude is all there is, and it is used
    d, ok = _Gravity(ReferenceVoParams()).update(1.0, np.zeros((0, 7)), np.eye(3), None)
    assert ok and d == pytest.approx([0.0, 0.0, 1.0])


def test_a_start_in_an_orbit_levels_on_the_turns_acceleration_given_the_vos_velocity():
    """An orbit from the first second (a steady 25 deg bank turn, as the ISR mission flies): without a
    velocity the specific force is pulled 25 deg by the turn and never levels (the prior stays off);
    with the VO's velocity (body FRD, here the truth's, or 5 % long as a barometric scale may be) the
    turn's omega x v is taken off: trusted from about 1 s on, down levelled to within 0.6 deg (2 deg) of
    the truth; then, the first levelling done, the gyro carries it through the rest of the orbit (a
    consumer part's bias: within 2.5 deg after 25 s)."""
    orbit = build_trajectory(TrajectorySection.model_validate({
        "start": {"altitude_m": 300.0, "heading_deg": 0.0, "speed_mps": 22.0},
        "segments": [{"kind": "turn", "angle_deg": 300.0, "bank_deg": 25.0}]}), FLAT)
    t, frames = _frames(orbit, {})
    truth = np.einsum("nji,j->ni", NED_FROM_ENU @ orbit.rotation_world_from_body(t), [0.0, 0.0, 1.0])
    v_body = np.einsum("nji,nj->ni", orbit.rotation_world_from_body(t), orbit.velocity_world_mps(t))
    (_, t_in, t_out), = orbit.legs
    steady = (t > t_in + 4.0) & (t < t_out - 1.0)

    def fly(scale):
        gravity, gyro = _Gravity(ReferenceVoParams()), _GyroIntegrator()
        out = [gravity.update(ti, f.imu, f.attitude_ned_from_body, gyro.at(ti, f.imu),
                              None if scale is None else scale * v) for ti, f, v in zip(t, frames, v_body)]
        return np.array([d for d, _ in out]), np.array([ok for _, ok in out])

    down, trusted = fly(None)
    assert not trusted[steady].any()
    for scale, tolerance_deg in ((1.0, 0.6), (1.05, 2.0)):
        down, trusted = fly(scale)
        # the first window judges the AHRS's tilt (trusted before it, as in cruise): not steady here
        first = int(np.argmax(~trusted)) + int(np.argmax(trusted[np.argmax(~trusted):]))
        assert trusted[first:].all() and t[first] < t_in + 2.0, scale
        err = _angle_deg(down, truth)
        assert err[first] < tolerance_deg, (scale, err[first])
        assert err[steady].max() < 2.5, scale


def test_the_tilt_sigma_of_down_covers_its_error_through_the_turn(turn):
    """The tilt error the covariance carries (_Gravity.relative_tilt_sigma_rad, the map's origin at the
    first frame, so the autopilot's tilt) against the error of down relative to that origin's, on the
    consumer IMU with the airspeed-levelling AHRS: within 3 sigma at every frame, and the turn (90 deg
    of yaw, 25 deg of bank in and out) grows the sigma by the gyro's error in proportion to the rotation
    (sensitivity and cross-axis: 1.35 % of ~140 deg, ~1.9 deg), not by its bias alone (0.05 deg/s x 7.6 s)."""
    from scipy.spatial.transform import Rotation

    t, frames = _frames(turn, {})
    gravity, gyro = _Gravity(ReferenceVoParams()), _GyroIntegrator()
    truth = np.einsum("nji,j->ni", NED_FROM_ENU @ turn.rotation_world_from_body(t), [0.0, 0.0, 1.0])
    errors, sigmas = [], []
    for k, (ti, f) in enumerate(zip(t, frames)):
        down, _ = gravity.update(ti, f.imu, f.attitude_ned_from_body, gyro.at(ti, f.imu))
        if k == 0:
            gravity.mark_origin(gravity.error_coeffs)
        # the error as a rotation vector of the true down onto the VO's, body frame
        errors.append(Rotation.align_vectors([down], [truth[k]])[0].as_rotvec())
        sigmas.append(gravity.relative_tilt_sigma_rad)
    relative = np.linalg.norm(np.array(errors) - errors[0], axis=1)
    sigmas = np.array(sigmas)
    assert np.all(relative <= 3.0 * sigmas + 1e-9), (np.degrees(relative.max()), np.degrees(sigmas[relative.argmax()]))
    _, (_, t_in, t_out), _ = turn.legs
    before, after = np.searchsorted(t, t_in), np.searchsorted(t, t_out)
    grown = np.degrees(sigmas[after] - sigmas[before])
    assert 1.2 < grown < 3.0, grown
