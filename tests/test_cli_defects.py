"""Issue 12, the command line's edges: Ctrl-C, unwritable ``--out``, one hint table, the
interactive command's checks, ``solve``'s goal, posture, exit codes and JSON, and what
``--format csv`` covers."""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from tolerances import POSITION_ATOL, REFERENCE_TEST_OPTIONS, REFERENCE_TEST_RESOLUTION

from qpcom import cli
from qpcom.cli import EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_MISSING_SOLVER, EXIT_USAGE, main
from qpcom.harness import tables
from qpcom.methods.qp.backends import DEFAULT_BACKEND

HIGHS_MISSING = importlib.util.find_spec("highspy") is None


def _interrupt(*args, **kwargs):
    raise KeyboardInterrupt


def _unreachable(*args, **kwargs):
    raise AssertionError("the computation started before the check")


# --------------------------------------------------------------------------- item 7: Ctrl-C
@pytest.mark.parametrize(
    ("argv", "target"),
    [
        (["compare", "--quiet", "--scenario", "two-link"], "compare"),
        (["figures", "somewhere"], "load_comparison"),
        (["interactive", "--gui", "tk"], "launch_interactive"),
        (["solve"], "solve"),
        (["scenarios"], "SCENARIOS"),
    ],
)
def test_ctrl_c_prints_one_line_and_exits_130(argv, target, monkeypatch, capsys):
    monkeypatch.setattr(cli, target, {"x": _interrupt} if target == "SCENARIOS" else _interrupt)
    assert main(argv) == EXIT_INTERRUPTED == 130
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "interrupted" in err


@pytest.mark.parametrize("delay", [0.005, 0.02, 2.0])
def test_ctrl_c_during_parallel_reference_builds(tmp_path, delay):
    """A real SIGINT while two references build in worker processes: one line, exit 130.

    Also while the workers start (a few ms after the announcement): a Ctrl-C there used
    to be ignored (the builds ran on, exit 0), or to leave a half-started worker printing
    a traceback.
    """
    env = dict(os.environ, QPCOM_CACHE=str(tmp_path / "cache"))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "qpcom",
            "compare",
            "--scenario",
            "arm3,arm20",
            "--method",
            "naive",
            "--goals",
            "3",
            "--resolution",
            "64",
            "--jobs",
            "2",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    assert proc.stderr is not None
    announced = proc.stderr.readline()  # the announcement comes before any build starts
    assert "reference" in announced and "building" in announced, announced
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    rest = proc.stderr.read()
    assert proc.wait(timeout=60) == 130
    assert "Traceback" not in rest and "KeyboardInterrupt" not in rest, rest
    assert rest.strip().splitlines()[-1] == "qpcom: interrupted"


# --------------------------------------------------------------------------- item 8: --out
def test_out_under_a_file_is_refused_before_the_computation(tmp_path, monkeypatch, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setattr(cli, "compare", _unreachable)  # must not be reached
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--out", str(blocker / "sub")])
    assert exc.value.code == EXIT_USAGE
    assert "argument --out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--out", str(blocker)])
    assert exc.value.code == EXIT_USAGE


