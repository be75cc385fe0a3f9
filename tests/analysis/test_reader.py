"""The reader: same series from a recording and a batch result; bad inputs."""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from analysis_helpers import (
    assert_same_series,
    quaternion_from_matrix,
    rotation_b2g,
    truncate_copy,
    write_recording_from_result,
    write_synthetic_result,
)

from esail_ros.analysis import analyze_main
from esail_ros.analysis.reader import (
    REQUIRED_BATCH_ARRAYS,
    InputFormatError,
    RecordingTruncatedWarning,
    detect_format,
    euler_zyx_from_quaternion,
    read_batch_result,
    read_recording,
    read_run,
)
from msgs_util.schemas import schema_text


@pytest.mark.timeout(120)
def test_recording_and_batch_give_same_series(batch_result, batch_recording):
    bat = read_batch_result(batch_result)
    rec = read_recording(batch_recording)
    assert rec.kind == "recording" and bat.kind == "batch"
    assert not rec.truncated
    assert bat.sample_count > 100
    assert_same_series(rec, bat)


@pytest.mark.timeout(60)
def test_recording_and_synthetic_result_give_same_series(synthetic_result, synthetic_recording):
    """The same check on a file that exercises every optional array."""
    assert_same_series(read_run(synthetic_recording), read_run(synthetic_result))


@pytest.mark.timeout(60)
def test_recording_at_a_control_period_is_matched_by_stamp(synthetic_result, tmp_path):
    rec_path = tmp_path / "strided.mcap"
    write_recording_from_result(synthetic_result, rec_path, stride=5)
    rec = read_recording(rec_path)
    bat = read_batch_result(synthetic_result)
    assert rec.sample_count == (bat.sample_count + 4) // 5
    np.testing.assert_allclose(rec.t_s, bat.t_s[::5], atol=1e-9)
    np.testing.assert_array_equal(rec.libration_in_plane_rad, bat.libration_in_plane_rad[::5])


@pytest.mark.timeout(60)
def test_faster_tick_topics_are_matched_at_the_same_stamp(synthetic_result, tmp_path):
    """Odometry and commands at every tick, state topics every 4th: exact match."""
    rec_path = tmp_path / "rates.mcap"
    write_recording_from_result(synthetic_result, rec_path, rate_stride=4)
    rec = read_recording(rec_path)
    bat = read_batch_result(synthetic_result)
    np.testing.assert_allclose(rec.t_s, bat.t_s[::4], atol=1e-9)
    np.testing.assert_array_equal(rec.hub_omega_radps, bat.hub_omega_radps[::4])
    # a command acts over the period after its stamp: none before t = 0
    assert np.isnan(rec.control_torque_body_nm[0]).all()
    np.testing.assert_allclose(rec.control_torque_body_nm[1:], bat.control_torque_body_nm[4::4])
    np.testing.assert_allclose(rec.thrust_n[1:], bat.thrust_n[4::4])
    np.testing.assert_allclose(rec.hub_euler_rad, bat.hub_euler_rad[::4], atol=1e-12)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("diagnostics_jams", [False, True])
def test_jam_is_read_from_the_recording(tmp_path, diagnostics_jams):
    """From /diagnostics jammed_J, else from /esail/fault/status via /clock."""
    res = write_synthetic_result(tmp_path / "jam.npz", duration_s=4.0, jam_at_s=1.5)
    rec_path = tmp_path / "jam.mcap"
    write_recording_from_result(res, rec_path, diagnostics_jams=diagnostics_jams)
    rec, bat = read_recording(rec_path), read_batch_result(res)
    np.testing.assert_array_equal(rec.jammed, bat.jammed)
    assert [(e.tether, e.t_s) for e in rec.jam_events] == [(0, pytest.approx(1.5))]
    assert [(e.tether, e.t_s) for e in bat.jam_events] == [(0, pytest.approx(1.5))]


