"""Sweeps on a real Dask cluster (loopback, two worker processes): the same numbers as a
serial run, failed runs kept apart with their parameters, and where each run ran."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from compatcloud.errors import InputError, SweepError
from compatcloud.workflow.cli import PARTIAL_EXIT, main
from compatcloud.workflow.report import as_json_ready
from compatcloud.workflow.runner import plan_scene, run_plan
from compatcloud.workflow.scene import load_scene
from compatcloud.workflow.study import advect_study, diffusion_run, diffusion_study
from compatcloud.workflow.sweep import BLAS_VARIABLES, connect, local_cluster_shape, run_sweep

distributed = pytest.importorskip("distributed")

TIMING_KEYS = (
    "seconds",
    "total_seconds",
    "diffusion_seconds",
    "peak_memory",
    "peak_memory_bytes",
    "worker",
)

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


@pytest.fixture(scope="module")
def client():
    """Two single-threaded worker processes on 127.0.0.1; a task that kills its worker
    fails at once (allowed-failures 0) instead of being retried on the other."""
    import dask

    environment = dict(os.environ)  # the nanny writes its pre-spawn variables here
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
            env={"RAYON_NUM_THREADS": "1"},
        )
    with cluster, distributed.Client(cluster) as c:
        yield c
    os.environ.clear()
    os.environ.update(environment)


def _numbers(runs: list[dict]) -> list[dict]:
    """The runs without what legitimately differs between two runs: times and place."""
    return [{k: v for k, v in r.items() if k not in TIMING_KEYS} for r in runs]


def _as_read(runs: list[dict]) -> list[dict]:
    """The numbers of the runs as the CLI's JSON holds them."""
    return json.loads(json.dumps(as_json_ready(_numbers(runs))))


def _check_places(runs: list[dict], client) -> None:
    workers = set(client.scheduler_info()["workers"])
    for r in runs:
        assert r["worker"]["address"] in workers
        assert r["worker"]["host"] == socket.gethostname()
        assert r["worker"]["pid"] != os.getpid()


def test_diffusion_study_on_the_cluster_gives_the_serial_numbers(client):
    options = {"methods": ("uncorrected", "corrected", "adapted"), "tol": 3.0, "seed": 1}
    serial = diffusion_study([10, 13, 16], progress=False, **options)
    remote = diffusion_study([10, 13, 16], progress=False, scheduler=client, **options)
    assert len(remote["runs"]) == 9 and not remote["failures"]
    np.testing.assert_equal(_numbers(remote["runs"]), _numbers(serial["runs"]))
    assert remote["orders"] == serial["orders"]
    assert remote["defect_orders"] == serial["defect_orders"]
    _check_places(remote["runs"], client)
    assert remote["scheduler"] == {
        "kind": "client",
        "address": client.scheduler.address,
        "workers": 2,
        "rayon_threads": None,
    }
    assert serial["scheduler"]["kind"] == "serial"
    assert all(r["worker"] == {"address": None, "host": socket.gethostname(), "pid": os.getpid()}
               for r in serial["runs"])  # fmt: skip


def test_the_multigrid_solve_gives_the_serial_numbers_too(client):
    # pyamg's default estimated a spectral radius from an unseeded random vector: the cg
    # solution then differed in its last bits between processes
    serial = diffusion_study([14, 18], solver="cg", progress=False)
    remote = diffusion_study([14, 18], solver="cg", progress=False, scheduler=client)
    np.testing.assert_equal(_numbers(remote["runs"]), _numbers(serial["runs"]))


def test_advect_study_on_the_cluster_gives_the_serial_numbers_and_clouds(client):
    args = ([10, 12], [0.0, 0.01, 0.03])
    options = {"scaled": [0.1], "t_end": 0.1, "diffusion": True, "progress": False}
    serial = advect_study(*args, **options)
    remote = advect_study(*args, scheduler=client, **options)
    assert len(remote["runs"]) == 8 and not remote["failures"]
    np.testing.assert_equal(_numbers(remote["runs"]), _numbers(serial["runs"]))
    np.testing.assert_equal(remote["fit"], serial["fit"])
    assert np.isfinite(remote["fit"]["defect"]["a"])
    assert remote["clouds"].keys() == serial["clouds"].keys()
    for key, cloud in remote["clouds"].items():
        np.testing.assert_array_equal(cloud.points, serial["clouds"][key].points)
    _check_places(remote["runs"], client)


