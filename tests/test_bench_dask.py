"""fgposer bench on a Dask cluster: the same results as local processes, and a scheduler
that does not answer, or dask that is not installed, as one line."""

import faulthandler
import socket
import sys
from dataclasses import replace
from os.path import relpath

import pytest
from conftest import SHARED_DATA

from fgposer.bench import dask_client, run_suite, suite
from fgposer.cli import main
from fgposer.errors import FgposerError

WATCHDOG_S = 300  # a hung cluster ends the test run with every thread's traceback


def _quick_subset(data_dir):
    """The bench's quick subset, cut short to a few seconds a sequence: its walk at 7 s (the
    shortest a walk can be) and, of its clips (there when ../shared/data is), the shorter one,
    the jog; each run by ``full`` alone."""
    seqs = suite(data_dir, quick=True)
    walk = replace(seqs[0], name="walk-circle-7s", motion="walk:circle:7")
    jog = [s for s in seqs[1:] if s.name == "run_jog_cmu16_36"]
    return [replace(s, methods=(("full", None),)) for s in [walk, *jog]]


def _without_timing(result: dict) -> dict:
    """A sequence's result without the solver's wall-clock times (they vary run to run)."""
    return {**result, "methods": {m: {k: v for k, v in doc.items() if k != "speed"}
                                  for m, doc in result["methods"].items()}}


def _unused_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.slow  # a 2-worker cluster started, and the subset run twice: ~60 s
def test_a_local_dask_cluster_gives_what_local_processes_give(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=True)
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None) as cluster:
            # the workers started in the old working folder: a relative clip path given
            # here resolves on them only if run_suite hands them absolute paths
            monkeypatch.chdir(tmp_path)
            seqs = _quick_subset(relpath(SHARED_DATA, tmp_path))
            with dask_client(cluster.scheduler_address, timeout_s=30) as client:
                on_dask = run_suite(seqs, tmp_path / "cache-dask", executor=client)
        local = run_suite(seqs, tmp_path / "cache-local", jobs=2)
    finally:
        faulthandler.cancel_dump_traceback_later()
    assert [r["sequence"] for r in on_dask.results] == [s.name for s in seqs]
    for got, want in zip(on_dask.results, local.results, strict=True):
        assert _without_timing(got) == _without_timing(want)


def test_a_scheduler_that_does_not_answer_is_one_line(tmp_path, capsys):
    pytest.importorskip("distributed")
    address = f"tcp://127.0.0.1:{_unused_port()}"
    code = main(["bench", "--quick", "--scheduler", address, "--scheduler-timeout", "1",
                 "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert err.startswith(f"fgposer bench: error: Dask scheduler {address!r}")
    assert "dask scheduler" in err and "\n" not in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_without_dask_the_error_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed now fails
    with pytest.raises(FgposerError, match=r"pip install 'fgposer\[dask\]'"):
        dask_client("tcp://127.0.0.1:8786")
