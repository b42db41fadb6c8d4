"""The execution layer (fgcal.solvers.core.parallel) and what runs on it: ordered results identical to the serial run,
named failures, a dead worker's task run again, progress; the learning curve, bootstrap and select-model grid on a
LocalCluster; fgcal solve-many on a `dask scheduler` + `dask worker` started on 127.0.0.1."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from fgcal.errors import InputError, SolveError
from fgcal.kinematics.setup import MeasurementType
from fgcal.solvers.core import parallel

POSE = MeasurementType.POSE



def square(offset: int, x: int) -> int:
    return x * x + offset


def fail_on_three(x: int) -> int:
    if x == 3:
        raise SolveError("the graph did not converge")
    if x == 4:
        raise ValueError("a bug")
    return x


def die_once(marker: str, x: int) -> int:
    """Kills its worker process the first time it runs (the marker file says whether it ran before)."""
    if x == 1 and not Path(marker).exists():
        Path(marker).write_text("died once")
        os._exit(1)
    return 10 * x


@pytest.fixture(scope="module")
def client():
    with parallel.cluster(workers=2) as c:
        yield c


def test_serial_and_cluster_give_the_same_ordered_results(client):
    seen = []
    with parallel.using(None) as ex:
        serial = parallel.run_tasks(square, list(range(7)), [f"x={i}" for i in range(7)], shared=(5,),
                                    stage="squares", progress=lambda s, d, t: seen.append((s, d, t)))
    assert serial == [i * i + 5 for i in range(7)]
    assert seen == [("squares", k, 7) for k in range(1, 8)]
    assert ex.summary() == ["7 of 7 squares tasks done in this process in " + ex.summary()[0].split(" in ")[-1]]
    with parallel.using(client) as ex:                      # the enclosing client is used when none is given
        assert parallel.run_tasks(square, list(range(7)), [f"x={i}" for i in range(7)], shared=(5,)) == serial
    assert ex.counts["tasks"] == [7, 0, 7] and "on 2 workers" in ex.summary()[0]


def worker_environment(names: tuple[str, ...], _x: int) -> dict:
    from threadpoolctl import threadpool_info

    return {**{n: os.environ.get(n) for n in names}, "blas_threads": [i["num_threads"] for i in threadpool_info()]}


def add(offset: int, *xs: int) -> int:
    return offset + sum(xs)


def pid_after(_: int, seconds: float, *__: object) -> tuple[int, float]:
    """This process's id and the time it finished, after ``seconds`` of sleep."""
    time.sleep(seconds)
    return os.getpid(), time.time()


def test_a_task_graph_gives_the_serial_values_and_runs_a_chain_next_to_independent_tasks(client):
    A, T = parallel.After, parallel.Task
    tasks = [T("a", add, (1,)), T("b", add, (2, A(0))), T("c", add, (A(0), A(1)), priority=5), T("d", add, (7,))]
    serial = parallel.run_graph(tasks, shared=(100,), client=None)
    assert serial == [101, 203, 404, 107]           # b = 100 + 2 + a, c = 100 + a + b
    assert parallel.run_graph(tasks, shared=(100,), client=client) == serial
    # a chain (0 -> 1) on one worker while the independent task 2 runs on the other: 1 does not wait for 2
    client.wait_for_workers(2, timeout=60)     # (they start in the background)
    # (which worker takes the tail is the scheduler's choice; that it does not queue behind the side task is ours;
    # the side task's 3 s leave the chain's 0.4 s room for a loaded machine's scheduling delays)
    chain = [T("head", pid_after, (0.2,), 10), T("tail", pid_after, (0.2, A(0)), 10), T("side", pid_after, (3.0,))]
    (_, _), (p1, t1), (p2, t2) = parallel.run_graph(chain, shared=(0,), client=client)
    assert p1 != p2 and t1 < t2


def pid_span(_: int, seconds: float, *__: object) -> tuple[int, float, float]:
    """This process's id, when it started and when it finished ``seconds`` of sleep."""
    t0 = time.time()
    time.sleep(seconds)
    return os.getpid(), t0, time.time()


