"""The ``qpcom`` command line: bad arguments exit 2 naming the argument, ``--help`` explains
the columns, ``--format json`` prints one JSON document with the required records."""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest
from conftest import ISSUE_POINT_FIELDS
from tolerances import REFERENCE_TEST_OPTIONS, REFERENCE_TEST_RESOLUTION

import qpcom
from qpcom import cli
from qpcom.cli import EXIT_CHECK_FAILED, EXIT_MISSING_SOLVER, EXIT_OK, EXIT_USAGE, main
from qpcom.harness import tables


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["--goals", "2"], "--goals"),
        (["--goals", "many"], "--goals"),
        (["--seed", "-1"], "--seed"),
        (["--scenario", "nope"], "--scenario"),
        (["--scenario", "arm3,nope"], "--scenario"),
        (["--method", "newton-raphson"], "--method"),
        (["--protocol", "spiral"], "--protocol"),
        (["--finish", "polish"], "--finish"),
        (["--format", "xml"], "--format"),
        (["--method", "qp", "--backend", "no-such-solver"], "--backend"),
        (["--method", "cic", "--backend", "osqp"], "--backend"),
    ],
)
def test_bad_arguments_exit_2_naming_the_argument(argv, flag, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--quiet", *argv])
    assert exc.value.code == EXIT_USAGE
    err = capsys.readouterr().err
    assert f"argument {flag}" in err


def test_missing_solver_exits_3(capsys):
    from qpcom.methods.qp import backends

    known = backends.available_backends()
    missing = [b for b, ok in known.items() if not ok]
    if not missing:
        pytest.skip("every known QP back end is installed")
    code = main(["compare", "--quiet", "--method", "qp", "--backend", missing[0]])
    assert code == EXIT_MISSING_SOLVER
    assert "not installed" in capsys.readouterr().err


def test_help_explains_every_column(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--help"])
    assert exc.value.code == EXIT_OK
    out = capsys.readouterr().out
    for _, header in tables.HEADLINE:
        if header not in ("scenario", "method", "backend", "protocol"):
            assert header.split()[0] in out, header
    for word in (
        "--scenario",
        "--method",
        "--backend",
        "--protocol",
        "--goals",
        "--out",
        "--format",
        "--seed",
        "--no-figures",
        "global error",
        "Hausdorff",
        "stationarity",
    ):
        assert word in out


def test_no_command_prints_help_and_exits_2(capsys):
    assert main([]) == EXIT_USAGE
    assert "compare" in capsys.readouterr().err


def test_json_format_is_one_document(tmp_path_factory, monkeypatch, capsys):
    cache = tmp_path_factory.mktemp("cli-cache")
    out = tmp_path_factory.mktemp("cli-out")
    monkeypatch.setattr(cli, "REFERENCE_OPTIONS", REFERENCE_TEST_OPTIONS)
    code = main(
        [
            "compare",
            "--quiet",
            "--format",
            "json",
            "--scenario",
            "arm3",
            "--scenario",
            "two-link",
            "--method",
            "cic-active,naive",
            "--goals",
            "3",
            "--cache",
            str(cache),
            "--resolution",
            str(REFERENCE_TEST_RESOLUTION),
            "--out",
            str(out),
            "--no-figures",
        ]
    )
    assert code == EXIT_OK
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["points"]) == 2 * 2 * 3  # methods x finishes x K
    required = ISSUE_POINT_FIELDS
    for p in doc["points"]:
        assert required <= set(p)
        assert p["scenario"] == "arm3" and p["protocol"] == "radial"
        assert p["status"] in {s.value for s in qpcom.Status}
    assert len(doc["outlines"]) == 4
    assert {r["method"] for r in doc["effector"]} == {"cic-active", "naive"}
    assert doc["environment"]["qpcom"] == qpcom.__version__
    written = {p.name for p in out.iterdir()}
    assert {"report.md", "outlines.csv", "points.csv", "compare.json"} <= written
    assert not any(name.endswith(".png") for name in written)  # --no-figures


def test_markdown_is_the_default_format(capsys):
    code = main(["compare", "--quiet", "--scenario", "two-link", "--method", "cic-active"])
    assert code == EXIT_OK
    out = capsys.readouterr().out
    assert out.startswith("# qpcom compare")
    assert "| two-link | cic-active |" in out


def test_exit_codes_are_distinct():
    assert (EXIT_OK, EXIT_CHECK_FAILED, EXIT_USAGE, EXIT_MISSING_SOLVER) == (0, 1, 2, 3)


def test_every_subcommand_is_registered():
    sub = next(a for a in cli.build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == {"compare", "figures", "interactive", "solve", "scenarios"}


def test_scenarios_and_solve(capsys):
    assert main(["scenarios"]) == EXIT_OK
    assert "arm20" in capsys.readouterr().out
    assert main(["solve", "--scenario", "arm3", "--json"]) == EXIT_OK
    doc = json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "arm3" and doc["status"] == "converged"


def test_figures_reports_a_missing_file(tmp_path, capsys):
    assert main(["figures", str(tmp_path / "nowhere")]) == EXIT_USAGE
    assert "compare.json" in capsys.readouterr().err


def test_python_m_qpcom_runs_the_cli():
    out = subprocess.run(
        [sys.executable, "-m", "qpcom", "scenarios"], capture_output=True, text=True, check=True
    )
    assert "arm20" in out.stdout


def test_nothing_in_the_package_imports_the_cli():
    root = pathlib.Path(cli.__file__).parent
    for path in root.rglob("*.py"):
        if path.name in ("cli.py", "__main__.py"):
            continue
        text = path.read_text(encoding="utf-8")
        assert "qpcom.cli" not in text.replace("``qpcom.cli``", ""), path
