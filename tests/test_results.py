"""Reading results: every kind of bad row is counted, good rows survive."""
import numpy as np
import pytest

from _evaluation_fakes import bop_row, random_pose
from taskpose.errors import InputError
from taskpose.results import method_name, read_bop_csv, read_matrix_folder, read_results

HEADER = "scene_id,im_id,obj_id,score,R,t,time"


def test_every_defect_kind_is_counted(tmp_path):
    rng = np.random.default_rng(1)
    T = random_pose(rng)
    good = bop_row(1, 0, 1, 0.9, T)
    R = " ".join(f"{v:.9f}" for v in T[:3, :3].ravel())
    t_mm = " ".join(f"{v:.6f}" for v in T[:3, 3] * 1000)
    t_m = " ".join(f"{v:.6f}" for v in T[:3, 3])
    lines = [
        "# written by a test",
        HEADER,
        good,                                   # 3: good
        f"1,1,1,0.8,{R},{t_mm}",                # 4: good, no time column
        f"1,2,1,0.8,{R}",                       # 5: columns (5)
        f"1,2,1,0.8,{R},{t_mm},0.1,extra",      # 6: columns (8)
        f"a,2,1,0.8,{R},{t_mm},0.1",            # 7: id
        f"1,-2,1,0.8,{R},{t_mm},0.1",           # 8: id (negative)
        f"1,2,1,high,{R},{t_mm},0.1",           # 9: number
        f"1,2,1,0.8,{R} 1,{t_mm},0.1",          # 10: number (10 values in R)
        f"1,2,1,nan,{R},{t_mm},0.1",            # 11: nan (score)
        f"1,2,1,0.8,{R},{t_mm.split()[0]} nan {t_mm.split()[2]},0.1",  # 12: nan (t)
        f"1,2,1,0.8,{' '.join(['1'] * 9)},{t_mm},0.1",                # 13: rotation
        f"1,2,1,0.8,{' '.join(str(2 * v) for v in T[:3, :3].ravel())},{t_mm},0.1",  # 14: rotation (scaled)
        f"1,2,1,0.8,{R},{t_m},0.1",             # 15: t_units (metres)
        HEADER,                                 # 16: repeated header, skipped
        "",                                     # blank, skipped
        bop_row(1, 3, 1, 0.7, T),               # 18: good
    ]
    path = tmp_path / "mymethod_tless-test.csv"
    path.write_text("\n".join(lines) + "\n")
    res = read_bop_csv(path)
    assert res.method == "mymethod"
    assert [e.row for e in res.estimates] == [3, 4, 18]
    counts = res.defect_counts()
    assert counts == {"columns": 2, "id": 2, "number": 2, "nan": 2, "rotation": 2, "t_units": 1, "parse": 0}
    by_row = {d.row: d for d in res.defects}
    assert by_row[15].kind == "t_units" and "metres" in by_row[15].message
    assert "score" in by_row[11].message and "ty" in by_row[12].message
    est = res.estimates[0]
    assert np.allclose(est.T_sensor_model, T, atol=1e-6)  # mm in the file, metres inside
    assert est.time_s == 0.5 and res.estimates[1].time_s == -1.0


def test_rounded_rotation_is_accepted_and_made_exact(tmp_path):
    T = random_pose(np.random.default_rng(2))
    R = " ".join(f"{v:.4f}" for v in T[:3, :3].ravel())
    t = " ".join(f"{v:.3f}" for v in T[:3, 3] * 1000)
    path = tmp_path / "m.csv"
    path.write_text(f"{HEADER}\n1,0,1,1,{R},{t},-1\n")
    est = read_bop_csv(path).estimates[0]
    R_read = est.T_sensor_model[:3, :3]
    assert np.allclose(R_read @ R_read.T, np.eye(3), atol=1e-12)
    assert np.allclose(R_read, T[:3, :3], atol=1e-3)


def test_file_level_errors_are_clear(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_results(tmp_path / "none.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(InputError, match="empty"):
        read_bop_csv(tmp_path / "empty.csv")
    (tmp_path / "bad.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(InputError, match="row 1.*BOP header"):
        read_bop_csv(tmp_path / "bad.csv")


def test_method_name():
    assert method_name("gc_taskpose-test.csv") == "gc"
    assert method_name("my_method.csv") == "my_method"
    assert method_name("dir/hg.csv") == "hg"


def test_matrix_folder(tmp_path):
    rng = np.random.default_rng(3)
    T1, T2 = random_pose(rng), random_pose(rng)
    (tmp_path / "ppf" / "000001").mkdir(parents=True)
    np.savetxt(tmp_path / "ppf" / "000001" / "000004.txt", np.vstack([T1, T2]))
    np.savetxt(tmp_path / "ppf" / "1_5_2.txt", T2)
    bad = T1.copy()
    bad[0, 0] = np.nan
    np.savetxt(tmp_path / "ppf" / "1_6_2.txt", bad)
    (tmp_path / "ppf" / "1_7_2.txt").write_text("1 2 3\n")
    mm = T1.copy()
    mm[:3, 3] *= 1000.0  # t in mm where this format wants metres
    np.savetxt(tmp_path / "ppf" / "1_8_2.txt", mm)
    res = read_matrix_folder(tmp_path / "ppf", obj_id=1)
    assert res.method == "ppf"
    keys = sorted((e.scene_id, e.im_id, e.obj_id, e.score) for e in res.estimates)
    assert keys == [(1, 4, 1, 0.5), (1, 4, 1, 1.0), (1, 5, 2, 1.0)]
    assert sorted(d.kind for d in res.defects) == ["columns", "nan", "t_units"]
    best = [e for e in res.estimates if e.im_id == 4 and e.score == 1.0][0]
    assert np.allclose(best.T_sensor_model, T1, atol=1e-9)
    # without obj_id, files whose name gives no object are defects, not crashes
    res2 = read_matrix_folder(tmp_path / "ppf")
    assert sum(d.kind == "id" for d in res2.defects) == 1


def test_matrix_folder_in_the_authors_layout(tmp_path):
    T = random_pose(np.random.default_rng(4))
    (tmp_path / "gc" / "Motor-Cap-2").mkdir(parents=True)
    np.savetxt(tmp_path / "gc" / "Motor-Cap-2" / "0007_pose.txt", T)
    res = read_matrix_folder(tmp_path / "gc")
    assert [(e.scene_id, e.im_id, e.obj_id) for e in res.estimates] == [(3, 7, 3)] and not res.defects
