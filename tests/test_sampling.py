import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from taskpose import se3
from taskpose.cli import main
from taskpose.errors import InputError
from taskpose.parallel import item_rng, item_seed
from taskpose.sampling.log import COLUMNS, read_log
from taskpose.sampling.procedure import (TEACH_INDEX, attempt, grasp_command, install_errors, sample_displacement,
                                         teach_marker_grasp)
from taskpose.sampling.runner import SamplingError, collect_samples
from taskpose.sampling.scripted import ScriptedSetup
from taskpose.setups import Setup
from taskpose.tasks import load_task

TASK1 = load_task("task1")

# word of the script -> (status, y, reason) the procedure must record
EXPECTED = {
    "success": ("valid", 1, ""),
    "marker_not_seen": ("invalid", 0, "marker_not_seen"),
    "fault": ("invalid", 0, "fault:nan_state"),
    "force:grasp": ("valid", 0, "force_over_limit:grasp"),
    "force:carry": ("valid", 0, "force_over_limit:carry"),
    "force:install": ("valid", 0, "force_over_limit:install"),
    "collision": ("valid", 0, "collision:grasp"),
    "marker_on_table": ("valid", 0, "marker_on_table"),
    "dropped": ("valid", 0, "dropped"),
    "pose_off": ("valid", 0, "pose_off"),
    "marker_lost": ("valid", 0, "marker_lost"),
}


def test_scripted_setup_follows_the_protocol():
    assert isinstance(ScriptedSetup(TASK1), Setup)


def test_every_outcome_gets_its_reason_and_invalid_ones_are_not_counted(tmp_path):
    words = list(EXPECTED)
    n_valid = sum(EXPECTED[w][0] == "valid" for w in words)
    log = collect_samples(TASK1, n_valid, tmp_path / "s.csv", setup="scripted",
                          setup_options={"script": tuple(words)}, progress=False)
    assert len(log.attempts) == len(words) and log.n_valid == n_valid
    for word, a in zip(words, log.attempts):
        assert (a.status, a.y, a.reason) == EXPECTED[word], word
    again = read_log(tmp_path / "s.csv")
    assert [(a.status, a.y, a.reason) for a in again.attempts] == [EXPECTED[w] for w in words]
    # forces are recorded for the stages reached only
    by_reason = {a.reason: a for a in again.attempts}
    assert np.isnan(by_reason["force_over_limit:grasp"].forces["carry"])
    assert by_reason["force_over_limit:grasp"].forces["grasp"] > TASK1.f_max["grasp"]
    assert np.isfinite(by_reason[""].err_t) and by_reason[""].err_t <= TASK1.tau_t


def test_container_task_reasons(tmp_path):
    task4 = load_task("task4")
    log = collect_samples(task4, 3, tmp_path / "s.csv", setup="scripted",
                          setup_options={"script": ("success", "not_in_container", "marker_lost")}, progress=False)
    assert [(a.y, a.reason) for a in log.attempts] == [(1, ""), (0, "not_in_container"), (0, "marker_lost")]


def test_transform_chain_closes_without_noise():
    setup = ScriptedSetup(TASK1)
    T_marker_grasp = teach_marker_grasp(setup, item_rng(3, TEACH_INDEX))
    # hand guiding measured the true offset: inv(T_part_marker) T_model_grasp
    np.testing.assert_allclose(T_marker_grasp, se3.invert(setup.T_part_marker) @ TASK1.T_model_grasp, atol=1e-12)
    rng = np.random.default_rng(0)
    for index in range(20):
        theta = sample_displacement(TASK1.limits, rng) * 10  # well beyond the limits too
        a = attempt(setup, T_marker_grasp, 3, index, theta=theta)
        np.testing.assert_allclose(setup.attempt_state["theta_true"], theta, atol=1e-9)
        assert a.seed == item_seed(3, index)


def test_grasp_command_is_the_paper_chain():
    rng = np.random.default_rng(1)
    Ts = [se3.phi(np.r_[rng.normal(0, 0.2, 3), rng.normal(0, 1, 3)]) for _ in range(4)]
    theta = np.r_[0.001, -0.002, 0.003, 0.01, -0.02, 0.03]
    expected = Ts[0] @ Ts[1] @ Ts[2] @ Ts[3] @ se3.phi(theta)
    np.testing.assert_allclose(grasp_command(*Ts, theta), expected, atol=1e-12)


