"""Hand-made hostile inputs (tests/fixtures/hostile/) and concurrency probes, each with the exact error expected.

Issue 18: every reader ends in an InputError naming file, row or field; the
CLI turns it into one line and exit status 2; paths read from a dataset stay
inside it; a second writer of an append-only output is refused.
"""
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import cv2
import numpy as np
import pytest

from taskpose.cli import main
from taskpose.dataset import load_dataset
from taskpose.dataset.authors import read_matrix_txt
from taskpose.dataset.images import read_depth_png
from taskpose.dataset.pcd import read_pcd
from taskpose.dataset.ply import read_ply
from taskpose.errors import InputError, escape_control
from taskpose.estimators.run import run_estimation
from taskpose.results import read_bop_csv, read_done, read_matrix_folder, read_meta
from taskpose.files import OutputLocked
from taskpose.inputs import read_json
from taskpose.samples import read_samples
from taskpose.sampling.log import read_log
from taskpose.success import SuccessModel
from taskpose.tasks import load_task

HOSTILE = Path(__file__).parent / "fixtures" / "hostile"
TINY = Path(__file__).parent / "fixtures" / "bop_tiny"
TESTS = Path(__file__).parent
SRC = TESTS.parent / "src"

PROBES = [
    (read_samples, "samples_latin1.csv", "not UTF-8 text: byte 0xe9 at line 4, column 16 (re-save the file as UTF-8)"),
    (read_samples, "samples_long_field.csv", "row 2: a field is longer than 65536 characters"),
    (read_samples, "samples_escape.csv", "row 2: field 'y': not a number: '\\x1b[2J1'"),
    (read_log, "log_0xff.csv", "not UTF-8 text: byte 0xff at line 4, column 37 (re-save the file as UTF-8)"),
    (load_task, "task_f_max_true.json", "field 'f_max.grasp': expected a number, got true"),
    (load_task, "task_name_escapes.json", "field 'name': task name \"t/../../x\" is not a safe name: use letters, "
                                          "digits, '_', '-' and '.' (not first), at most 128 characters"),
    (load_task, "task_limits_string.json", "field 'limits.tx': expected a list of 2 numbers, got \"abc\""),
    (load_task, "task_grasp_string.json", "field 'T_model_grasp': expected a 4x4 matrix: 4 rows of 4 numbers"),
    (load_task, "task_infinity.json", "field 'tau_t': expected a finite number, got inf"),
    (read_ply, "ply_4e9_vertices.ply", "the header declares 4000000000 vertex entries (at least 48000000000 bytes), "
                                       "but the file has 24 bytes after its header"),
    (read_ply, "ply_bad_count.ply", "row 3: element count must be a non-negative integer, got 'three'"),
    (read_pcd, "pcd_9e12_points.pcd", "field 'POINTS': declares 9000000000000 points of 12 bytes, but only 24 bytes "
                                      "follow the header (truncated?)"),
    (read_matrix_txt, "matrix_latin1.txt",
     "not UTF-8 text: byte 0xe9 at line 4, column 11 (re-save the file as UTF-8)"),
    (lambda p: read_depth_png(p, 0.1), "depth_20000x20000.png",
     "image of 20000 x 20000 pixels is over the cap of 16777216 pixels"),
    (read_json, "scene_gt_deep.json", "JSON nested deeper than 64 levels"),
    (read_bop_csv, "results_latin1.csv", "not UTF-8 text: byte 0xe9 at line 1, column 14 (re-save the file as UTF-8)"),
    (read_bop_csv, "results_long_field_header.csv", "row 1: a field is longer than 65536 characters"),
]


@pytest.mark.parametrize("reader,name,message", PROBES, ids=[p[1] for p in PROBES])
def test_each_probe_file_gets_its_clear_error(reader, name, message):
    with pytest.raises(InputError) as err:
        reader(HOSTILE / name)
    assert str(err.value) == f"{HOSTILE / name}: {message}"


def test_control_characters_are_escaped_in_every_message():
    assert escape_control("a\x1b[31mb\r\n\x00\x9b") == "a\\x1b[31mb\\r\\n\\x00\\x9b"
    err = InputError("bad \x1b[2J value", path="f\x07.csv", field="x\ny")
    assert str(err) == "f\\x07.csv: field 'x\\ny': bad \\x1b[2J value"
    assert err.reason == "bad \x1b[2J value"  # kept as given for programs


