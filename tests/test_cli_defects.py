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
import warnings

import pytest
from tolerances import POSITION_ATOL, REFERENCE_TEST_OPTIONS, REFERENCE_TEST_RESOLUTION

from qpcom import cli
from qpcom.cli import EXIT_CHECK_FAILED, EXIT_INTERRUPTED, EXIT_MISSING_SOLVER, EXIT_USAGE, main
from qpcom.errors import InvalidInputError, QpcomWarning, UnknownNameError
from qpcom.harness import tables
from qpcom.harness.compare import compare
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


# --------------------------------------------------------------------------- adversarial probe
PINOCCHIO_MISSING = importlib.util.find_spec("pinocchio") is None


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    """A small saved arm3 run (compare.json as a dict) and its reference cache."""
    cache = tmp_path_factory.mktemp("cli-cache")
    out = tmp_path_factory.mktemp("cli-run")
    cmp = compare(
        ["arm3"],
        methods=["naive"],
        goals=3,
        finishes=["raw"],
        cache_dir=cache,
        resolution=REFERENCE_TEST_RESOLUTION,
        reference_options=REFERENCE_TEST_OPTIONS,
    )
    tables.write_tables(cmp, out)
    return json.loads((out / "compare.json").read_text(encoding="utf-8")), cache


def _set(doc, path, value):
    """``doc`` with the field at ``path`` (keys and indices) set to ``value``."""
    doc = json.loads(json.dumps(doc))
    *inner, last = path
    target = doc
    for key in inner:
        target = target[key]
    target[last] = value
    return doc


def _nested(depth):
    """``[[[...[0.0]...]]]``, ``depth`` lists deep (within the JSON decoder's limit)."""
    value: list = [0.0]
    for _ in range(depth):
        value = [value]
    return value


def _without_goal(doc):
    doc = json.loads(json.dumps(doc))
    del doc["points"][0]["goal"]
    return doc


_BAD_DOCUMENTS = {
    "binary": (b"\xb3\x00\xff\xfe" * 50, "utf-8"),
    "a list": (b"[1, 2]", "compare.json object"),
    "a string": (b'"x"', "compare.json object"),
    "another object": (b'{"a": 1}', "compare.json object"),
    "settings null": (lambda d: _set(d, ["settings"], None), "field settings:"),
    "references a list": (lambda d: _set(d, ["references"], []), "field references:"),
    "points a string": (lambda d: _set(d, ["points"], "zzz"), "field points:"),
    "q a string": (lambda d: _set(d, ["points", 0, "q"], "abc"), "field points[0].q:"),
    "q too short": (lambda d: _set(d, ["points", 0, "q"], [0.1]), "3 joint angles"),
    "goal of 3": (lambda d: _set(d, ["points", 0, "goal"], [1, 2, 3]), "points[0].goal"),
    "no goal": (_without_goal, "'goal'"),
    "steps a string": (lambda d: _set(d, ["points", 0, "steps"], "9"), "points[0].steps"),
    "unknown scenario": (
        lambda d: _set(d, ["points", 0, "scenario"], "nope"),
        "field points[0].scenario",
    ),
    "standing scenario": (
        lambda d: _set(d, ["settings", "scenarios"], ["talos-standing"]),
        "field settings.scenarios[0]",
    ),
    "bad saved resolution": (
        lambda d: _set(d, ["references", "arm3", "settings", "resolution"], "abc"),
        "field references.arm3.settings: resolution",
    ),
    "goals a string": (lambda d: _set(d, ["settings", "goals"], "many"), "settings.goals"),
    "q nested deep": (lambda d: _set(d, ["points", 0, "q"], _nested(900)), "points[0].q"),
}


@pytest.mark.parametrize("case", list(_BAD_DOCUMENTS))
def test_figures_on_a_malformed_compare_json_is_one_line_naming_file_and_field(
    case, saved_run, tmp_path, capsys
):
    """Item 1: a malformed compare.json is refused in one line (file and field), exit 2."""
    doc, cache = saved_run
    content, expected = _BAD_DOCUMENTS[case]
    if callable(content):
        content = json.dumps(content(doc)).encode()
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    code = main(["figures", str(path), "--out", str(tmp_path), "--cache", str(cache)])
    err = capsys.readouterr().err
    assert code == EXIT_USAGE, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("qpcom: "), err
    assert str(path) in err and expected in err, err
    assert "argument --" not in err  # no flag figures does not have (--scenario, --resolution)