def test_a_scene_runs_its_sweep_on_the_cluster(client):
    # the disc's cloud recipe travels to the workers; the numbers are the serial ones
    overrides = ["cloud.n=[12,16]", "outputs.table=false", "outputs.json=false"]
    overrides += ["outputs.plot=false"]
    plan = plan_scene(load_scene(EXAMPLES / "disc.toml", overrides=overrides))
    serial = run_plan(plan, progress=False)
    remote = run_plan(plan, progress=False, scheduler=client)
    assert len(remote["runs"]) == 4 and not remote["failures"]
    np.testing.assert_equal(_numbers(remote["runs"]), _numbers(serial["runs"]))
    assert remote["orders"] == serial["orders"] and remote["scheduler"]["kind"] == "client"
    _check_places(remote["runs"], client)


def test_scene_cli_on_a_cluster_writes_each_runs_vtk_here(client, tmp_path, capsys):
    overrides = ["cloud.n=[10,12]", "advection.gammas=[0,0.03]", "advection.scaled=[]"]
    overrides += ["advection.t_end=0.1", 'outputs.vtk="vtk/tg"', "outputs.plot=false"]
    overrides += ["outputs.cloud_plot=false"]
    argv = ["run", str(EXAMPLES / "taylor_green.toml"), "--reduced", "--out", str(tmp_path)]
    argv += [arg for o in overrides for arg in ("--set", o)]
    assert main([*argv, "--quiet", "--scheduler", client.scheduler.address]) == 0
    capsys.readouterr()
    data = json.loads((tmp_path / "taylor_green.json").read_text())
    assert data["scheduler"]["kind"] == "address" and len(data["runs"]) == 4
    _check_places(data["runs"], client)  # the runs ran on the workers,
    for run in data["runs"]:  # the series were written by this process from their snapshots
        assert Path(run["vtk"]).is_file() and Path(run["vtk"]).parent == tmp_path / "vtk"
    names = {p.name for p in (tmp_path / "vtk").glob("*.pvd")}
    assert names == {f"tg_n{n}_gamma{g}.pvd" for g in ("0", "0.03") for n in (10, 12)}


def test_a_failed_run_is_reported_with_its_parameters_and_the_others_are_kept(client):
    jobs = [{"n": 10}, {"n": 12, "method": "adapted", "tol": -1.0}, {"n": 14}]
    sweep = run_sweep(diffusion_run, jobs, scheduler=client, progress=False)
    assert [r["n"] for r in sweep.records] == [10, 14]  # in the order of the jobs
    np.testing.assert_equal(
        _numbers(sweep.records), _numbers([diffusion_run(10), diffusion_run(14)])
    )
    (failure,) = sweep.failures
    assert failure["index"] == 1 and failure["parameters"] == jobs[1]
    assert failure["type"] == "InputError" and "tol" in failure["error"]
    assert "Traceback" in failure["traceback"]
    assert failure["worker"]["address"] in client.scheduler_info()["workers"]


def test_every_run_failing_raises_with_the_failures(client):
    with pytest.raises(SweepError, match="every one of the 2 runs failed.*hfac") as caught:
        diffusion_study([10, 12], hfac=-1.0, scheduler=client, progress=False)
    assert [f["parameters"]["n"] for f in caught.value.failures] == [10, 12]


def test_cli_on_an_existing_cluster_records_failures_and_workers(client, tmp_path, capsys):
    # a scene is checked before any run, so the failures are numerical ones: with h = dx,
    # this random cloud at n = 10 has nodes where R1 cannot be built (DegenerateNodesError)
    out = tmp_path / "runs.json"
    cloud = ["--cloud", "random", "--seed", "2", "--hfac", "1.0"]
    argv = ["diffusion", "--n", "10,12", "--method", "uncorrected,corrected", *cloud]
    argv += ["--scheduler", client.scheduler.address, "--json", str(out), "--quiet"]
    assert main(argv) == PARTIAL_EXIT
    captured = capsys.readouterr()
    assert "error: 2 runs failed (listed above)" in captured.err
    printed = captured.out
    assert "failed run 0 (method=uncorrected n=10) on tcp://127.0.0.1:" in printed
    assert "DegenerateNodesError: R1 renormalisation B_i" in printed
    data = json.loads(out.read_text())
    assert data["scheduler"]["kind"] == "address"
    assert [(f["index"], f["parameters"]["n"]) for f in data["failures"]] == [(0, 10), (2, 10)]
    assert all(f["type"] == "DegenerateNodesError" for f in data["failures"])
    _check_places(data["runs"], client)
    options = {"hfac": 1.0, "interior": "random", "seed": 2}
    serial = diffusion_study([10, 12], methods=("uncorrected", "corrected"), **options)
    assert [f["index"] for f in serial["failures"]] == [0, 2]
    np.testing.assert_equal(_numbers(data["runs"]), _as_read(serial["runs"]))