# ---------------------------------------------------------------- BOP datasets
@pytest.fixture()
def tiny(tmp_path):
    root = tmp_path / "bop"
    shutil.copytree(TINY, root)
    return root


SCENE = Path("test") / "000001"
DATASET_PROBES = [
    ("models_info_diameter_abc.json", "models/models_info.json", "field '1.diameter': expected a number, got \"abc\""),
    ("models_info_diameter_infinity.json", "models/models_info.json",
     "field '1.diameter': expected a finite number, got inf"),
    ("scene_camera_string_cam_k.json", str(SCENE / "scene_camera.json"),
     "field '0.cam_K': expected a list of 9 numbers, got \"1 0 0 0 1 0 0 0 1\""),
    ("scene_gt_deep.json", str(SCENE / "scene_gt.json"), "JSON nested deeper than 64 levels"),
    ("targets_task_escapes.json", "test_targets_bop19.json",
     "field '[0].task': task name \"../../evil\" is not a safe name: use letters, digits, '_', '-' and '.' "
     "(not first), at most 128 characters"),
]


@pytest.mark.parametrize("probe,target,message", DATASET_PROBES, ids=[p[0] for p in DATASET_PROBES])
def test_dataset_files_are_type_checked_when_opened(tiny, probe, target, message):
    shutil.copy(HOSTILE / probe, tiny / target)
    with pytest.raises(InputError) as err:
        load_dataset(tiny)
    assert str(err.value) == f"{tiny / target}: {message}"


def test_scene_gt_wrong_types(tiny):
    path = tiny / SCENE / "scene_gt.json"
    doc = json.loads(path.read_text())
    doc["0"][0]["cam_t_m2c"] = [0, 0, "far"]
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        load_dataset(tiny)
    assert str(err.value) == f"{path}: field '0[0].cam_t_m2c[2]': expected a number, got \"far\""
    doc["0"] = {"obj_id": 1}
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"field '0': expected a list of instances"):
        load_dataset(tiny)


def test_images_are_checked_against_the_camera_before_decoding(tiny):
    ds = load_dataset(tiny)
    depth = tiny / SCENE / "depth" / "000000.png"
    shutil.copy(HOSTILE / "depth_20000x20000.png", depth)
    with pytest.raises(InputError) as err:
        ds.depth(1, 0)
    assert str(err.value) == f"{depth}: image of 20000 x 20000 pixels is over the cap of 16777216 pixels"
    cv2.imwrite(str(depth), np.ones((10, 12), np.uint16))
    with pytest.raises(InputError) as err:
        ds.depth(1, 0)
    assert str(err.value) == f"{depth}: image is 12 x 10 pixels, the camera's resolution is 40 x 30"
    mask = tiny / SCENE / "mask_visib" / "000000_000000.png"
    cv2.imwrite(str(mask), np.ones((30, 41), np.uint8))
    with pytest.raises(InputError, match="image is 41 x 30 pixels, the camera's resolution is 40 x 30"):
        ds.mask_visib(1, 0, 0)


def _task_file(root, model):
    doc = json.loads((SRC / "taskpose" / "data" / "tasks" / "task1.json").read_text())
    doc["model"] = model
    (root / "tasks").mkdir(exist_ok=True)
    path = root / "tasks" / "task1.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("model,why", [
    ("../../outside.npz", "resolves to {outside}, outside the dataset {root}"),
    ("/etc/passwd", "absolute path \"/etc/passwd\" refused: paths in a dataset are relative to it"),
    ("link.npz", "resolves to {outside}, outside the dataset {root}"),
])
def test_a_task_model_path_must_stay_inside_the_dataset(tiny, model, why):
    outside = (tiny.parent / "outside.npz").resolve()
    outside.write_bytes(b"not yours")
    path = _task_file(tiny, model)
    (tiny / "tasks" / "link.npz").symlink_to(outside)
    with pytest.raises(InputError) as err:
        load_dataset(tiny).tasks()
    shown = f'"{model}"'
    message = why.format(outside=outside, root=tiny.resolve())
    if "resolves" in why:
        message = f"{shown} {message}"
    assert str(err.value) == f"{path}: field 'model': {message}"