def test_figures_on_a_document_with_nothing_to_draw_says_so(saved_run, tmp_path, capsys):
    doc, cache = saved_run
    empty = {**doc, "points": [], "outlines": [], "effector": [], "paths": []}
    path = tmp_path / "empty.json"
    path.write_text(json.dumps(empty), encoding="utf-8")
    assert main(["figures", str(path), "--out", str(tmp_path), "--cache", str(cache)]) == 2
    err = capsys.readouterr().err
    assert "nothing to draw" in err and str(path) in err, err


def test_figures_still_draws_a_well_formed_compare_json(saved_run, tmp_path, capsys):
    doc, cache = saved_run
    path = tmp_path / "compare.json"
    path.write_text(json.dumps(doc), encoding="utf-8")
    assert main(["figures", str(tmp_path), "--cache", str(cache)]) == 0
    assert "outline_arm3_radial.png" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["solve", "--max-iters", "0"], "--max-iters"),
        (["solve", "--goal", "nan", "nan"], "--goal"),
        (["interactive", "--gui", "tk", "--steps-per-frame", "0"], "--steps-per-frame"),
        pytest.param(
            ["interactive", "--gui", "tk", "--scenario", "talos-standing"],
            "--scenario",
            marks=pytest.mark.skipif(PINOCCHIO_MISSING, reason="needs the robots extra"),
        ),
    ],
)
def test_errors_name_the_subcommands_flag(argv, flag, capsys):
    """Item 2: ``--max-iters``, not ``max_iters``; ``--scenario``, not ``sc``."""
    assert main(argv) == EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"qpcom: argument {flag}: "), err


def test_flag_map_holds_only_each_subcommands_own_flags():
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    for command, flags in cli._FLAGS.items():
        options = {s for a in sub.choices[command]._actions for s in a.option_strings}
        assert set(flags.values()) <= options, command
    resolution = InvalidInputError("resolution: expected an integer >= 16, got 5")
    assert cli._flag_message(resolution, "compare") == ("--resolution", resolution.args[0][12:])
    assert cli._flag_message(resolution, "figures") is None
    unknown = UnknownNameError("scenario", "nope", ["arm3"])
    assert cli._flag_message(unknown, "figures") is None
    assert cli._flag_message(unknown, "solve") == ("--scenario", str(unknown))


@pytest.mark.parametrize("jobs", [1, 2])
def test_cli_warnings_are_one_line(tmp_path, jobs):
    """Item 3: a CacheWarning (the cache is a regular file) prints as ``qpcom: warning:``,
    also from the worker processes that build the references (``--jobs 2``: they printed
    Python's two-line form, spawned processes do not inherit the format)."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code = (
        "import sys; from qpcom import cli; "
        f"cli.REFERENCE_OPTIONS.update({REFERENCE_TEST_OPTIONS!r}); "
        "sys.exit(cli.main(sys.argv[1:]))"
    )
    names = "arm3" if jobs == 1 else "arm3,arm20"
    argv = ["compare", "--quiet", "--scenario", names, "--method", "naive", "--goals", "3"]
    argv += ["--finish", "raw", "--resolution", str(REFERENCE_TEST_RESOLUTION)]
    argv += ["--cache", str(blocker), "--jobs", str(jobs)]
    proc = subprocess.run(
        [sys.executable, "-c", code, *argv],
        capture_output=True,
        text=True,
        env=dict(os.environ, OPENBLAS_NUM_THREADS="1"),
        timeout=300,
    )
    lines = proc.stderr.strip().splitlines()
    assert any(s.startswith("qpcom: warning: ") and "cache" in s for s in lines), proc.stderr
    assert all(s.startswith("qpcom") for s in lines), proc.stderr  # no source line
    assert "CacheWarning" not in proc.stderr and ".py:" not in proc.stderr, proc.stderr


@pytest.mark.parametrize("fails", [False, True])
def test_cli_warning_format_is_the_clis_only_while_it_runs(fails, monkeypatch, capsys):
    seen = []
    before = warnings.formatwarning

    def run(args):
        seen.append(warnings.formatwarning("two\nlines", QpcomWarning, "x.py", 7, "code"))
        if fails:
            raise InvalidInputError("x: expected y, got z")
        return 0

    monkeypatch.setattr(cli, "_run_scenarios", run)
    assert main(["scenarios"]) == (EXIT_USAGE if fails else 0)
    assert seen == ["qpcom: warning: two lines\n"]
    assert warnings.formatwarning is before  # library users keep theirs
    assert "x.py" in warnings.formatwarning("m", QpcomWarning, "x.py", 7, "code")


@pytest.mark.parametrize(
    ("name", "table"),
    [
        ("arm3", "effector"),
        ("arm3", "paths"),
        ("two-link", "outlines"),
        ("two-link", "points"),
        ("two-link", "paths"),
        ("chain16", "outlines"),
        ("chain16", "effector"),
        ("talos-standing", "effector"),
        ("talos-standing", "outlines"),
    ],
)
def test_csv_table_the_scenario_does_not_have_is_refused(name, table, monkeypatch, capsys):
    """Item 4: ``--table`` must name a table the run has, before anything runs."""
    monkeypatch.setattr(cli, "compare", _unreachable)
    monkeypatch.setattr(cli, "compare_spatial", _unreachable)
    argv = ["compare", "--quiet", "--format", "csv", "--scenario", name, "--table", table]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == EXIT_USAGE
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "argument --table" in last and table in last and name in last, last


def test_table_without_csv_is_refused(monkeypatch, capsys):
    monkeypatch.setattr(cli, "compare", _unreachable)
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--scenario", "chain16", "--table", "paths"])
    assert exc.value.code == EXIT_USAGE
    assert "argument --table" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra", [["--resolution", "0"], ["--cache", "/nonexistent/x/y"], ["--jobs", "2"]]
)
def test_reference_options_are_refused_for_standing_figures_alone(extra, monkeypatch, capsys):
    """Item 4: the reference raster's options do nothing for standing figures."""
    monkeypatch.setattr(cli, "compare_spatial", _unreachable)
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--scenario", "talos-standing", *extra])
    assert exc.value.code == EXIT_USAGE
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {extra[0]}" in last and "planar" in last, last