def test_install_errors_are_eq_verif():
    goal = se3.phi([0.1, 0.2, 0.3, 0.1, 0.0, 0.0])
    measured = goal @ se3.phi([0.0003, 0.0004, 0.0, 0.0, 0.0, 0.02])
    err_t, err_r = install_errors(goal, measured)
    R_rel = measured[:3, :3] @ goal[:3, :3].T
    assert err_r == pytest.approx(np.arccos((np.trace(R_rel) - 1) / 2), abs=1e-9)
    assert err_t == pytest.approx(np.linalg.norm(measured[:3, 3] - goal[:3, 3]), abs=1e-12)


def test_samples_stay_within_limits_and_follow_p(tmp_path):
    log = collect_samples(TASK1, 400, tmp_path / "s.csv", setup="scripted", progress=False)
    theta = np.array([a.theta for a in log.attempts])
    assert (theta >= TASK1.limits[:, 0]).all() and (theta <= TASK1.limits[:, 1]).all()
    # the scripted p is a bump: successes lie nearer the canonical grasp than failures
    y = np.array([a.y for a in log.attempts])
    u = np.abs(theta / np.where(theta > 0, TASK1.limits[:, 1], -TASK1.limits[:, 0])).max(axis=1)
    assert 0 < y.sum() < len(y) and u[y == 1].mean() < u[y == 0].mean()



def test_centred_design_is_half_uniform_half_truncated_normal():
    from scipy import stats

    from taskpose.sampling.procedure import CENTRED_SHARE, CENTRED_SIGMA

    rng = np.random.default_rng(3)
    theta = np.array([sample_displacement(TASK1.limits, rng, "centred") for _ in range(20000)])
    lo, hi = TASK1.limits[:, 0], TASK1.limits[:, 1]
    assert (theta >= lo).all() and (theta <= hi).all()
    for k in range(6):  # per axis, the mixture's CDF by scipy (independent of the inverse-CDF draw)
        sigma = CENTRED_SIGMA * (hi[k] - lo[k]) / 2
        normal = stats.truncnorm(lo[k] / sigma, hi[k] / sigma, scale=sigma)
        uniform = stats.uniform(lo[k], hi[k] - lo[k])

        def cdf(x, normal=normal, uniform=uniform):
            return CENTRED_SHARE * normal.cdf(x) + (1 - CENTRED_SHARE) * uniform.cdf(x)

        assert stats.kstest(theta[:, k], cdf).pvalue > 1e-3
        assert stats.kstest(theta[:, k], uniform.cdf).pvalue < 1e-6  # and it is not uniform
    with pytest.raises(ValueError, match="design"):
        sample_displacement(TASK1.limits, rng, "gaussian")


def test_the_log_records_its_design_and_the_design_moves_only_theta(tmp_path):
    a = collect_samples(TASK1, 30, tmp_path / "a.csv", setup="scripted", seed=2, design="uniform", progress=False)
    b = collect_samples(TASK1, 30, tmp_path / "b.csv", setup="scripted", seed=2, design="centred", progress=False)
    assert read_log(tmp_path / "a.csv").meta["design"] == "uniform"
    assert read_log(tmp_path / "b.csv").meta["design"] == "centred"
    ta, tb = (np.array([x.theta for x in log.attempts]) for log in (a, b))
    # the uniform design is the attempt's own stream; the centred one comes from a stream of its own
    np.testing.assert_array_equal(ta[0], sample_displacement(TASK1.limits, item_rng(2, 0)))
    assert not np.allclose(ta, tb)
    # closer to the canonical grasp on average (half-widths)
    half = (TASK1.limits[:, 1] - TASK1.limits[:, 0]) / 2
    assert np.abs(tb / half).mean() < np.abs(ta / half).mean()

class NanKinematics(ScriptedSetup):
    def forward_kinematics(self):
        T = super().forward_kinematics()
        if self._rng.random() < 0.5:
            T[0, 3] = np.nan
        return T