def test_a_model_inside_the_dataset_is_accepted(tiny):
    _task_file(tiny, "../models/task1.npz")
    assert load_dataset(tiny).tasks()["task1"].model == "../models/task1.npz"


# ---------------------------------------------------------------- model files
def _model(tmp_path):
    rng = np.random.default_rng(0)
    theta = rng.uniform(-0.01, 0.01, (40, 6))
    model = SuccessModel(bandwidth=0.005, limits=np.tile([-0.01, 0.01], (6, 1)), neighbors="exact")
    path = tmp_path / "m.npz"
    model.fit(theta, (theta[:, 0] > 0).astype(int)).save(path)
    return path


def test_model_members_outside_the_format_are_refused_unread(tmp_path):
    path = _model(tmp_path)
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    np.savez(path, **arrays, extra=np.zeros(10))
    with pytest.raises(InputError) as err:
        SuccessModel.load(path)
    assert str(err.value) == (f"{path}: field 'extra.npy': not a taskpose model file: 1 member(s) outside its "
                              "format, not read: extra.npy")
    np.savez(path, **{**arrays, "theta": arrays["theta"].astype(np.complex128)})
    with pytest.raises(InputError) as err:
        SuccessModel.load(path)
    assert str(err.value) == (f"{path}: field 'theta': expected Nx6 of kind 'f', the header says <c16 (40, 6)")


# ---------------------------------------------------------------- the CLI's one error path
def test_cli_prints_one_line_and_exits_2(capsys):
    assert main(["fit", str(HOSTILE / "samples_latin1.csv"), "-o", "/tmp/never.npz"]) == 2
    err = capsys.readouterr().err
    assert err == (f"taskpose fit: error: {HOSTILE / 'samples_latin1.csv'}: not UTF-8 text: byte 0xe9 at line 4, "
                   "column 16 (re-save the file as UTF-8)\n")