def test_the_dispatcher_gives_a_freed_worker_the_ready_task_of_highest_priority(client):
    # head and side start on the two workers; when head finishes, its worker gets tail (ready now, priority 10)
    # and not one of the low-priority fillers that were ready all along; tail runs where head's value is
    A, T = parallel.After, parallel.Task
    client.wait_for_workers(2, timeout=60)
    tasks = [T("head", pid_span, (0.2,), 10), T("side", pid_span, (1.0,), 5),
             *[T(f"filler {k}", pid_span, (0.05,)) for k in range(3)], T("tail", pid_span, (0.05, A(0)), 10)]
    (p_head, _, _), (p_side, _, _), *fillers, (p_tail, t_tail, _) = parallel.run_graph(tasks, shared=(0,),
                                                                                        client=client)
    assert p_head != p_side and p_tail == p_head
    assert t_tail < min(t for _, t, _ in fillers)


def test_a_task_graph_names_its_failures_and_skips_what_needs_them(client):
    A, T = parallel.After, parallel.Task
    tasks = [T("fold 3", fail_on_three, (3,)), T("after fold 3", add, (A(0),)), T("fold 1", fail_on_three, (1,))]
    for c in (None, client):
        outcomes = parallel.map_graph(tasks, client=c)
        assert "fold 3: the graph did not converge" in str(outcomes[0].error)
        assert isinstance(outcomes[1].error, parallel.NotRun) and outcomes[2].value == 1
        with pytest.raises(SolveError, match="fold 3"):
            parallel.run_graph(tasks, client=c)
    with pytest.raises(InputError, match="task b needs a task that is not before it"):
        parallel.run_graph([T("a", add, (1,)), T("b", add, (A(2),)), T("c", add, (3,))])


def test_workers_get_one_blas_thread_and_no_malloc_trim_threshold(client):
    names = ("MALLOC_TRIM_THRESHOLD_", "OPENBLAS_NUM_THREADS")
    with parallel.using(client):
        env = parallel.run_tasks(worker_environment, [0], ["env"], shared=(names,))[0]
    assert env["MALLOC_TRIM_THRESHOLD_"] is None          # dask's 65536 made large arrays cost system time
    assert env["OPENBLAS_NUM_THREADS"] == "1" or os.environ.get("OPENBLAS_NUM_THREADS")
    # the thread pools themselves (numpy is imported by the fork server the workers are forked from)
    assert set(env["blas_threads"]) == {1} or os.environ.get("OPENBLAS_NUM_THREADS")


def worker_settings(keys: tuple[str, ...], _x: int) -> dict:
    import dask

    return {k: dask.config.get(k) for k in keys}


def test_workers_run_without_dask_s_profiler_thread(client):
    keys = tuple(parallel.QUIET_WORKERS)
    with parallel.using(client):
        seen = parallel.run_tasks(worker_settings, [0], ["settings"], shared=(keys,))[0]
    assert seen == parallel.QUIET_WORKERS and seen["distributed.worker.profile.enabled"] is False


def frozen_objects(*args: object) -> tuple[int, int]:
    import gc

    return os.getpid(), gc.get_freeze_count()


def test_workers_freeze_the_objects_they_started_with_and_each_run_s_shared_arguments(client):
    """dask_setup: the fork server's modules and the worker's start-up objects are out of the collector's way;
    so are the shared arguments of a run (compare's problem) from its first task on that worker."""
    with parallel.using(client):
        before = dict(parallel.run_tasks(frozen_objects, [0, 1], ["a", "b"]))
        shared = [[k] for k in range(5000)]
        after = dict(parallel.run_tasks(frozen_objects, [0, 1], ["a", "b"], shared=(shared,)))
    assert min(before.values()) > 10_000    # numpy, dask, fgcal's solvers: ~110,000 objects at the worker's start
    assert set(after) == set(before) and all(after[p] >= before[p] + 5000 for p in before), (before, after)