def test_a_worker_that_dies_is_a_failure_and_the_cluster_goes_on(client):
    with pytest.raises(SweepError, match="KilledWorker") as caught:
        run_sweep(sys.exit, [{}], scheduler=client, progress=False)  # SystemExit kills it
    (failure,) = caught.value.failures
    assert failure["type"] == "KilledWorker" and failure["worker"]["address"] is None
    after = run_sweep(diffusion_run, [{"n": 10}, {"n": 12}], scheduler=client, progress=False)
    assert [r["n"] for r in after.records] == [10, 12] and not after.failures


def test_a_short_local_sweep_stays_in_this_process():
    """A cluster takes seconds to start: runs that end within LOCAL_AFTER_SECONDS never
    wait for one."""
    sweep = run_sweep(diffusion_run, [{"n": 10}, {"n": 12}], scheduler="local", progress=False)
    assert sweep.scheduler["kind"] == "serial"
    assert [r["worker"]["pid"] for r in sweep.records] == [os.getpid()] * 2


def test_default_cli_runs_on_a_local_cluster_quietly(tmp_path):
    # the command as a user runs it: a cluster of processes spawned from a fresh
    # interpreter, and nothing from Dask on stderr; with LOCAL_AFTER_SECONDS = 0 the
    # cluster starts at once and takes every run
    out = tmp_path / "runs.json"
    argv = ["diffusion", "--n", "10,12", "--json", str(out)]
    code = (
        "import sys; import compatcloud.workflow.sweep as sweep; sweep.LOCAL_AFTER_SECONDS = 0.0;"
        "from compatcloud.workflow.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    result = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True
    )
    assert result.stderr == "" and "fitted order" in result.stdout
    data = json.loads(out.read_text())
    assert data["scheduler"]["kind"] == "local" and data["scheduler"]["serial_runs"] == 0
    assert data["scheduler"]["workers"] == min(2, os.cpu_count())
    places = [r["worker"] for r in data["runs"]]
    assert all(p["address"].startswith("tcp://127.0.0.1:") for p in places)
    assert all(isinstance(p["pid"], int) and p["host"] == socket.gethostname() for p in places)
    np.testing.assert_equal(_numbers(data["runs"]), _as_read(diffusion_study([10, 12])["runs"]))


def test_a_local_cluster_shares_the_cores_and_leaves_this_process_alone(monkeypatch):
    from dask.system import CPU_COUNT

    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")  # what this process sets is kept
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    before = dict(os.environ)
    names = ("RAYON_NUM_THREADS", *BLAS_VARIABLES)
    with connect("local", 2) as (client, where):
        environments = client.run(lambda: {k: os.environ.get(k) for k in names})
        pids = client.run(os.getpid)
    assert dict(os.environ) == before  # the nanny's pre-spawn variables are undone
    workers, threads = local_cluster_shape(2, CPU_COUNT)
    assert where["kind"] == "local" and where["workers"] == workers == len(environments)
    assert where["rayon_threads"] == threads and os.getpid() not in pids.values()
    for environment in environments.values():
        assert environment["RAYON_NUM_THREADS"] == str(threads)
        assert [environment[k] for k in BLAS_VARIABLES] == ["1", "1", "2"]


def test_local_cluster_shape_shares_the_cores_out():
    assert local_cluster_shape(100, 16) == (16, 1)
    assert local_cluster_shape(3, 16) == (3, 5)
    assert local_cluster_shape(5, 2) == (2, 1)
    assert local_cluster_shape(1, 8) == (1, 8)


def test_a_scheduler_that_is_not_one_is_an_input_error():
    with pytest.raises(InputError, match="scheduler"):
        run_sweep(diffusion_run, [{"n": 10}], scheduler="lcal")


def test_a_serial_sweep_shows_each_run_and_its_stage(capsys):
    """The bar names the run and the stage it is in (a long correction is not a frozen
    bar), and the tolerance only of the adaptations, which use it."""
    diffusion_study([8], methods=["corrected", "adapted"], tol=1.0, progress=True, scheduler=None)
    err = capsys.readouterr().err
    for stage in ("cloud", "defect", "correction", "solve"):
        assert f"method=corrected n=8: {stage}" in err
    assert "method=adapted n=8 tol=1.0: adaptation" in err
    assert "method=corrected n=8 tol" not in err