def test_cli_never_echoes_raw_control_bytes(capsys):
    assert main(["fit", str(HOSTILE / "samples_escape.csv"), "-o", "/tmp/never.npz"]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "'\\x1b[2J1'" in err and err.count("\n") == 1


def test_cli_debug_adds_the_traceback(capsys):
    assert main(["--debug", "fit", str(HOSTILE / "samples_latin1.csv"), "-o", "/tmp/never.npz"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):") and "taskpose.errors.InputError" in err
    assert err.splitlines()[-1].startswith("taskpose fit: error: ")


@pytest.fixture()
def samples_file(tmp_path):
    rng = np.random.default_rng(1)
    theta = rng.uniform(-0.001, 0.001, (30, 6))
    rows = "".join(",".join(repr(float(v)) for v in t) + f",{int(t[0] > 0)}\n" for t in theta)
    path = tmp_path / "s.csv"
    path.write_text("tx,ty,tz,rx,ry,rz,y\n" + rows)
    return path


@pytest.mark.parametrize("kind", ["directory", "under_a_file"])
def test_unwritable_outputs_are_one_line(tmp_path, samples_file, capsys, kind):
    if kind == "directory":
        out = tmp_path / "adir"
        out.mkdir()
        expected = f"taskpose fit: error: {out}: Is a directory\n"
    else:
        (tmp_path / "afile").write_text("")
        out = tmp_path / "afile" / "m.npz"
        expected = f"taskpose fit: error: {tmp_path / 'afile'}: File exists\n"
    assert main(["fit", str(samples_file), "-o", str(out), "--bandwidth", "0.0005"]) == 2
    assert capsys.readouterr().err.endswith(expected)


def test_unreachable_scheduler_is_one_line(tiny, monkeypatch, capsys):
    import dask.distributed  # the module taskpose.parallel takes Client from; patched there, and restored

    def refuse(*args, **kwargs):
        raise OSError("Timed out trying to connect to tcp://127.0.0.1:1 after 30 s")

    monkeypatch.setattr(dask.distributed, "Client", refuse)
    code = main(["estimate", "--dataset", str(tiny), "--method", "gc", "-o", str(tiny / "r.csv"),
                 "--scheduler", "tcp://127.0.0.1:1"])
    assert code == 2
    assert capsys.readouterr().err == ("taskpose estimate: error: cannot reach the Dask scheduler at "
                                       "tcp://127.0.0.1:1: Timed out trying to connect to tcp://127.0.0.1:1 "
                                       "after 30 s\n")


def test_memory_error_is_one_line(monkeypatch, capsys, samples_file):
    import taskpose.samples

    def exhausted(path):
        raise MemoryError

    monkeypatch.setattr(taskpose.samples, "read_samples", exhausted)
    assert main(["fit", str(samples_file), "-o", "/tmp/never.npz"]) == 2
    assert capsys.readouterr().err == ("taskpose fit: error: out of memory: an input declares more data than this "
                                       "machine can hold\n")


# ---------------------------------------------------------------- fit and the task's limits
def test_fit_refuses_samples_outside_the_task_limits(tmp_path, capsys):
    path = HOSTILE / "samples_outside.csv"
    assert main(["fit", str(path), "--task", "task1", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err.splitlines()[-1]
    lim = load_task("task1").limits[0]
    assert err == (f"taskpose fit: error: {path}: field 'tx': 2 of 8 samples lie outside the task's sampling "
                   f"limits; the worst, sample 6 (from 0), has tx = 1e+300 for limits [{lim[0]:.6g}, {lim[1]:.6g}] "
                   "(are these samples of another task?); drop_outside=True drops them")
    samples = read_samples(path)
    with pytest.warns(UserWarning, match="dropped 2 of 8 samples outside the task's limits"):
        model = SuccessModel(bandwidth=0.001, limits=load_task("task1").limits).fit(
            samples.theta, samples.y, drop_outside=True)
    assert model.theta_.shape == (6, 6) and model.fit_info_["dropped_outside"] == 2


# ---------------------------------------------------------------- results headers and resume
def test_results_record_method_params_and_dataset_and_resume_refuses_another(tiny):
    out = tiny / "gc.csv"
    run_estimation(tiny, "_hostile_plugins:Identity", out, workers=1, params={"k": 1})
    meta = read_meta(out)
    assert meta["method"] == "_hostile_plugins:Identity" and meta["params"] == '{"k": 1}'
    assert len(meta["dataset"]) == 64
    with pytest.raises(InputError) as err:
        run_estimation(tiny, "hg", out, workers=1)
    assert str(err.value) == (
        f"{out}: field 'method': holds the results of method '_hostile_plugins:Identity' with params {{\"k\": 1}} "
        f"on dataset {meta['dataset'][:12]}; this run is method 'hg' with params {{}} on dataset "
        f"{meta['dataset'][:12]} (they differ in method): give another output file")
    with pytest.raises(InputError, match="they differ in params"):
        run_estimation(tiny, "_hostile_plugins:Identity", out, workers=1, params={"k": 2})
    s = run_estimation(tiny, "_hostile_plugins:Identity", out, workers=1, params={"k": 1})
    assert (s.estimated, s.skipped) == (0, 2)


def test_a_header_less_results_file_resumes_with_a_warning(tiny):
    out = tiny / "old.csv"
    out.write_text("scene_id,im_id,obj_id,score,R,t,time\n1,0,1,0.5,1 0 0 0 1 0 0 0 1,0 0 500,0.1\n")
    with pytest.warns(UserWarning, match="no method, parameters or dataset recorded"):
        s = run_estimation(tiny, "_hostile_plugins:Identity", out, workers=1)
    assert (s.estimated, s.skipped) == (1, 1)


def test_results_headers_are_skipped_by_the_bop_reader(tiny):
    from taskpose.results import read_bop_csv

    out = tiny / "r.csv"
    run_estimation(tiny, "_hostile_plugins:Identity", out, workers=1, params={"name": 'a,"b",'})
    assert len(read_bop_csv(out).estimates) == 2 and read_meta(out)["params"] == '{"name": "a,\\"b\\"\\u002c"}'


# ---------------------------------------------------------------- two writers
def _env(tmp_path):
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(TESTS)]), "TASKPOSE_PROBE_DIR": str(tmp_path)}


def _wait_for(path, proc, seconds=60):
    import time

    deadline = time.monotonic() + seconds
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the first writer never started"
        time.sleep(0.05)


def test_two_estimate_runs_on_one_results_file(tiny, tmp_path):
    out = tiny / "r.csv"
    run = textwrap.dedent(f"""
        import sys
        from taskpose.cli import main
        sys.exit(main(["estimate", "--dataset", {str(tiny)!r}, "--method", "_hostile_plugins:Blocking",
                       "-o", {str(out)!r}, "--workers", "1"]))
    """)
    first = subprocess.Popen([sys.executable, "-c", run], env=_env(tmp_path), stderr=subprocess.PIPE, text=True)
    try:
        _wait_for(tmp_path / "started", first)
        second = subprocess.run([sys.executable, "-c", run], env=_env(tmp_path), stderr=subprocess.PIPE, text=True,
                                timeout=120)
    finally:
        (tmp_path / "release").touch()
        first_err = first.communicate(timeout=120)[1]
    assert first.returncode == 0, first_err
    assert second.returncode == 2
    assert second.stderr == (f"taskpose estimate: error: {out}: another taskpose process (pid {first.pid}) is "
                             "writing it; wait for it to finish or stop it\n")
    rows = [ln for ln in out.read_text().splitlines() if ln[:1].isdigit()]
    assert len(rows) == 2 and len({tuple(r.split(",")[:3]) for r in rows}) == 2
    assert read_done(out) == {(1, 0, 1), (1, 1, 1)}


def test_two_writers_on_one_sample_log(tmp_path):
    from taskpose.sampling.log import open_log
    from taskpose.sampling.procedure import Attempt

    log_path = tmp_path / "log.csv"
    meta = {"format": "taskpose-sample-log 1", "task": "task1", "sampling_sha256": "abc", "setup": "fake",
            "setup_version": "1", "seed": "0", "design": "uniform", "T_marker_grasp": " ".join(["1.0"] * 16)}
    writer = textwrap.dedent(f"""
        import math, os, sys, time
        from pathlib import Path
        import numpy as np
        from taskpose.sampling.log import open_log
        from taskpose.sampling.procedure import Attempt
        meta = {meta!r}
        with open_log({str(log_path)!r}, meta, resume=Path({str(log_path)!r}).exists()) as log:
            (Path({str(tmp_path)!r}) / "started").touch()
            for k in range(log.next_index, log.next_index + 20):
                log.append(Attempt(index=k, seed=k, theta=np.zeros(6), status="valid", y=k % 2, reason="",
                                   forces={{}}, err_t=0.0, err_r=0.0, diag=""))
                time.sleep(0.05)
    """)
    first = subprocess.Popen([sys.executable, "-c", writer], env=_env(tmp_path), stderr=subprocess.PIPE, text=True)
    _wait_for(tmp_path / "started", first)
    with pytest.raises(OutputLocked) as err:
        open_log(log_path, meta, resume=True)
    assert str(err.value) == (f"{log_path}: another taskpose process (pid {first.pid}) is writing it; wait for it "
                              "to finish or stop it")
    assert first.wait(timeout=120) == 0, first.communicate()
    with open_log(log_path, meta, resume=True) as log:  # the lock is released with the first writer
        log.append(Attempt(index=20, seed=20, theta=np.zeros(6), status="valid", y=1, reason="", forces={},
                           err_t=0.0, err_r=0.0, diag=""))
    attempts = [a.index for a in read_log(log_path).attempts]
    assert attempts == list(range(21))


# ---------------------------------------------------------------- fpfh reproducibility
FPFH_RUN = textwrap.dedent("""
    import sys
    import numpy as np
    from estimator_synth import model_cloud, random_pose, render_scene
    from taskpose.estimators import get_estimator
    model, mesh = model_cloud("motor_cap_1", spacing=0.002)
    est = get_estimator("fpfh", seed=3).fit(model, diameter=0.08)
    rng = np.random.default_rng(51)
    scene, _ = render_scene(mesh, random_pose(rng, upright=True), rng)
    for _ in range(int(sys.argv[1])):
        print(np.asarray(est.estimate(scene).T_sensor_model).tobytes().hex())
""")


def test_fpfh_gives_the_same_pose_for_a_seed_in_one_process_and_across_processes(tmp_path):
    """Bit for bit, whatever OpenMP's thread count (the estimator runs Open3D on one thread)."""
    runs = []
    for threads, repeats in (("2", 3), ("2", 1), ("1", 1)):
        env = {**_env(tmp_path), "OMP_NUM_THREADS": threads}
        runs += subprocess.run([sys.executable, "-c", FPFH_RUN, str(repeats)], env=env, capture_output=True,
                               text=True, timeout=300, check=True).stdout.split()
    assert len(runs) == 5 and len(set(runs)) == 1


def test_pose_files_mixing_widths_name_the_first_odd_row(tmp_path):
    """Found by the fuzzer: rows of 6 then rows of 4 values ended in StopIteration."""
    from taskpose.samples import read_poses

    path = tmp_path / "p.txt"
    path.write_text("1 0 1 0 0 0\n0 1 0 0\n0 0 1 0.5\n0 0 0 1\n1 0 0 0\n")
    with pytest.raises(InputError) as err:
        read_poses(path)
    assert str(err.value) == (f"{path}: row 2: each row needs 6 values (a pose 6-vector), 16 (a 4x4 matrix) or 4 "
                              "(a matrix row); widths found: [4, 6]")


# ------------------------------------------------------------------ evaluation's results, feature caches, build state
def test_an_over_long_results_field_is_a_row_defect_and_the_other_rows_are_read():
    res = read_bop_csv(HOSTILE / "results_long_field_row.csv")
    assert [e.row for e in res.estimates] == [2, 4]
    assert [(d.row, d.kind, d.message) for d in res.defects] == [
        (3, "parse", "a field is longer than 65536 characters")]


def test_a_matrix_folder_with_a_latin1_file_is_refused_naming_it(tmp_path):
    folder = tmp_path / "m"
    folder.mkdir()
    (folder / "1_0_1.txt").write_bytes("# caf\xe9\n1 0 0 0\n0 1 0 0\n0 0 1 0.5\n0 0 0 1\n".encode("latin-1"))
    with pytest.raises(InputError) as err:
        read_matrix_folder(folder)
    assert str(err.value) == (f"{folder / '1_0_1.txt'}: not UTF-8 text: byte 0xe9 at line 1, column 6 "
                              "(re-save the file as UTF-8)")


def test_a_latin1_failures_sidecar_is_an_input_error(tmp_path):
    from taskpose.evaluation.benchmark import estimator_failures

    (tmp_path / "m.csv").write_text("scene_id,im_id,obj_id,score,R,t,time\n")
    (tmp_path / "m.failures.csv").write_bytes(
        "scene_id,im_id,obj_id,reason,time\n1,0,1,caf\xe9,0.1\n".encode("latin-1"))
    with pytest.raises(InputError, match="not UTF-8 text: byte 0xe9 at line 2"):
        estimator_failures(tmp_path / "m.csv")
    (tmp_path / "m.failures.csv").write_text("scene_id,im_id,obj_id,reason,time\n1,0,1," + "x" * 70000 + ",0.1\n")
    with pytest.raises(InputError, match="row 2: a field is longer than 65536 characters"):
        estimator_failures(tmp_path / "m.csv")


def _features(path, **override):
    arrays = {"version": np.int64(1), "keypoints": np.zeros((2, 3)), "normals": np.zeros((2, 3)),
              "descriptors": np.zeros((2, 352), np.float32), "lrf": np.zeros((2, 3, 3)), "radius": np.float64(0.01),
              "voxel": np.float64(0.0), "keypoint_voxel": np.float64(0.004), **override}
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})
    return path