def test_a_faulting_cell_gives_invalid_attempts_and_the_run_goes_on(tmp_path, monkeypatch):
    import taskpose.sampling.runner as runner

    monkeypatch.setattr(runner, "make_setup", lambda task, kind, **kw: NanKinematics(task))
    log = collect_samples(TASK1, 20, tmp_path / "s.csv", setup="scripted", progress=False)
    invalid = [a for a in log.attempts if not a.valid]
    assert log.n_valid == 20 and invalid and {a.reason for a in invalid} == {"fault:non_finite_fk"}


def test_a_cell_that_never_sees_the_marker_stops_with_an_error(tmp_path):
    with pytest.raises(SamplingError, match="invalid"):
        collect_samples(TASK1, 5, tmp_path / "s.csv", setup="scripted",
                        setup_options={"script": ("marker_not_seen",)}, progress=False)


class Boom(Exception):
    pass


def _explode_at_attempt_30(rng, calls=[0]):
    calls[0] += 1
    if calls[0] == 32:  # the first reset is the teaching one
        raise Boom()
    return "success" if rng.random() < 0.5 else "pose_off"


def _coin(rng):
    return "success" if rng.random() < 0.5 else "pose_off"


def test_resume_after_a_crash_mid_run_loses_and_duplicates_nothing(tmp_path):
    ref = collect_samples(TASK1, 60, tmp_path / "ref.csv", setup="scripted", setup_options={"script": _coin},
                          progress=False)
    path = tmp_path / "s.csv"
    with pytest.raises(Boom):
        collect_samples(TASK1, 60, path, setup="scripted", setup_options={"script": _explode_at_attempt_30},
                        progress=False)
    assert len(read_log(path).attempts) == 30
    # a torn half row, as a kill in the middle of a write leaves it
    with open(path, "a") as fh:
        fh.write("0.001,0.0002,0.003,0.")
    assert read_log(path).torn
    collect_samples(TASK1, 60, path, setup="scripted", setup_options={"script": _coin}, resume=True,
                    progress=False)
    assert path.read_text() == (tmp_path / "ref.csv").read_text()
    assert [a.index for a in read_log(path).attempts] == list(range(len(ref.attempts)))


def _cli_env():
    env = dict(os.environ, TASKPOSE_PROGRESS="0")
    return env


