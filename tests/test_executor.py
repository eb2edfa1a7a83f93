"""TrackResult files and the executors: round trips, serial == process, resume."""

from __future__ import annotations

import numpy as np
import pytest

from physmodpo_core.executor import (ProcessPoolExecutor, SerialExecutor, TrackTask, make_executor, result_filename,
                                     run_task, tasks_from_motions, track_many)
from physmodpo_core.skeleton import Skeleton
from physmodpo_core.trackio import (is_track_result_file, load_track_result, save_track_result,
                                    track_results_equal)
from physmodpo_core.types import Motion, MotionError, TrackResult


@pytest.fixture(scope="module")
def clips():
    from physmodpo_core.data.dataset import load_default

    ms = sorted(load_default(split="test"), key=lambda m: m.name)
    return [m.slice(0, 20) for m in ms[:3]]


@pytest.fixture(scope="module")
def serial_results(clips):
    return track_many(tasks_from_motions(clips), SerialExecutor(), progress=False)


def test_round_trip_of_a_tracked_result(tmp_path, serial_results):
    r = serial_results[0]
    path = save_track_result(tmp_path / "a.npz", r)
    back = load_track_result(path)
    assert track_results_equal(r, back)
    assert back.reference.skeleton is r.reference.skeleton  # the shared SMPL skeleton object
    assert all(back.diagnostics[k].dtype == np.asarray(v).dtype for k, v in r.diagnostics.items())
    assert is_track_result_file(path)
    assert not list(tmp_path.glob(".*"))  # no temp file left behind


def test_round_trip_of_a_robot_skeleton(tmp_path):
    sk = Skeleton("robot", ("base", "link1", "link2"), (-1, 0, 1), np.array([[0, 0, 1.0], [0, 0, 0.3], [0.2, 0, 0]]))
    rng = np.random.default_rng(0)
    rot = rng.normal(size=(5, 3, 4))
    ref = Motion(sk, 30.0, rng.normal(size=(5, 3)), rot, name="r", meta={"caption": "x", "n": (1, 2)},
                 extras={"qpos": rng.normal(size=(5, 9))})
    mot = ref.slice(0, 3)
    r = TrackResult(ref, mot, False, "fall: root height", 2, {"body_pos_error": np.arange(3.0),
                                                              "flags": np.array([True, False, True])},
                    0.5, {"tracker": "t", "tuple": (1, 2)})
    back = load_track_result(save_track_result(tmp_path / "sub" / "r.npz", r))
    assert back.reference.skeleton.same_as(sk) and back.reference.skeleton.name == "robot"
    assert back.motion.skeleton is back.reference.skeleton
    assert track_results_equal(r, back)
    assert back.info["tuple"] == [1, 2] and back.failure_frame == 2 and back.assist_impulse == 0.5


def test_bad_files_raise_motion_error(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(MotionError):
        load_track_result(junk)
    with pytest.raises(MotionError):
        load_track_result(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    assert not is_track_result_file(tmp_path / "other.npz")


def test_task_is_plain_data_and_rebuilds_the_motion(clips):
    import pickle

    t = TrackTask.from_motion(clips[0], tracker_params={"max_error": 0.5}, seed=3)
    t2 = pickle.loads(pickle.dumps(t))
    m = t2.motion()
    assert np.array_equal(m.rotations, clips[0].rotations) and m.name == clips[0].name and t2.seed == 3
    r = run_task(t2)
    assert r.info["embodiment"] == "smpl" and r.info["tracker_params"] == {"max_error": 0.5}


def test_process_pool_gives_the_serial_floats(clips, serial_results):
    with make_executor("process", workers=2) as ex:
        assert isinstance(ex, ProcessPoolExecutor) and ex.workers == 2
        par = track_many(tasks_from_motions(clips), ex, progress=False)
        order = [i for i, _ in ex.map(list(range(3)), abs)]  # the pool is reused; any picklable fn
    assert sorted(order) == [0, 1, 2]
    assert len(par) == 3
    for a, b in zip(serial_results, par):
        assert track_results_equal(a, b)
        assert np.array_equal(a.motion.extras["qpos"], b.motion.extras["qpos"])


CALLS: list[str] = []


def _counting_run(task):
    CALLS.append(task.name)
    return run_task(task)


def test_track_many_writes_files_and_resumes(tmp_path, clips, serial_results):
    tasks = tasks_from_motions(clips)
    CALLS.clear()
    seen = []
    res = track_many(tasks, "serial", out_dir=tmp_path, progress=False, fn=_counting_run,
                     on_result=lambda i, r, resumed: seen.append((i, resumed)))
    files = sorted(p.name for p in tmp_path.glob("*.npz"))
    assert files == [result_filename(i, t.name, 3) for i, t in enumerate(tasks)]
    assert files[0].startswith("0000_") and len(CALLS) == 3 and sorted(seen) == [(0, False), (1, False), (2, False)]
    assert all(track_results_equal(a, b) for a, b in zip(res, serial_results))
    (tmp_path / files[1]).unlink()
    CALLS.clear()
    seen.clear()
    again = track_many(tasks, SerialExecutor(), out_dir=tmp_path, progress=False, fn=_counting_run,
                       on_result=lambda i, r, resumed: seen.append((i, resumed)))
    assert CALLS == [tasks[1].name]
    assert sorted(seen) == [(0, True), (1, False), (2, True)]
    assert all(track_results_equal(a, b) for a, b in zip(again, serial_results))


def test_make_executor_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("ray")
    assert isinstance(make_executor("serial"), SerialExecutor)


class _RecordingExecutor(SerialExecutor):
    """Runs in this process like the serial executor but says it has two workers, and records the order."""

    def __init__(self):
        super().__init__()
        self.workers = 2
        self.order: list[str] = []

    def map(self, tasks, fn):
        for i, t in enumerate(tasks):
            self.order.append(t.name)
            yield i, fn(t)


def test_several_workers_start_the_longest_clips_first_and_results_keep_task_order(clips):
    lengths = (8, 14, 11)
    cut = [m.slice(0, n) for m, n in zip(clips, lengths)]
    tasks = tasks_from_motions(cut)
    ex = _RecordingExecutor()
    res = track_many(tasks, ex, progress=False)
    assert ex.order == [cut[1].name, cut[2].name, cut[0].name]
    assert [r.reference.n_frames for r in res] == list(lengths)
    one = SerialExecutor()
    assert [r.reference.name for r in track_many(tasks, one, progress=False)] == [m.name for m in cut]