@pytest.mark.parametrize("override,message", [
    ({"extra": np.zeros(10)}, "field 'extra.npy': not a taskpose feature cache: 1 member(s) outside its format, "
                              "not read: extra.npy"),
    ({"lrf": None}, "field 'lrf': missing array; not a taskpose feature cache"),
    ({"keypoints": np.array([object(), object()])}, "field 'keypoints': expected Nx3 of kind 'f', the header says |O"),
    ({"descriptors": np.zeros((2, 3), "U4")}, "field 'descriptors': expected NxN of kind 'f'"),
    ({"radius": np.float64(np.inf)}, "field 'radius': expected a positive number, got inf"),
    ({"normals": np.zeros((3, 3))}, "field 'normals': expected shape (2, 3), got (3, 3)"),
])
def test_a_bad_feature_cache_is_an_input_error_before_its_data_is_read(tmp_path, override, message):
    from taskpose.features.pipeline import load_features

    path = _features(tmp_path / "f.npz", **override)
    with pytest.raises(InputError) as err:
        load_features(path)
    assert str(err.value).startswith(f"{path}: {message}")


def test_a_feature_cache_declaring_a_huge_array_is_refused_from_its_header(tmp_path):
    import zipfile

    from taskpose.features.pipeline import load_features

    path = _features(tmp_path / "f.npz")
    # rewrite the keypoints member's header to declare 10^9 rows (24 GB) over the same 48 bytes of data
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    members["keypoints.npy"] = members["keypoints.npy"].replace(b"(2, 3)", b"(1000000000, 3)")
    with zipfile.ZipFile(path, "w") as zf:
        for n, data in members.items():
            zf.writestr(n, data)
    with pytest.raises(InputError) as err:
        load_features(path)
    assert "field 'keypoints': unreadable array: header declares (1000000000, 3)" in str(err.value)


