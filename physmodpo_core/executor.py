"""Running many tracking episodes: serially or over worker processes.

* :class:`TrackTask` is one episode as plain data: plugin names and params, the reference
  motion's arrays (with its skeleton), an optional condition and a seed. It is stateless
  and picklable; the tracker and embodiment are built from it where it runs.
* An :class:`Executor` maps a picklable top-level function over tasks and yields
  ``(index, result)`` pairs as they finish. :class:`SerialExecutor` runs in this process;
  :class:`ProcessPoolExecutor` uses a ``spawn`` process pool whose workers run
  single-threaded (``OMP_NUM_THREADS=1`` ...) and cache one tracker + embodiment per
  (name, params) pair. Executors are chosen by name with :func:`make_executor`; another
  backend (Ray...) is added with :func:`register_executor` behind the same interface.
* :func:`track_many` runs tasks with a progress bar, writes each result to
  ``out_dir/<index>_<name>.npz`` as it finishes (:mod:`physmodpo_core.trackio`), skips
  tasks whose file already exists (resume) and returns the results in task order.

The trackers are deterministic, so serial and parallel runs give the same floats.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import sys
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

import numpy as np

from .skeleton import Skeleton, smpl_skeleton
from .types import Condition, Motion, TrackResult

__all__ = ["TrackTask", "run_task", "Executor", "SerialExecutor", "ProcessPoolExecutor", "make_executor",
           "register_executor", "executor_names", "track_many", "result_filename", "clear_worker_cache"]

_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMEXPR_NUM_THREADS",
                "VECLIB_MAXIMUM_THREADS")


def _params_dict(params: Any) -> dict:
    if params is None:
        return {}
    if isinstance(params, Mapping):
        return dict(params)
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        from .params import params_to_dict

        return params_to_dict(params)
    raise TypeError(f"params must be a dict or a params dataclass, got {type(params).__name__}")


@dataclass(frozen=True, eq=False)
class TrackTask:
    """One tracking episode as plain, picklable data.

    Attributes:
        tracker_name, tracker_params: the registry key and raw params of the tracker.
        embodiment_name, embodiment_params: the same for the embodiment.
        name: the reference's name (also used in the result file name).
        fps, root_pos (T, 3), rotations (T, J, 4): the reference motion, on the skeleton of
            the embodiment (retarget first for robots).
        skeleton: ``None`` for the SMPL skeleton, else ``(name, joint_names, parents, offsets)``.
        meta, extras: the reference's metadata and extra per-frame arrays.
        condition: an optional :class:`~physmodpo_core.types.Condition` (plain frozen data).
        seed: passed to ``Tracker.track``.
    """

    tracker_name: str
    tracker_params: dict
    embodiment_name: str
    embodiment_params: dict
    name: str
    fps: float
    root_pos: np.ndarray
    rotations: np.ndarray
    skeleton: tuple | None = None
    meta: dict = field(default_factory=dict)
    extras: dict = field(default_factory=dict)
    condition: Condition | None = None
    seed: int = 0

    @classmethod
    def from_motion(cls, motion: Motion, *, tracker: str = "mujoco-wbc", tracker_params: Any = None,
                    embodiment: str = "smpl", embodiment_params: Any = None, condition: Condition | None = None,
                    seed: int = 0) -> "TrackTask":
        sk = motion.skeleton
        smpl = smpl_skeleton()
        skel = None if (sk.name == smpl.name and sk.same_as(smpl)) else (
            sk.name, tuple(sk.joint_names), tuple(int(p) for p in sk.parents), np.array(sk.offsets))
        return cls(tracker, _params_dict(tracker_params), embodiment, _params_dict(embodiment_params), motion.name,
                   float(motion.fps), np.array(motion.root_pos), np.array(motion.rotations), skel,
                   dict(motion.meta), {k: np.array(v) for k, v in motion.extras.items()}, condition, int(seed))

    def motion(self) -> Motion:
        """The reference as a :class:`Motion`."""
        sk = smpl_skeleton() if self.skeleton is None else Skeleton(
            self.skeleton[0], tuple(self.skeleton[1]), tuple(self.skeleton[2]), np.asarray(self.skeleton[3]))
        from .trackio import exact_motion

        return exact_motion(sk, self.fps, self.root_pos, self.rotations, name=self.name, meta=self.meta,
                            extras=self.extras)

    def plugin_key(self) -> tuple[str, str, str, str]:
        return (self.tracker_name, json.dumps(self.tracker_params, sort_keys=True, default=str),
                self.embodiment_name, json.dumps(self.embodiment_params, sort_keys=True, default=str))


#: Per process: plugin key -> (tracker, embodiment). Built on first use, kept for the process' life.
_WORKER_CACHE: dict[tuple, tuple[Any, Any]] = {}


def clear_worker_cache() -> None:
    """Forget the trackers and embodiments built in this process."""
    _WORKER_CACHE.clear()


def _plugins_for(task: TrackTask):
    key = task.plugin_key()
    if key not in _WORKER_CACHE:
        from .registry import get_registry

        reg = get_registry()
        emb = reg.create("embodiment", task.embodiment_name, dict(task.embodiment_params))
        tracker = reg.create("tracker", task.tracker_name, dict(task.tracker_params))
        _WORKER_CACHE[key] = (tracker, emb)
    return _WORKER_CACHE[key]


def run_task(task: TrackTask) -> TrackResult:
    """Run one task here (the function executors map in their workers).

    The tracker and embodiment are built once per process and cached. The result's
    ``info`` gains ``embodiment`` and ``embodiment_params`` when the tracker did not set them.
    """
    tracker, emb = _plugins_for(task)
    result = tracker.track(task.motion(), emb, condition=task.condition, seed=task.seed)
    info = dict(result.info)
    info.setdefault("embodiment", task.embodiment_name)
    info.setdefault("embodiment_params", dict(task.embodiment_params))
    info.setdefault("tracker_params", dict(task.tracker_params))
    return dataclasses.replace(result, info=info)


# ---------------------------------------------------------------------------------------- executors
class Executor(ABC):
    """Maps a function over tasks; yields ``(index, result)`` as each one finishes.

    ``fn`` must be a picklable top-level function for executors that leave the process.
    Executors are context managers; :meth:`close` releases their workers.
    """

    name: str = ""
    workers: int = 1

    @abstractmethod
    def map(self, tasks: Sequence[Any], fn: Callable[[Any], Any]) -> Iterator[tuple[int, Any]]:
        """Run ``fn(task)`` for every task; yield ``(index into tasks, result)`` in completion order."""

    def close(self) -> None:
        """Release any workers (idempotent)."""

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SerialExecutor(Executor):
    """Runs the tasks one after the other in this process, in order."""

    name = "serial"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = 1

    def map(self, tasks, fn):
        for i, t in enumerate(tasks):
            yield i, fn(t)


def _limit_threads() -> None:
    """Worker initializer: one thread for the maths libraries (the env is also set at spawn)."""
    for k in _THREAD_VARS:
        os.environ[k] = "1"
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _indexed_call(item):
    fn, i, task = item
    return i, fn(task)


@contextlib.contextmanager
def _environment(values: dict[str, str]):
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class ProcessPoolExecutor(Executor):
    """A pool of ``workers`` processes started with ``spawn`` (or ``forkserver``).

    Workers start on the first :meth:`map` and are reused by later calls until
    :meth:`close`. Each worker is started with one thread per maths library
    (``threads_per_worker``) so that N workers use N cores; every worker builds its
    own tracker and embodiment (see :func:`run_task`) and keeps them.
    """

    name = "process"

    def __init__(self, workers: int | None = None, *, start_method: str = "spawn", threads_per_worker: int = 1):
        import multiprocessing as mp

        if start_method not in ("spawn", "forkserver"):
            raise ValueError(f"start method must be 'spawn' or 'forkserver', got {start_method!r}")
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.start_method = start_method
        self.threads_per_worker = int(threads_per_worker)
        self._ctx = mp.get_context(start_method)
        self._pool = None

    def _ensure_pool(self):
        if self._pool is None:
            env = {k: str(self.threads_per_worker) for k in _THREAD_VARS}
            # spawned children copy os.environ when they start: set the limits around the start only
            with _environment(env):
                self._pool = self._ctx.Pool(self.workers, initializer=_limit_threads)
        return self._pool

    def map(self, tasks, fn):
        tasks = list(tasks)
        if not tasks:
            return
        pool = self._ensure_pool()
        yield from pool.imap_unordered(_indexed_call, ((fn, i, t) for i, t in enumerate(tasks)), chunksize=1)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool.join()
            self._pool = None

    def __del__(self):
        pool = getattr(self, "_pool", None)
        if pool is not None:
            pool.terminate()


_EXECUTORS: dict[str, Callable[..., Executor]] = {"serial": SerialExecutor, "process": ProcessPoolExecutor}


def register_executor(name: str, factory: Callable[..., Executor]) -> None:
    """Make ``make_executor(name, workers=...)`` build ``factory(workers=...)`` (e.g. a Ray executor)."""
    _EXECUTORS[name] = factory


def executor_names() -> list[str]:
    return sorted(_EXECUTORS)


def make_executor(name: str = "serial", workers: int | None = None, **kwargs) -> Executor:
    """An executor by name: ``"serial"`` or ``"process"`` (``workers`` processes; default: all cores)."""
    try:
        factory = _EXECUTORS[name]
    except KeyError:
        raise ValueError(f"unknown executor {name!r}; known: {', '.join(executor_names())}") from None
    return factory(workers=workers, **kwargs)


# ---------------------------------------------------------------------------------------- track_many
def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "clip"


def result_filename(index: int, name: str, n_tasks: int = 0) -> str:
    """``<index>_<name>.npz``, the index zero-padded to at least 4 digits."""
    width = max(4, len(str(max(n_tasks - 1, 0))))
    return f"{index:0{width}d}_{_safe(name)}.npz"


def _task_frames(task) -> int:
    """Frames of a task's reference (0 for tasks that are not :class:`TrackTask`)."""
    root = getattr(task, "root_pos", None)
    return int(len(root)) if root is not None else 0