def test_euler_from_quaternion_inverts_the_spec_matrix():
    rng = np.random.default_rng(4)
    euler = np.column_stack(
        [rng.uniform(-3, 3, 200), rng.uniform(-1.5, 1.5, 200), rng.uniform(-3, 3, 200)]
    )
    q = np.array([quaternion_from_matrix(rotation_b2g(e)) for e in euler])
    np.testing.assert_allclose(euler_zyx_from_quaternion(q), euler, atol=1e-9)


@pytest.mark.timeout(60)
@pytest.mark.parametrize("keep_fraction", [0.35, 0.7, 0.97, 0.9999])
def test_truncated_recording_is_read_to_the_cut(synthetic_recording, tmp_path, keep_fraction):
    """Cut in the data section (0.35, 0.7) or in the summary (the last %)."""
    full = read_recording(synthetic_recording)
    cut = truncate_copy(synthetic_recording, tmp_path / "cut.mcap", keep_fraction)
    with pytest.warns(RecordingTruncatedWarning, match="cut.mcap"):
        part = read_recording(cut)
    assert part.truncated
    assert 0 < part.sample_count <= full.sample_count
    if keep_fraction < 0.9:
        assert part.sample_count < full.sample_count
    n = part.sample_count
    # what was read is exactly the beginning of the run
    np.testing.assert_array_equal(part.t_s, full.t_s[:n])
    np.testing.assert_array_equal(part.deployed_length_m, full.deployed_length_m[:n])
    np.testing.assert_array_equal(part.libration_in_plane_rad, full.libration_in_plane_rad[:n])
    # the cut lies near the kept fraction of the run (chunks are 16 kB)
    assert part.t_s[-1] <= full.t_s[-1] * (keep_fraction + 0.05)


@pytest.mark.timeout(60)
def test_truncated_recording_analyze_exits_zero_with_warning(synthetic_recording, tmp_path, capsys):
    cut = truncate_copy(synthetic_recording, tmp_path / "crashed.mcap", 0.5)
    assert analyze_main([str(cut), "--out", str(tmp_path / "out"), "--figures", "solver"]) == 0
    err = capsys.readouterr().err
    assert "crashed.mcap" in err and "truncated" in err


@pytest.mark.timeout(60)
def test_unfinished_recording_without_footer_warns(synthetic_result, tmp_path):
    """A file whose writer never called finish(): records complete, no footer."""
    from mcap_ros2.writer import Writer

    buf = io.BytesIO()
    w = Writer(buf, chunk_size=4096)
    schema = w.register_msgdef(
        "sensor_msgs/msg/JointState", schema_text("sensor_msgs/msg/JointState")
    )
    for i in range(50):
        msg = {
            "header": {"stamp": {"sec": 0, "nanosec": i * 10_000_000}, "frame_id": ""},
            "name": ["tether_1", "tether_2"],
            "position": [10.0 + 0.002 * i, 10.0 + 0.002 * i],
            "velocity": [0.2, 0.2],
            "effort": [0.3, 0.3],
        }
        w.write_message("/esail/tethers/reels", schema, msg, log_time=i)
    path = tmp_path / "unfinished.mcap"
    path.write_bytes(buf.getvalue())  # finish() never called: last chunk still buffered
    with pytest.warns(RecordingTruncatedWarning):
        run = read_recording(path)
    assert 0 < run.sample_count < 50
    assert run.tether_count == 2


def _write_npz_without(src: Path, dst: Path, drop: str) -> Path:
    arrays = dict(np.load(src, allow_pickle=False))
    del arrays[drop]
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("drop", ["t", "libration_in_plane", "residual"])
def test_result_lacking_a_required_array_is_refused(synthetic_result, tmp_path, drop):
    bad = _write_npz_without(synthetic_result, tmp_path / "bad.npz", drop)
    with pytest.raises(InputFormatError, match=rf"bad\.npz.*missing arrays.*\b{drop}\b"):
        read_run(bad)