def test_read_only_out_is_refused_before_the_computation(tmp_path, monkeypatch, capsys):
    """Tests run as root, which ignores mode bits: the probe's file creation is made to fail."""

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(cli.tempfile, "mkstemp", refuse)
    monkeypatch.setattr(cli, "compare", _unreachable)
    monkeypatch.setattr(cli, "load_comparison", _unreachable)
    monkeypatch.setattr(cli, "launch_interactive", _unreachable)
    for argv in (
        ["compare", "--quiet", "--out", str(tmp_path)],
        ["figures", str(tmp_path), "--out", str(tmp_path)],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == EXIT_USAGE
        err = capsys.readouterr().err
        assert "argument --out" in err and "Permission denied" in err, err
    with pytest.raises(SystemExit) as exc:
        main(["interactive", "--out-dir", str(tmp_path)])
    assert exc.value.code == EXIT_USAGE
    assert "argument --out-dir" in capsys.readouterr().err


# --------------------------------------------------------------------------- item 10: messages
def test_no_doubled_prefix(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--scenario", "arm3", "--method", "naive", "--resolution", "5"])
    assert exc.value.code == EXIT_USAGE
    err = capsys.readouterr().err
    assert "argument --resolution: expected an integer >= 16, got 5" in err, err
    assert "resolution: resolution" not in err and "--resolution: resolution:" not in err


@pytest.mark.skipif(not HIGHS_MISSING, reason="highspy is installed")
@pytest.mark.parametrize(
    "argv",
    [
        ["compare", "--quiet", "--method", "qp", "--backend", "qpsolvers:highs"],
        ["compare", "--quiet", "--method", "qp", "--backend", "highs"],
        ["solve", "--method", "qp", "--backend", "qpsolvers:highs"],
        ["interactive", "--method", "qp", "--backend", "qpsolvers:highs", "--gui", "webagg"],
    ],
)
def test_missing_solver_hint_is_the_pip_package(argv, monkeypatch, capsys):
    monkeypatch.setattr(cli, "launch_interactive", _unreachable)  # must not be reached
    assert main(argv) == EXIT_MISSING_SOLVER
    err = capsys.readouterr().err
    assert "pip install highspy" in err, err
    assert "pip install highs`" not in err and "pip install highs)" not in err


def test_unknown_backend_lists_every_known_solver(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--quiet", "--method", "qp", "--backend", "nosuch"])
    err = capsys.readouterr().err
    for name in ("quadprog", "clarabel", "piqp", "proxsuite", "osqp", "daqp"):
        assert name in err


# --------------------------------------------------------------------------- item 11: interactive
@pytest.mark.parametrize("port", ["99999", "-1", "65536", "http"])
def test_interactive_invalid_port_exits_2(port, monkeypatch, capsys):
    monkeypatch.setattr(cli, "launch_interactive", _unreachable)
    with pytest.raises(SystemExit) as exc:
        main(["interactive", "--gui", "webagg", "--port", port])
    assert exc.value.code == EXIT_USAGE
    assert "argument --port" in capsys.readouterr().err


@pytest.mark.parametrize("address", ["no such host!", "203.0.113.7", "999.1.1.1"])
def test_interactive_bad_address_exits_2_naming_address(address, monkeypatch, capsys):
    monkeypatch.setattr(cli, "launch_interactive", _unreachable)
    with pytest.raises(SystemExit) as exc:
        main(["interactive", "--gui", "webagg", "--address", address])
    assert exc.value.code == EXIT_USAGE
    last = capsys.readouterr().err.strip().splitlines()[-1]  # after the usage lines
    assert "argument --address" in last and "--port" not in last, last


def test_interactive_help_shows_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["interactive", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for default in ("arm20", "cic-active", "auto", "8988", "127.0.0.1", "3"):
        assert f"(default: {default})" in out, default


# --------------------------------------------------------------------------- item 12: solve
def test_solve_goal_moves_the_effector_task_of_two_link(capsys):
    assert main(["solve", "--scenario", "two-link", "--goal", "0", "3", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["goal"] == [0.0, 3.0] and doc["task"] == "effector"
    # theta1 in [90, 180] deg, reach 2: the nearest point to (0, 3) is (0, 2)
    assert abs(doc["point"][0]) <= POSITION_ATOL and abs(doc["point"][1] - 2.0) <= POSITION_ATOL


def test_solve_prints_the_posture_wrapped(capsys):
    main(["solve", "--scenario", "two-link"])
    out = capsys.readouterr().out
    line = next(s for s in out.splitlines() if s.startswith("posture"))
    values = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?", line)]
    assert values and all(-180.0 < v <= 180.0 for v in values), line


def test_solve_stalled_and_max_iters_exit_alike(capsys):
    code = main(["solve", "--scenario", "arm3", "--method", "naive", "--no-finish", "--json"])
    assert json.loads(capsys.readouterr().out)["status"] == "stalled"
    assert code == EXIT_CHECK_FAILED
    code = main(["solve", "--scenario", "arm3", "--max-iters", "1", "--json"])
    assert json.loads(capsys.readouterr().out)["status"] == "max_iters"
    assert code == EXIT_CHECK_FAILED
    with pytest.raises(SystemExit):
        main(["solve", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "stalled" in help_text and "max_iters" in help_text


def test_solve_json_names_the_backend_used(capsys):
    assert main(["solve", "--scenario", "arm3", "--method", "qp", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["backend"] == DEFAULT_BACKEND
    assert main(["solve", "--scenario", "arm3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["backend"] is None  # not a QP method


# --------------------------------------------------------------------------- item 13: formats
def test_csv_on_an_effector_scenario_is_the_effector_table(capsys):
    assert main(["compare", "--quiet", "--format", "csv", "--scenario", "two-link"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert rows and list(rows[0]) == tables.EFFECTOR_COLUMNS
    assert {r["scenario"] for r in rows} == {"two-link"}


def test_csv_table_can_be_chosen(capsys):
    argv = ["compare", "--quiet", "--format", "csv", "--scenario", "chain16", "--method", "naive"]
    assert main([*argv, "--table", "paths"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert rows and list(rows[0]) == tables.PATH_COLUMNS
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "--table" in help_text and "csv" in help_text and "one table" in help_text


def test_concave_with_few_goals_says_why(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(cli, "REFERENCE_OPTIONS", REFERENCE_TEST_OPTIONS)
    argv = ["compare", "--quiet", "--scenario", "arm3", "--method", "cic-active"]
    argv += ["--protocol", "concave", "--goals", "3", "--finish", "newton"]
    argv += ["--resolution", str(REFERENCE_TEST_RESOLUTION), "--cache", str(tmp_path)]
    main(argv)
    err = capsys.readouterr().err
    assert "concave" in err and "--goals 3" in err and "doubly curved" in err, err


def test_standing_scenarios_without_the_robots_extra(monkeypatch, capsys):
    """Without Pinocchio: the listing says what to install, a standing compare exits 3."""
    import qpcom.scenarios
    from qpcom.cli import main
    from qpcom.errors import OptionalDependencyError

    def missing():
        raise OptionalDependencyError(
            "pinocchio is needed for spatial models: pip install 'qpcom[robots]'"
        )

    monkeypatch.setattr(qpcom.scenarios, "load_pinocchio", missing)
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    assert "arm20" in out and "talos-standing" in out and "qpcom[robots]" in out
    assert main(["compare", "--scenario", "talos-standing", "--goals", "4"]) == 3
    assert "qpcom[robots]" in capsys.readouterr().err