IDLE_RUNS = []


def note_idle() -> None:
    IDLE_RUNS.append(os.getpid())


def idle_runs(_x: int) -> tuple[int, int]:
    return os.getpid(), len(IDLE_RUNS)


def test_a_worker_with_nothing_left_in_its_stage_runs_the_idle_task_once(client):
    with parallel.using(client, idle=note_idle) as ex:
        assert parallel.run_tasks(add, [1], ["one"], shared=(1,)) == [2]     # 2 workers, 1 task
        assert parallel.run_tasks(add, [2], ["two"], shared=(1,)) == [3]
        assert len(ex.warmed) == 2                                           # once per worker, not per stage
        for f in ex.warmed.values():
            assert f.result() is None
        runs = dict(parallel.run_tasks(idle_runs, [0, 1], ["a", "b"]))
    assert len(runs) == 2 and set(runs.values()) == {1}, runs
    with parallel.using(client) as ex:                                       # none given: nothing extra runs
        parallel.run_tasks(add, [1], ["one"], shared=(1,))
        assert ex.warmed == {}


@pytest.mark.parametrize("where", ["serial", "cluster"])
def test_a_failing_task_is_named_and_keeps_its_class(client, where: str):
    c = client if where == "cluster" else None
    outcomes = parallel.map_tasks(fail_on_three, [1, 2, 3, 4], ["fold 1", "fold 2", "fold 3", "fold 4"], client=c)
    assert [o.ok for o in outcomes] == [True, True, False, False] and outcomes[1].value == 2
    assert isinstance(outcomes[2].error, SolveError) and str(outcomes[2].error) == "fold 3: the graph did not converge"
    assert isinstance(outcomes[3].error, ValueError) and "(fgcal task fold 4)" in outcomes[3].error.__notes__
    with pytest.raises(SolveError, match="^fold 3: the graph did not converge$"):
        parallel.run_tasks(fail_on_three, [1, 3, 2], ["fold 1", "fold 3", "fold 2"], client=c)
    with pytest.raises(InputError, match="2 names for 3 inputs"):
        parallel.map_tasks(square, [1, 2, 3], ["a", "b"], shared=(0,), client=c)


def test_the_local_cluster_keeps_every_broadcast_copy(client):
    """dask's active memory manager would drop all but one copy of the broadcast inputs within 2 s: a worker that
    died holding the last one would take them along (its task then cancelled, not run again)."""
    assert client.amm.running() is False


def test_a_worker_that_dies_has_its_task_run_again(client, tmp_path: Path):
    marker = tmp_path / "died"
    assert parallel.run_tasks(die_once, [0, 1, 2], ["a", "b", "c"], shared=(str(marker),), client=client) == \
        [0, 10, 20]
    assert marker.read_text() == "died once"                 # it did die, and the nanny's new worker ran it