def test_result_with_extra_arrays_is_accepted(synthetic_result):
    run = read_run(synthetic_result)
    assert "an_extra_array" in np.load(synthetic_result).files
    assert run.tether_count == 4
    assert set(REQUIRED_BATCH_ARRAYS) <= set(np.load(synthetic_result).files)


def test_result_with_inconsistent_shapes_is_refused(synthetic_result, tmp_path):
    arrays = dict(np.load(synthetic_result, allow_pickle=False))
    arrays["tension_hub"] = arrays["tension_hub"][:-3]
    np.savez(tmp_path / "short.npz", **arrays)
    with pytest.raises(InputFormatError, match=r"short\.npz.*tension_hub"):
        read_run(tmp_path / "short.npz")


def _write_other_mcap(path: Path) -> Path:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f, Writer(f) as w:
        schema = w.register_msgdef("std_msgs/msg/String", schema_text("std_msgs/msg/String"))
        w.write_message("/chatter", schema, {"data": "hello"}, log_time=1)
    return path


def _write_not_inputs(tmp_path: Path) -> dict[str, Path]:
    files = {
        "text.txt": b"time,value\n0,1\n",
        "random.bin": bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)),
        "empty.mcap": b"",
        "fake.mcap": b"\x89MCAP0\r\n" + b"\x00" * 3,
        "plain.zip": b"PK\x03\x04" + b"\x00" * 60,
    }
    out = {}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        out[name] = tmp_path / name
    (tmp_path / "summary.json").write_text(json.dumps({"case": "E"}))
    out["summary.json"] = tmp_path / "summary.json"
    out["chatter.mcap"] = _write_other_mcap(tmp_path / "chatter.mcap")
    out["missing.npz"] = tmp_path / "missing.npz"
    return out


@pytest.mark.parametrize(
    "name",
    [
        "text.txt", "random.bin", "empty.mcap", "fake.mcap", "plain.zip",
        "summary.json", "chatter.mcap", "missing.npz",
    ],
)  # fmt: skip
def test_non_inputs_are_refused_naming_the_file(tmp_path, name):
    path = _write_not_inputs(tmp_path)[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RecordingTruncatedWarning)
        with pytest.raises(InputFormatError, match=name.replace(".", r"\.")):
            read_run(path)


def test_analyze_refuses_a_non_input_with_a_clear_message(tmp_path, capsys, synthetic_result):
    bad = tmp_path / "notes.txt"
    bad.write_text("not a recording")
    status = analyze_main([str(synthetic_result), str(bad), "--out", str(tmp_path / "o")])
    assert status == 2
    err = capsys.readouterr().err
    assert "notes.txt" in err and "not an esail recording (MCAP) or batch result (NPZ)" in err
    assert not (tmp_path / "o").exists()


def test_detect_format(synthetic_result, synthetic_recording):
    assert detect_format(synthetic_result) == "batch"
    assert detect_format(synthetic_recording) == "recording"
    assert detect_format(synthetic_recording.parent) == "recording"  # a rosbag2-style folder


@pytest.mark.timeout(60)
def test_node_clouds_are_kept_one_per_interval(tmp_path):
    """A service publishing the cloud every period: one kept per 0.1 s."""
    res = write_synthetic_result(tmp_path / "dense.npz", duration_s=2.0, snapshot_every=1)
    rec = tmp_path / "dense.mcap"
    write_recording_from_result(res, rec)
    every = read_recording(rec, cloud_interval_s=0.0)
    assert len(every.snapshots) == 201
    kept = read_recording(rec)  # default: 0.1 s
    assert len(kept.snapshots) == 21
    np.testing.assert_allclose(kept.snapshots.t_s, np.arange(21) * 0.1, atol=1e-9)
    k = kept.snapshots.nearest(1.0)
    np.testing.assert_array_equal(
        kept.snapshots.tether_nodes(k, 2)[0], every.snapshots.tether_nodes(100, 2)[0]
    )