def test_the_build_state_files_are_type_checked(tmp_path):
    from taskpose.dataset import build

    log = tmp_path / "records.jsonl"
    log.write_text('{"scene_id": 1, "im_id": 0, "gt": []}\n{"scene_id": 1, "im_{"scene_id": 1, "im_id": 1, '
                   '"gt": []}\n{"scene_id": 1, "im_id": 2, "gt": []}\n{"scene_id": 1, "im_id"')
    assert sorted(build._read_records(log)) == [(1, 0), (1, 2)]  # the torn lines are skipped
    log.write_text('{"scene_id": 1, "im_id": 0, "gt": []}\n{"scene_id": "1", "im_id": 0, "gt": []}\n')
    with pytest.raises(InputError) as err:
        build._read_records(log)
    assert str(err.value) == f"{log}: row 2: not an image record (expected scene_id, im_id and gt)"
    log.write_bytes(b'{"scene_id": 1, "im_id": 0, "gt": ["\xff"]}\n')
    with pytest.raises(InputError, match="not UTF-8 text: byte 0xff at line 1"):
        build._read_records(log)
    info = tmp_path / "dataset_info.json"
    info.write_text("[1, 2]")
    with pytest.raises(InputError, match=r"expected a JSON object \(dataset info\)"):
        build._read_state(info, "dataset info")
    info.write_text("[" * 100 + "]" * 100)
    with pytest.raises(InputError, match="JSON nested deeper than 64 levels"):
        build._read_state(info, "dataset info")
    sym = tmp_path / "symmetries_000001.json"
    sym.write_text('[["a"]]')
    with pytest.raises(InputError, match="expected a list of 4x4 matrices of numbers"):
        build._read_symmetries(sym)
    sym.write_text("[[1, 2, 3]]")
    with pytest.raises(InputError, match="got shape"):
        build._read_symmetries(sym)
    sym.write_text(json.dumps([np.eye(4).tolist()]))
    assert build._read_symmetries(sym).shape == (1, 4, 4)