# one BLAS thread in this process as in the workers (and the CLI): a 7-pose staged solve is ill-conditioned enough
# that a multi-threaded reduction's last bits change its answer
@threadpool_limits.wrap(limits=1, user_api="blas")
def test_bootstrap_learning_curve_and_select_model_match_the_serial_run(client):
    from fgcal.experiments.compare import compare, learning_curve
    from fgcal.io.robot_file import load_robot
    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.core.bootstrap import bootstrap
    from fgcal.solvers.core.model_selection import select_model
    from fgcal.solvers.pipeline import SolveOptions, solve_problem
    from tests.scenes import small_scene
    from tests.test_tracker import UR10, _synthetic

    rng = np.random.default_rng(2)
    scene, Q = small_scene(rng, n=11)
    problem = simulate_corner_problem(scene, Q, np.arange(11) < 8, rng, pixel_sigma_px=0.3)
    opts = SolveOptions.from_keywords(estimate_noise=False, outliers=None, compute_covariance=False)
    curves = [learning_curve(problem, (7,), seed=1, options=opts, client=c) for c in (None, client)]
    rows = [[{k: v for k, v in r.items() if k != "solve_s"} for r in c.rows] for c in curves]   # (a time)
    assert rows[0] == rows[1] and len(rows[0]) == 4 and curves[0].order == curves[1].order
    comps = [compare(problem, learning_curve_sizes=(7,), seed=1, options=opts, client=c) for c in (None, client)]
    crows = [[{k: v for k, v in r.items() if k != "solve_s"} for r in c.learning_curve.rows] for c in comps]
    assert crows[0] == crows[1] and len(crows[0]) == 4
    assert comps[0].runs.keys() == comps[1].runs.keys() == {"staged", "graph"}
    for m in ("staged", "graph"):      # the main solve (staged start, graph, staged verdict: separate tasks)
        assert comps[0].runs[m].accuracy == comps[1].runs[m].accuracy
        assert comps[0].runs[m].result.get_verdict().to_dict() == comps[1].runs[m].result.get_verdict().to_dict()
    graph = solve_problem(problem, "graph", options=opts)
    boots = [bootstrap(problem, graph, 2, _graph_solve, seed=4, client=c) for c in (None, client)]
    assert boots[0].summary() == boots[1].summary() and boots[0].n_runs == 2

    robot = load_robot(UR10)
    _, Qt, M, _, _ = _synthetic(robot, 40, 3, 1e-5, 5e-5)
    sels = [select_model(robot, Qt, M, np.arange(40), POSE, 1e-5, 2e-5, ("frames", "dh"), (0.1,), k=3,
                         blocked_joints=(1,), client=c) for c in (None, client)]
    assert sels[0].rows == sels[1].rows and sels[0].chosen_model == sels[1].chosen_model


def _graph_solve(p):
    from fgcal.solvers.pipeline import SolveOptions, solve_problem

    return solve_problem(p, "graph", options=SolveOptions.from_keywords(estimate_noise=False, outliers=None,
                                                                         compute_covariance=False))


