"""The UR5 cells' measurement chain, per task: the hand-eye calibration's error and the marker's
pose noise at the observation waypoints (issue: the paper's marker chain).

For each task's cell: the calibration's true error (against the simulator's camera transform)
beside its reported (jackknife) error; then, at the start observation waypoint and at the
installed observation waypoint, ``--frames`` independent detections of the marker: their
spread (the noise an attempt sees) and the mean's offset from the truth (the bias the
calibrated chain adds), in the marker's sensor frame and in the world.

Usage: ``python scripts/cell_chain.py --parts-version 2`` (prints a Markdown table).
"""
from __future__ import annotations

import argparse
import math

import numpy as np

from taskpose.runtime import configure_process

configure_process()  # the settings of the taskpose command (numba, MuJoCo), before they load

from taskpose import se3
from taskpose.setups.marker import average_poses
from taskpose.sim.cell import CellOptions, MujocoCell
from taskpose.tasks import load_task


def spread(poses, truth):
    t = np.array([T[:3, 3] for T in poses])
    mean = average_poses(poses)
    sd_t = float(np.sqrt(np.mean(np.sum((t - t.mean(axis=0)) ** 2, axis=1))))
    sd_r = float(np.sqrt(np.mean([se3.rotation_error(T, mean) ** 2 for T in poses])))
    return sd_t, sd_r, float(se3.translation_error(mean, truth)), float(se3.rotation_error(mean, truth))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", default="task1,task2,task3,task4")
    p.add_argument("--parts-version", type=int, default=2)
    p.add_argument("--frames", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    print("| task | calibration error (true) | reported (jackknife) | marker noise, start (RMS) | "
          "world bias, start | world bias, installed |")
    print("|---|---|---|---|---|---|")
    for name in a.tasks.split(","):
        cell = MujocoCell(load_task(name), CellOptions(arm="ur5", parts_version=a.parts_version))
        cal = cell.calibration
        et, er = cal.error_to(cell.hand_eye_true)
        cell.reset(np.random.default_rng(a.seed))
        fk = cell.forward_kinematics()
        seen = [cell.detect_marker() for _ in range(a.frames)]
        seen = [T for T in seen if T is not None]
        truth_s = se3.invert(cell.effector_pose() @ cell.hand_eye_true) @ cell.part_pose() @ cell.T_model_marker
        sd_t, sd_r, _, _ = spread(seen, truth_s)
        world = [fk @ cell.hand_eye @ T for T in seen]
        _, _, bt, br = spread(world, cell.part_pose() @ cell.T_model_marker)
        # the installed waypoint: the part placed exactly on its seat, the camera where the program looks
        T_seat = cell.T_world_target @ cell.install_goal
        cell.physics.set_part_pose(T_seat)
        cell.data.qvel[:] = 0.0
        view = cell.program.observation_pose(T_seat) if cell.task.criterion != "in_container" else \
            cell.program.observation_pose(T_seat, 0.20)
        cell.move_to(view, 0.8, settle=0.3)
        fk2 = cell.forward_kinematics()
        world2 = [fk2 @ cell.hand_eye @ T for T in (cell.detect_marker() for _ in range(a.frames)) if T is not None]
        _, _, bt2, br2 = spread(world2, cell.part_pose() @ cell.T_model_marker)
        print(f"| {name} | {et * 1e3:.3f} mm, {math.degrees(er):.4f}° | {cal.error_t * 1e3:.3f} mm, "
              f"{math.degrees(cal.error_r):.4f}° | {sd_t * 1e3:.4f} mm, {math.degrees(sd_r):.4f}° | "
              f"{bt * 1e3:.3f} mm, {math.degrees(br):.4f}° | {bt2 * 1e3:.3f} mm, {math.degrees(br2):.4f}° |",
              flush=True)


if __name__ == "__main__":
    main()
