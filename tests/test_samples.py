"""Sample and pose files: both sample formats, round trips, clear errors."""
import numpy as np
import pytest

from taskpose.errors import InputError
from taskpose.samples import Samples, read_poses, read_samples, write_samples
from taskpose.se3 import phi

HEADER = "tx,ty,tz,rx,ry,rz,y"


def test_csv_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    theta = rng.normal(scale=0.01, size=(50, 6))
    s = Samples(theta, (rng.random(50) < 0.5).astype(np.int8), {"task": "task3", "setup": "sim 1.0"},
                {"attempt": np.arange(50.0), "reason": np.array(["ok"] * 50)})
    write_samples(tmp_path / "s.csv", s)
    again = read_samples(tmp_path / "s.csv")
    np.testing.assert_array_equal(again.theta, theta)
    np.testing.assert_array_equal(again.y, s.y)
    assert again.y.dtype == np.int8 and again.theta.dtype == np.float64
    assert again.meta == {"task": "task3", "setup": "sim 1.0"}
    np.testing.assert_array_equal(again.extra["attempt"], np.arange(50.0))
    assert list(again.extra["reason"]) == ["ok"] * 50


def test_plain_whitespace_format(tmp_path):
    path = tmp_path / "s.txt"
    path.write_text("# from the authors\n0.001 0 0 0 0 0.01 1\n-0.002 0.001 0 0.1 0 0 0\n\n")
    s = read_samples(path)
    np.testing.assert_array_equal(s.theta, [[0.001, 0, 0, 0, 0, 0.01], [-0.002, 0.001, 0, 0.1, 0, 0]])
    np.testing.assert_array_equal(s.y, [1, 0])


def test_sampling_log_keeps_only_valid_rows(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("# task: task1\n" + HEADER + ",attempt,status,reason\n"
                    "0,0,0,0,0,0,1,0,valid,\n"
                    "0.1,0,0,0,0,0,,1,invalid,marker lost\n"
                    "0,0.001,0,0,0,0,0,2,valid,jam\n")
    s = read_samples(path)
    assert len(s) == 2 and list(s.y) == [1, 0]
    np.testing.assert_array_equal(s.extra["attempt"], [0.0, 2.0])
    assert s.meta["task"] == "task1"


@pytest.mark.parametrize("text,match", [
    ("tx,ty,tz,rx,ry,y\n0,0,0,0,0,1\n", r"row 1: field 'rz': missing column"),
    (HEADER + "\n0,0,nan,0,0,0,1\n", r"row 2: field 'tz': not finite"),
    (HEADER + "\n0,0,0,0,inf,0,1\n", r"row 2: field 'ry': not finite"),
    (HEADER + "\n0,0,0,0,0,0,1\n0,0,0,x,0,0,1\n", r"row 3: field 'rx': not a number"),
    (HEADER + "\n0,0,0,0,0,0,2\n", r"row 2: field 'y': label must be 0 or 1"),
    (HEADER + "\n0,0,0,0,0,0\n", r"row 2: expected 7 columns"),
    ("0 0 0 0 0 0 1\n0 0 0 0 0 1\n", r"row 2: expected 7 values"),
    ("0 0 0 0 0 0 0.5\n", r"row 1: field 'y'"),
    ("# only comments\n", "no samples"),
])
def test_bad_sample_files_name_file_row_and_field(tmp_path, text, match):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=match) as err:
        read_samples(path)
    assert str(path) in str(err.value)


def test_missing_file():
    with pytest.raises(InputError, match="not found"):
        read_samples("/nonexistent/s.csv")


def test_poses_as_vectors_rows_of_16_and_blocks_of_4(tmp_path):
    theta = np.array([[0.001, -0.002, 0.003, 0.01, -0.02, 0.03], [0, 0, 0, 0, 0, 3.0]])
    T = phi(theta)
    (tmp_path / "v.txt").write_text("\n".join(" ".join(repr(float(v)) for v in r) for r in theta))
    (tmp_path / "m16.txt").write_text("\n".join(" ".join(repr(float(v)) for v in t.ravel()) for t in T))
    (tmp_path / "m4.txt").write_text("\n\n".join("\n".join(" ".join(repr(float(v)) for v in r) for r in t) for t in T))
    (tmp_path / "h.csv").write_text("id,tx,ty,tz,rx,ry,rz\n" + "\n".join(
        f"{k}," + ",".join(repr(float(v)) for v in r) for k, r in enumerate(theta)))
    for name in ("v.txt", "m16.txt", "m4.txt", "h.csv"):
        np.testing.assert_allclose(read_poses(tmp_path / name), theta, atol=1e-12)


def test_bad_pose_files(tmp_path):
    path = tmp_path / "p.txt"
    path.write_text("1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(InputError, match="row 1: not a rigid"):
        read_poses(path)
    path.write_text("0 0 0 0 0\n")
    with pytest.raises(InputError, match="row 1"):
        read_poses(path)
    path.write_text("0 0 0 0 0 nan\n")
    with pytest.raises(InputError, match="field 'rz'"):
        read_poses(path)
