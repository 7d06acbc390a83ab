"""`harness dataset --format rosbag2|rosbag1`: every topic read back with rosbags (AnyReader), counts, stamps
and an image bit for bit. Real parts: a real rendered 0.8 s demo flight at 1/10 resolution, real bags."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from harness.frames.dataset_writer import write_dataset
from harness.frames.rosbag_writer import pressure_pa
from harness.frames.source import FrameSource
from harness.scenario import load_scenario
from nav_under_test.contract.geometry import matrix_from_quat_xyzw

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The scenario, its frames as a FrameSource gives them, all IMU samples up to the last frame, and the
    frame cache the exports render into."""
    mp = pytest.MonkeyPatch()
    mp.setenv("VO_HARNESS_CACHE", str(tmp_path_factory.mktemp("cache")))
    scenario = load_scenario(ROOT / "scenarios" / "demo.yaml", {
        "camera": {"render_scale": 0.1}, "recording": {"enabled": False},
        "trajectory": {"segments": [{"kind": "straight", "name": "a", "duration_s": 0.8}]}})
    source = FrameSource(scenario)
    try:
        sims = list(source.frames(prefetch=False))
        baro = [source.sensors.baro_alt_m(k / 25.0) for k in range(int(sims[-1].t_exposure_s * 25.0 + 1e-9) + 1)]
    finally:
        source.close()
    yield scenario, sims, baro
    mp.undo()


def _messages(path: Path) -> dict[str, list]:
    """topic -> [(bag time ns, message)] of every message, with rosbags' own reader."""
    out: dict[str, list] = {}
    with AnyReader([path]) as reader:
        for conn, t_ns, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t_ns, reader.deserialize(raw, conn.msgtype), conn.msgtype))
    return out


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


@pytest.mark.parametrize("kind, bag", [("rosbag2", "rosbag2"), ("rosbag1", "dataset.bag")])
def test_every_topic_reads_back_with_its_counts_stamps_and_an_image_bit_for_bit(tmp_path, flown, kind, bag):
    scenario, sims, baro = flown
    info = write_dataset(scenario, tmp_path / kind, kind)
    assert info.manifest["bag"] == bag and (tmp_path / kind / bag).exists()
    if kind == "rosbag2":  # an MCAP bag: rosbag2's metadata and one .mcap file, MCAP's magic at its start
        files = sorted(p.name for p in (tmp_path / kind / bag).iterdir())
        assert "metadata.yaml" in files and "storage_identifier: mcap" in \
            (tmp_path / kind / bag / "metadata.yaml").read_text()
        (mcap,) = (tmp_path / kind / bag).glob("*.mcap")
        assert mcap.read_bytes()[:8] == b"\x89MCAP0\r\n"
    msgs = _messages(tmp_path / kind / bag)
    n = len(sims)
    imu = np.concatenate([s.sensors.imu for s in sims])
    expected = {"/cam0/image_raw": n, "/cam0/camera_info": n, "/ground_truth/pose": n, "/imu0": len(imu),
                "/baro": len(baro)}
    assert {t: len(m) for t, m in msgs.items()} == expected
    assert {t: v["messages"] for t, v in info.manifest["topics"].items()} == expected
    assert msgs["/cam0/image_raw"][0][2] == "sensor_msgs/msg/Image"
    # images: stamped at the frame's exposure middle, header and bag time alike; one bit for bit
    for (t_ns, img, _), sim in zip(msgs["/cam0/image_raw"], sims):
        assert t_ns == _stamp_ns(img) == round(sim.frame.t_s * 1e9)
    _, img, _ = msgs["/cam0/image_raw"][n // 2]
    pixels = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width, 3)
    assert img.encoding == "rgb8" and img.step == 3 * img.width
    np.testing.assert_array_equal(pixels, sims[n // 2].frame.image)
    # camera_info: the calibration's K and lens
    c = sims[0]
    _, ci, _ = msgs["/cam0/camera_info"][0]
    k = np.asarray(ci.K if kind == "rosbag1" else ci.k).reshape(3, 3)
    assert (ci.width, ci.height) == (img.width, img.height) and k[0, 0] > 0 and k[2, 2] == 1.0
    assert ci.distortion_model == "plumb_bob" and ci.header.frame_id == "cam0"
    # IMU: every sample, its own stamp, the values as the sensor model gave them
    stamps = np.array([_stamp_ns(m) for _, m, _ in msgs["/imu0"]])
    np.testing.assert_array_equal(stamps, np.round(imu[:, 0] * 1e9).astype(np.int64))
    gyro = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m, _ in msgs["/imu0"]])
    np.testing.assert_array_equal(gyro, imu[:, 1:4])
    assert msgs["/imu0"][0][1].orientation_covariance[0] == -1.0
    # barometer at its 25 Hz, as pressure
    _, p0, _ = msgs["/baro"][3]
    assert _stamp_ns(p0) == round(3 / 25.0 * 1e9) and p0.fluid_pressure == pytest.approx(pressure_pa(baro[3]))
    # ground truth: world ENU from body FRD at the true exposure middle
    for (t_ns, pose, _), sim in zip(msgs["/ground_truth/pose"], sims):
        assert t_ns == round(sim.t_exposure_s * 1e9)
        p = pose.pose
        assert np.allclose([p.position.x, p.position.y, p.position.z], sim.world_from_body[:3, 3])
        q = [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
        assert np.allclose(matrix_from_quat_xyzw(np.array(q)), sim.world_from_body[:3, :3], atol=1e-9)
    assert c.frame.index == 0


def test_pressure_follows_the_standard_atmosphere():
    assert pressure_pa(0.0) == pytest.approx(101325.0)
    assert pressure_pa(1000.0) == pytest.approx(89874.6, rel=1e-4)  # ISA at 1 km