def test_kill_and_resume_via_the_command(tmp_path):
    path = tmp_path / "s.csv"
    cmd = [sys.executable, "-m", "taskpose", "sample", "--task", "task2", "-n", "1000000", "-o", str(path),
           "--setup", "scripted", "--workers", "1", "--seed", "7"]
    proc = subprocess.Popen(cmd, env=_cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 60
    while time.time() < deadline:
        if path.exists() and len(path.read_bytes().splitlines()) > 300:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = read_log(path)
    assert len(done.attempts) > 200
    n = done.n_valid + 100
    assert main(["sample", "--task", "task2", "-n", str(n), "-o", str(path), "--setup", "scripted",
                 "--workers", "1", "--seed", "7", "--resume"]) == 0
    ref = tmp_path / "ref.csv"
    assert main(["sample", "--task", "task2", "-n", str(n), "-o", str(ref), "--setup", "scripted",
                 "--workers", "1", "--seed", "7"]) == 0
    assert path.read_text() == ref.read_text()


def test_same_seed_same_log_with_one_and_two_workers(tmp_path):
    a = collect_samples(TASK1, 40, tmp_path / "a.csv", setup="scripted", seed=5, workers=1, progress=False)
    b = collect_samples(TASK1, 40, tmp_path / "b.csv", setup="scripted", seed=5, workers=2, progress=False)
    assert (tmp_path / "a.csv").read_text() == (tmp_path / "b.csv").read_text()
    c = collect_samples(TASK1, 40, tmp_path / "c.csv", setup="scripted", seed=6, workers=1, progress=False)
    assert [x.theta.tolist() for x in c.attempts] != [x.theta.tolist() for x in a.attempts]
    assert len(b.attempts) == len(a.attempts)


def test_log_header_and_metadata(tmp_path):
    collect_samples(TASK1, 3, tmp_path / "s.csv", setup="scripted", seed=11, progress=False)
    contents = read_log(tmp_path / "s.csv")
    assert contents.meta["task"] == "task1" and contents.meta["task_sha256"] == TASK1.sha256
    assert contents.meta["seed"] == "11" and contents.meta["setup"] == "scripted"
    assert se3.is_rigid(contents.T_marker_grasp())
    header = [line for line in (tmp_path / "s.csv").read_text().splitlines() if not line.startswith("#")][0]
    assert tuple(header.split(",")) == COLUMNS


def test_samples_reader_takes_the_valid_rows(tmp_path):
    import taskpose.samples as samples_mod  # an ImportError here is a failure, not a skip
    log = collect_samples(TASK1, 10, tmp_path / "s.csv", setup="scripted", progress=False,
                          setup_options={"script": ("success", "marker_not_seen", "pose_off")})
    s = samples_mod.read_samples(tmp_path / "s.csv")
    valid = [a for a in log.attempts if a.valid]
    np.testing.assert_array_equal(s.theta, np.array([a.theta for a in valid]))
    np.testing.assert_array_equal(s.y, [a.y for a in valid])


@pytest.mark.parametrize("other,field", [({"task": "task2"}, "task"), ({"seed": "8"}, "seed"),
                                         ({"design": "uniform"}, "design")])
def test_resume_with_another_log_is_a_clear_error(tmp_path, capsys, other, field):
    path = tmp_path / "s.csv"
    assert main(["sample", "--task", "task1", "-n", "5", "-o", str(path), "--setup", "scripted",
                 "--workers", "1", "--seed", "7"]) == 0
    args = {"task": "task1", "seed": "7", "design": "centred", **other}
    assert main(["sample", "--task", args["task"], "-n", "9", "-o", str(path), "--setup", "scripted",
                 "--workers", "1", "--seed", args["seed"], "--design", args["design"], "--resume"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and f"field '{field}'" in err


def test_the_open_log_counts_what_the_file_holds(tmp_path):
    path = tmp_path / "s.csv"
    collect_samples(TASK1, 5, path, setup="scripted", progress=False, setup_options={"script": _coin})
    log = collect_samples(TASK1, 12, path, setup="scripted", progress=False, setup_options={"script": _coin},
                          resume=True)
    on_file = read_log(path).attempts
    assert log.next_index == len(on_file) and log.n_valid == sum(a.valid for a in on_file) == 12
    assert log.n_success == sum(a.y for a in on_file if a.valid)
    assert [a.index for a in log.attempts] == list(range(len(on_file)))


def test_resume_compares_what_attempts_depend_on_not_notes_or_symmetries(tmp_path):
    """A symmetry or a note added to a task keeps its logs resumable; other limits do not."""
    import dataclasses

    path = tmp_path / "s.csv"
    collect_samples(TASK1, 4, path, setup="scripted", progress=False)
    half_turn = np.diag([-1.0, 1.0, -1.0, 1.0])[None]
    annotated = dataclasses.replace(TASK1, notes="re-measured", symmetries=half_turn)
    assert annotated.sha256 != TASK1.sha256 and annotated.sampling_sha256 == TASK1.sampling_sha256
    log = collect_samples(annotated, 6, path, setup="scripted", progress=False, resume=True)
    assert [a.index for a in log.attempts] == list(range(6))
    narrower = dataclasses.replace(TASK1, limits=TASK1.limits * 0.5)
    with pytest.raises(InputError, match="sampling_sha256") as err:
        collect_samples(narrower, 8, path, setup="scripted", progress=False, resume=True)
    assert err.value.field == "sampling_sha256"


def test_a_log_without_the_sampling_hash_is_compared_by_the_full_hash(tmp_path):
    path = tmp_path / "s.csv"
    collect_samples(TASK1, 3, path, setup="scripted", progress=False)
    old = tmp_path / "old.csv"
    old.write_text("".join(line for line in path.read_text().splitlines(keepends=True)
                           if not line.startswith("# sampling_sha256:")))
    assert len(collect_samples(TASK1, 5, old, setup="scripted", progress=False, resume=True).attempts) == 5
    import dataclasses

    with pytest.raises(InputError, match="task_sha256"):
        collect_samples(dataclasses.replace(TASK1, notes="changed"), 6, old, setup="scripted", progress=False,
                        resume=True)


def test_existing_log_without_resume_is_refused(tmp_path, capsys):
    path = tmp_path / "s.csv"
    path.write_text("precious\n")
    assert main(["sample", "--task", "task1", "-n", "5", "-o", str(path), "--setup", "scripted",
                 "--workers", "1"]) == 2
    assert "--resume" in capsys.readouterr().err and path.read_text() == "precious\n"


def test_a_log_of_the_older_format_is_read_but_not_resumed(tmp_path):
    """Logs written before the diag column: read as they are; resuming them would mix formats."""
    path = tmp_path / "s.csv"
    collect_samples(TASK1, 4, path, setup="scripted", progress=False)
    legacy = tmp_path / "old.csv"
    legacy.write_text("".join(line if line.startswith("#") else line.rsplit(",", 1)[0] + "\n"
                              for line in path.read_text().splitlines(keepends=True)))
    old, new = read_log(legacy), read_log(path)
    assert old.legacy and not new.legacy
    assert [a.theta.tolist() for a in old.attempts] == [a.theta.tolist() for a in new.attempts]
    assert [a.reason for a in old.attempts] == [a.reason for a in new.attempts]
    with pytest.raises(InputError, match="diag column"):
        collect_samples(TASK1, 8, legacy, setup="scripted", resume=True, progress=False)


def test_resume_of_a_damaged_log_names_the_row(tmp_path):
    path = tmp_path / "s.csv"
    collect_samples(TASK1, 4, path, setup="scripted", progress=False)
    lines = path.read_text().splitlines(keepends=True)
    lines[-2] = lines[-2].replace("valid", "maybe", 1)
    path.write_text("".join(lines))
    with pytest.raises(InputError, match=r"row \d+: field 'status'"):
        collect_samples(TASK1, 8, path, setup="scripted", resume=True, progress=False)


def _bad_task(tmp_path, edit):
    doc = load_task("task1").to_json()
    edit(doc)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("edit,needle", [
    (lambda d: d["limits"].__setitem__("ty", [0.001, -0.001]), "limits.ty"),
    (lambda d: d["limits"].__setitem__("tz", [0.001, 0.005]), "limits.tz"),
    (lambda d: d.pop("f_max"), "f_max"),
])
def test_bad_task_files_are_clear_cli_errors(tmp_path, capsys, edit, needle):
    path = _bad_task(tmp_path, edit)
    assert main(["sample", "--task", str(path), "-n", "5", "-o", str(tmp_path / "s.csv"),
                 "--setup", "scripted", "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert needle in err and str(path) in err and not (tmp_path / "s.csv").exists()


def test_unknown_task_and_setup_are_clear_cli_errors(tmp_path, capsys):
    assert main(["sample", "--task", "task9", "-n", "5", "-o", str(tmp_path / "s.csv"), "--setup", "scripted"]) == 2
    assert "unknown task 'task9'" in capsys.readouterr().err
    assert main(["sample", "--task", "task1", "-n", "5", "-o", str(tmp_path / "s.csv"), "--setup", "robot"]) == 2
    assert "unknown setup 'robot'" in capsys.readouterr().err
    assert main(["sample", "--task", "task1", "-n", "0", "-o", str(tmp_path / "s.csv"), "--setup", "scripted"]) == 2


def test_rendered_marker_chain_is_accurate():
    # the real detection path: synthetic 640x480 image of a 4 cm marker at 0.35 m
    setup = ScriptedSetup(TASK1, render=True)
    T_marker_grasp = teach_marker_grasp(setup, item_rng(0, TEACH_INDEX))
    err = []
    for index in range(8):
        attempt(setup, T_marker_grasp, 0, index, theta=np.zeros(6))
        err.append(setup.attempt_state["theta_true"])
    err = np.abs(np.array(err))
    assert err[:, :3].max() < 0.2e-3 and err[:, 3:].max() < np.deg2rad(0.3)


def test_a_model_fitted_on_a_log_carries_its_provenance(tmp_path):
    from taskpose.success import SuccessModel

    log = collect_samples(TASK1, 40, tmp_path / "s.csv", setup="scripted", seed=4, progress=False)
    assert main(["fit", str(tmp_path / "s.csv"), "--task", "task1", "-o", str(tmp_path / "m.npz")]) == 0
    meta = SuccessModel.load(tmp_path / "m.npz").metadata_
    assert meta["simulator_version"] == log.meta["setup_version"] and meta["setup"] == log.meta["setup"]
    assert meta["design"] == "centred" and meta["seed"] == "4" and meta["task"] == "task1"