def test_reference_options_apply_when_a_planar_scenario_runs_too(monkeypatch):
    monkeypatch.setattr(cli, "compare_spatial", _interrupt)  # the checks passed
    argv = ["compare", "--quiet", "--scenario", "arm3,talos-standing", "--resolution", "24"]
    assert main(argv) == EXIT_INTERRUPTED


@pytest.mark.parametrize("extra", [["--radius", "2"], ["--inside", "1"]])
def test_ground_goal_options_are_refused_without_a_standing_figure(extra, monkeypatch, capsys):
    monkeypatch.setattr(cli, "compare", _unreachable)
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", "--scenario", "arm3", *extra])
    assert exc.value.code == EXIT_USAGE
    assert f"argument {extra[0]}" in capsys.readouterr().err


def test_solve_prints_a_standing_figure_joint_by_joint_in_its_units(capsys):
    """The posture line printed the 38 chart coordinates as "deg", the base's position in
    metres among them and no joint named; now the base (m, and its roll/pitch/yaw) and
    every joint by name."""
    pytest.importorskip("pinocchio")
    code = main(["solve", "--scenario", "talos-standing", "--goal", "1", "0"])
    assert code == 0
    out = capsys.readouterr().out
    base = next(s for s in out.splitlines() if s.startswith("base "))
    assert "root_joint: position (" in base and ") m, roll/pitch/yaw (" in base
    joints = next(s for s in out.splitlines() if s.startswith("joints "))
    assert "leg_left_4_joint " in joints and "arm_right_7_joint " in joints
    assert "posture " not in out


def test_interactive_without_tornado_exits_3(monkeypatch, capsys):
    """A missing extra exits 3 as the README says (the WebAgg window's exited 2)."""
    import builtins

    real = builtins.__import__

    def no_tornado(name, *args, **kwargs):
        if name == "tornado" or name.startswith("tornado."):
            raise ImportError("No module named 'tornado'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tornado)
    code = main(["interactive", "--scenario", "arm20", "--gui", "webagg", "--port", "0"])
    assert code == 3
    assert "pip install 'qpcom[interactive]'" in capsys.readouterr().err


def test_an_extra_argument_gets_the_subcommands_usage(capsys):
    """``qpcom solve --goal 1 2 3`` printed the top-level usage; now solve's, exit 2."""
    with pytest.raises(SystemExit) as e:
        main(["solve", "--scenario", "arm3", "--goal", "1", "2", "3"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "usage: qpcom solve" in err and "unrecognized arguments: 3" in err