def track_many(tasks: Sequence[TrackTask], executor: Executor | str | None = None, out_dir: str | Path | None = None,
               progress: bool = True, *, resume: bool = True, fn: Callable[[TrackTask], TrackResult] = run_task,
               on_result: Callable[[int, TrackResult, bool], None] | None = None,
               desc: str = "tracking") -> list[TrackResult]:
    """Run ``tasks`` on ``executor`` and return their results in task order.

    Args:
        executor: an :class:`Executor`, a name for :func:`make_executor` (closed afterwards),
            or ``None`` for serial.
        out_dir: when given, each result is written to ``out_dir/<index>_<name>.npz``
            (:func:`result_filename`) as soon as it finishes.
        progress: show a tqdm bar (on stderr).
        resume: with ``out_dir``, a task whose file exists and reads back is not run again;
            its stored result is returned.
        fn: the function mapped over tasks (default :func:`run_task`).
        on_result: called in this process as ``on_result(index, result, resumed)``.
    """
    from tqdm import tqdm

    from .trackio import load_track_result, save_track_result

    tasks = list(tasks)
    results: list[TrackResult | None] = [None] * len(tasks)
    out = Path(out_dir) if out_dir is not None else None
    paths = [out / result_filename(i, t.name, len(tasks)) for i, t in enumerate(tasks)] if out else []
    todo: list[int] = []
    for i in range(len(tasks)):
        if out is not None and resume and paths[i].exists():
            try:
                results[i] = load_track_result(paths[i])
            except ValueError:  # unreadable (another format, or damaged by hand): run it again
                results[i] = None
        if results[i] is None:
            todo.append(i)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if on_result is not None:
        for i, r in enumerate(results):
            if r is not None:
                on_result(i, r, True)
    own = not isinstance(executor, Executor)
    ex = make_executor(executor) if isinstance(executor, str) else (executor or SerialExecutor())
    bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc, unit="clip", disable=not progress,
               leave=False, file=sys.stderr)
    if ex.workers > 1:
        # longest first: with several workers a long clip started last leaves the others idle at
        # the end; results still come back indexed, so the order of ``results`` is unchanged
        todo.sort(key=lambda i: -_task_frames(tasks[i]))
    try:
        for k, result in ex.map([tasks[i] for i in todo], fn):
            i = todo[k]
            if out is not None:
                save_track_result(paths[i], result)
            results[i] = result
            if on_result is not None:
                on_result(i, result, False)
            bar.update(1)
    finally:
        bar.close()
        if own:
            ex.close()
    return results  # type: ignore[return-value]


def tasks_from_motions(motions: Iterable[Motion], **kwargs) -> list[TrackTask]:
    """One :class:`TrackTask` per motion (keyword arguments as for :meth:`TrackTask.from_motion`)."""
    return [TrackTask.from_motion(m, **kwargs) for m in motions]


__all__.append("tasks_from_motions")