# ---- fgcal solve-many on a cluster started by hand -------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def dask_scheduler(tmp_path: Path):
    """`dask scheduler` and one `dask worker` on the loopback interface (killed at the end)."""
    dask = Path(sys.executable).with_name("dask")
    if not dask.is_file():
        pytest.skip("the dask command line is not installed next to this Python")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    import fgcal

    # the workers import the fgcal under test (a checkout's, not whichever one the venv has installed)
    src = str(Path(fgcal.__file__).resolve().parents[1])
    path = os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": path}
    logs = [open(tmp_path / name, "w") for name in ("scheduler.log", "worker.log")]   # noqa: SIM115
    procs = [subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], stdout=logs[0], stderr=subprocess.STDOUT, cwd=tmp_path, env=env)]
    try:
        procs.append(subprocess.Popen([str(dask), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-nanny", "--no-dashboard", "--local-directory", str(tmp_path / "worker")],
                                      stdout=logs[1], stderr=subprocess.STDOUT, cwd=tmp_path, env=env))
        from distributed import Client

        deadline = time.monotonic() + 120
        with Client(address, timeout="120s", set_as_default=False) as c:
            while not c.scheduler_info()["workers"]:
                if time.monotonic() > deadline:
                    pytest.fail("the dask worker did not connect: " + (tmp_path / "worker.log").read_text()[-800:])
                time.sleep(0.2)
        yield address
    finally:
        for p in reversed(procs):   # one process each (no nanny): killing leaves no child behind, and is quick
            p.kill()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in logs:
            f.close()


def test_solve_many_on_a_scheduler_gives_the_serial_results(tmp_path: Path, dask_scheduler: str):
    import yaml

    from fgcal.cli.main import main

    config = str(Path(__file__).resolve().parents[1] / "configs" / "sim" / "paper_ur5_ram.yaml")
    data = []
    for seed in (1, 2, 3):
        d = tmp_path / f"cell{seed}"
        assert main(["simulate", config, "--out", str(d), "--mode", "corners", "--n-calibration", "8",
                     "--n-validation", "3", "--seed", str(seed), "-q"]) == 0
        data.append(str(d))
    plain = ["--no-estimate-noise", "--no-outlier-rejection"]          # one graph solve each: a quick test
    assert main(["solve-many", *data, "--out", str(tmp_path / "serial"), "-q", *plain]) == 0
    assert main(["solve-many", *data, "--out", str(tmp_path / "cluster"), "--scheduler", dask_scheduler, "-v",
                 *plain]) == 0
    for seed in (1, 2, 3):
        a, b = (yaml.safe_load((tmp_path / run / f"cell{seed}" / "calibration.yaml").read_text())
                for run in ("serial", "cluster"))
        for r in (a, b):
            r.pop("timings_s")
            r["metrics"] = {k: v for k, v in r["metrics"].items() if not k.endswith("_s")}
        assert a == b
    rows = (tmp_path / "cluster" / "summary.csv").read_text().splitlines()
    assert rows[0].startswith("name,dataset,verdict") and [r.split(",")[0] for r in rows[1:]] == \
        ["cell1", "cell2", "cell3"]
    assert (tmp_path / "cluster" / "summary.md").read_text().startswith("# fgcal solve-many")
    assert main(["solve-many", data[0], str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 1


def test_bad_cluster_options_are_one_line_errors():
    with pytest.raises(InputError, match=r"--scheduler tcp://127\.0\.0\.1:9: cannot connect"):
        with parallel.cluster(scheduler="tcp://127.0.0.1:9", timeout_s=1):
            pass
    with pytest.raises(InputError, match="workers must be >= 1, got 0"):
        with parallel.cluster(workers=0):
            pass


def test_workers_default_is_detection_on_every_core_and_solves_here():
    """One --workers: not given, detection gets the cores and the solves stay in this process (no LocalCluster);
    an explicit N is both (the same flag for solve, compare, select-model, solve-many and detect)."""
    from fgcal.cli.cluster import cpu_cores, solve_workers
    from fgcal.cli.main import build_parser

    parser = build_parser()
    for argv in (["compare", "d", "--out", "o"], ["solve", "d", "--out", "o"], ["select-model", "d"],
                 ["solve-many", "d", "--out", "o"], ["detect", "d"]):
        args = parser.parse_args(argv)
        assert args.workers == cpu_cores() and solve_workers(args) == 1, argv
        args = parser.parse_args([*argv, "--workers", "3"])
        assert args.workers == 3 and solve_workers(args) == 3, argv


def test_a_default_solve_detached_pickles():
    """What a task sends back must pickle: a default graph solve (noise rounds, outlier refit, CV choices) keeps
    GTSAM objects for later in-process work, and detach drops every one of them (the refit's robust start once
    slipped through and `make demo` failed on 2 workers)."""
    import pickle
    from dataclasses import replace

    from fgcal.sim.corners import simulate_corner_problem
    from fgcal.solvers.pipeline import solve_problem
    from fgcal.vision.observations import ImageCorners
    from tests.scenes import small_scene

    rng = np.random.default_rng(5)
    scene, Q = small_scene(rng, n=12)
    problem = simulate_corner_problem(scene, Q, np.arange(12) < 9, rng, pixel_sigma_px=0.3)
    obs = list(problem.observations)
    for i in problem.images_of(calibration=True):      # 10 % of the corners 2.5 px off: below the gate, refit
        o = obs[i]
        bad = rng.random(o.corners_px.shape[:2]) < 0.1
        obs[i] = ImageCorners(o.marker_ids, o.corners_px + 2.5 * bad[..., None], o.sigma_px)
    res = solve_problem(replace(problem, observations=obs), "graph")
    start = res.solve_state.refit_start
    assert start is not None and start.robust is not res, "no refit solve: the test no longer covers the case"
    sent = pickle.loads(pickle.dumps(res))       # pickling alone leaves the attachments behind
    assert res.in_process_attachments() == ["solve_state"] and sent.solve_state is None
    assert res.solve_state.refit_start is start                        # the sender keeps its own
    back = pickle.loads(pickle.dumps(parallel.detach(res)))
    assert back.converged == res.converged and np.array_equal(back.parameter_values, res.parameter_values)
    assert res.solve_state is None    # detach frees them in this process


def test_any_new_in_process_attachment_is_left_behind_when_pickled():
    """A solver that attaches a new private object (here a lock, which does not pickle) needs no list updated."""
    import pickle
    import threading

    from fgcal.records.result import CalibrationResult

    res = CalibrationResult(method="graph", setup="eye-in-hand", robot=None, robot_nominal=None, converged=True,
                            status="converged", message="")
    res._some_new_state = threading.Lock()      # noqa: SLF001
    res.message = "kept"
    back = pickle.loads(pickle.dumps(res))
    assert back._some_new_state is None and back.message == "kept"   # noqa: SLF001
    assert res.in_process_attachments() == ["_some_new_state"]


@pytest.mark.parametrize(("argv", "preload"), [
    (["compare", "ds", "--out", "r", "--workers", "2"], "compare"),
    (["select-model", "ds", "--workers=3", "-q"], "select_model"),
    (["compare", "ds", "--workers", "1"], None),
    (["compare", "ds", "--workers", "2", "--scheduler", "tcp://h:1"], None),
    (["compare", "ds", "--workers", "two"], None),
    (["solve", "ds", "--workers", "2"], None),
    ([], None),
])
def test_the_fork_server_starts_before_the_parser_only_for_local_workers(monkeypatch, capsys, argv, preload):
    from fgcal.cli import main

    started = []
    monkeypatch.setattr(parallel, "start_fork_server", lambda p=(): started.append(tuple(p)) or True)
    main._start_workers_from_argv(argv)
    if preload is not None:
        import importlib

        preload = importlib.import_module(f"fgcal.cli.cmd_{preload}").WORKER_PRELOAD
        assert preload[0] in ("fgcal.experiments.compare", "fgcal.solvers.core.model_selection")
    assert started == ([] if preload is None else [tuple(preload)])
    assert capsys.readouterr().err == ""      # a bad --workers is the real parser's to report


def test_the_fork_server_s_environment_is_dask_s_without_importing_distributed():
    code = ("import sys; from fgcal.solvers.core import parallel as p; a = p._pre_spawn_environ(); "
            "assert 'distributed' not in sys.modules; import distributed; print(a == p._pre_spawn_environ(), "
            "a.get('OMP_NUM_THREADS'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "1"]


def test_the_fork_server_s_environment_needs_dask_only_where_the_user_configured_it(tmp_path: Path):
    """No DASK_* variable and no dask YAML folder: distributed's defaults without importing dask (the server starts
    0.13 s sooner); a user's setting (a YAML file in DASK_CONFIG) is read through dask. The folders are dask's."""
    import dask.config

    dask_folders = [f for f in dask.config._get_paths() if os.path.isdir(f)]
    assert sorted(f for f in parallel._dask_config_sources() if not f.startswith("DASK_")) == sorted(dask_folders)
    code = ("import sys; from fgcal.solvers.core import parallel as p; a = p._pre_spawn_environ(); "
            "print('dask' in sys.modules, a.get('OMP_NUM_THREADS'), a.get('FGCAL_TEST_VAR'))")
    env = {k: v for k, v in os.environ.items() if not k.startswith("DASK_")}
    env["HOME"] = str(tmp_path)     # no ~/.config/dask
    if not any(f for f in dask_folders if not f.startswith(os.path.expanduser("~"))):    # e.g. no /etc/dask
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
        assert run.stdout.split() == ["False", "1", "None"]
    (tmp_path / "dask").mkdir()
    (tmp_path / "dask" / "nanny.yaml").write_text(
        "distributed:\n  nanny:\n    pre-spawn-environ:\n      FGCAL_TEST_VAR: '7'\n", encoding="utf-8")
    env["DASK_CONFIG"] = str(tmp_path / "dask")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert run.stdout.split() == ["True", "1", "7"]
