"""The closed loop: culling boxes leaves the frames as they were, trials are fixed by their seed
whatever the number of workers, a head-on approach is detected in time, and the metrics' classes.

The approach test is a regression pin of the hand-set defaults (``DEFAULT_GAINS``): with them the
steady dolly, derotating, fires between 20 and 100 cm from a bare wall 0.95 m ahead, turns in
place (the saccade's commands reach the robot through the loop) and does not touch it. The
geometric oracles (culling, seeding) are exact.
"""

from __future__ import annotations

import numpy as np
import pytest

import halteres as ht
from halteres.avoid.arena import Arena, make_arena
from halteres.avoid.loop import Detection, TrialResult, TrialSpec, run_trial, visible_scene
from halteres.avoid.metrics import classify, summarize, trial_row
from halteres.avoid.robot import make_robot
from halteres.avoid.runner import run_trials, trial_specs
from halteres.errors import MethodError, ShapeError


def test_culled_scene_renders_the_same_frames():
    arena = make_arena(5)
    cam = ht.sim.CameraModel().camera
    rows = np.arange(cam.height) * 0.0005
    for k, heading in enumerate(np.linspace(-np.pi, np.pi, 6, endpoint=False)):
        robot = make_robot("legged", start_xy_m=arena.start_xy_m, start_heading_rad=float(heading), seed=k)
        robot.advance(1.0)
        pos, R, _ = robot.pose(rows + 0.3)
        full = ht.sim.render(arena.scene, cam, pos[None], R[None], supersample=1)
        culled = visible_scene(arena, pos, R, half_fov_rad=cam.width * cam.ifov_x_rad / 2)
        assert len(culled.boxes) <= len(arena.scene.boxes)
        np.testing.assert_array_equal(ht.sim.render(culled, cam, pos[None], R[None], supersample=1), full)


def test_trials_do_not_depend_on_the_number_of_workers():
    specs = trial_specs(platform="legged", derotation="exact", arenas=[3, 4], duration_s=0.6)
    serial = [trial_row(r) for r in run_trials(specs, workers=1)]
    parallel = [trial_row(r) for r in run_trials(specs, workers=2)]
    for a, b in zip(serial, parallel, strict=True):
        a.pop("cpu_s")
        b.pop("cpu_s")
    assert serial == parallel
    assert specs[0].trial_seed != specs[1].trial_seed


def test_the_steady_dolly_detects_a_bare_wall_ahead_in_time_and_turns_in_place():
    bare = make_arena(0, n_boxes=0)
    arena = Arena(bare.scene, bare.size_m, bare.boxes_xy, (2.0, 1.5), 0.0, 0)  # the wall x = 3 m ahead
    r = run_trial(TrialSpec(arena_seed=0, platform="dolly", derotation="exact", duration_s=5.0), arena=arena)
    assert not r.collided
    assert len(r.detections) >= 1
    assert 0.2 <= r.detections[0].ahead_m <= 1.0
    assert np.abs(r.bias_error_rad_s).max() < 3e-3  # 0.5 s still at 1 kHz: noise 5e-4 / sqrt(0.5) per axis
    # the saccade (at least 60 deg at 2.5 rad/s: 0.42 s) starts one frame after the detection, in place
    k = int(np.ceil(r.detections[0].t_s * 25.0)) + 1
    still = r.path_xy_m[k : k + 10]
    assert np.ptp(still, axis=0).max() < 1e-9
    assert r.distance_m < 0.215 * r.t_end_s - 0.05  # the turn in place does not count as distance


def test_detection_classes_and_misses():
    assert [classify(d) for d in (0.05, 0.2, 0.6, 1.0, 1.5)] == ["late", "correct", "correct", "correct", "false"]
    spec = TrialSpec(arena_seed=0, duration_s=10.0)
    base = {"distance_m": 1.0, "min_clearance_m": 0.0, "path_xy_m": np.zeros((1, 2)), "bias_error_rad_s": np.zeros(3)}
    missed = TrialResult(spec=spec, collided=True, t_end_s=8.0, detections=(Detection(4.0, 0.5),), **base)
    seen = TrialResult(spec=spec, collided=True, t_end_s=8.0, detections=(Detection(7.5, 0.1),), **base)
    ok = TrialResult(spec=spec, collided=False, t_end_s=10.0, detections=(Detection(2.0, 1.5),), **base)
    rows = [trial_row(r) for r in (missed, seen, ok)]
    assert [r["miss"] for r in rows] == [1, 0, 0]
    assert [(r["correct"], r["late"], r["false"]) for r in rows] == [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    s = summarize([missed, seen, ok])
    assert s["success_rate"] == pytest.approx(1 / 3)
    assert (s["correct"], s["late"], s["false"], s["miss"]) == (1, 1, 1, 1)


def test_bad_specs_are_refused():
    with pytest.raises(MethodError, match="'wheels'"):
        TrialSpec(arena_seed=0, platform="wheels")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="duration_s"):
        TrialSpec(arena_seed=0, duration_s=-1.0)
    with pytest.raises(TypeError, match="TrialSpec"):
        run_trials(["nope"])  # type: ignore[list-item]