def test_a_task_models_metadata_is_read_bounded_and_checked(tmp_path):
    from taskpose.dataset import build

    path = tmp_path / "m.npz"
    np.savez(path, theta=np.zeros((2, 6)), metadata=np.array(json.dumps({"provisional": True})))
    assert build._model_is_provisional(path) is True
    np.savez(path, theta=np.zeros((2, 6)))
    assert build._model_is_provisional(path) is False
    np.savez(path, metadata=np.array("[[["))
    with pytest.raises(InputError, match="malformed JSON"):
        build._model_is_provisional(path)
    np.savez(path, metadata=np.zeros(3))
    with pytest.raises(InputError, match="field 'metadata': expected a scalar of kind 'U'"):
        build._model_is_provisional(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a readable task model"):
        build._model_is_provisional(path)


def test_report_refuses_a_summary_that_is_not_utf8_or_too_deep(tmp_path):
    from taskpose.evaluation.report import render_report

    (tmp_path / "summary.json").write_bytes(b'{"format": "taskpose-evaluation", "x": "\xff"}')
    with pytest.raises(InputError, match="not UTF-8 text: byte 0xff"):
        render_report(tmp_path)
    (tmp_path / "summary.json").write_text("[" * 100 + "]" * 100)
    with pytest.raises(InputError, match="JSON nested deeper than 64 levels"):
        render_report(tmp_path)
