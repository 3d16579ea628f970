"""Issue 12 item 6, the harness side: reference builds announced with an estimate before
they start, progress that is never silent (periodic lines off a terminal, a fixed total),
and independent builds in parallel processes giving the same regions."""

from __future__ import annotations

import io
import os
import re
import signal
import time

import numpy as np
import pytest
from tolerances import REFERENCE_TEST_OPTIONS, REFERENCE_TEST_RESOLUTION

import qpcom
from qpcom.harness import compare as cmpmod
from qpcom.harness import references as refs
from qpcom.region.raster import ReferenceRegion

ARRAYS = ("raster", "dist", "near", "boundary", "boundary_q", "cloud_x", "cloud_q")


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def _small(**kw):
    return {"resolution": REFERENCE_TEST_RESOLUTION, "options": REFERENCE_TEST_OPTIONS, **kw}


def test_estimate_scales_with_resolution_squared():
    sc = qpcom.scenario("arm20")
    assert refs.estimate_seconds(sc, None) == refs.BUILD_SECONDS["arm20"]
    assert refs.estimate_seconds(sc, 100) == pytest.approx(refs.BUILD_SECONDS["arm20"] / 4)
    chain = qpcom.scenario("chain16")  # not in the table: per joint
    assert refs.estimate_seconds(chain, 200) == pytest.approx(16 * refs.SECONDS_PER_JOINT)


def test_free_cores_is_the_affinity():
    assert refs.free_cores() == len(os.sched_getaffinity(0))


def test_build_is_announced_before_it_starts(tmp_path, monkeypatch):
    stream = io.StringIO()
    seen = []
    real = refs._build

    def spy(sc, kw):
        seen.append(stream.getvalue())
        return real(sc, kw)

    monkeypatch.setattr(refs, "_build", spy)
    out = refs.reference_regions(
        [qpcom.scenario("arm3")], cache_dir=tmp_path, stream=stream, jobs=1, **_small()
    )
    assert isinstance(out["arm3"], ReferenceRegion)
    assert len(seen) == 1
    first = seen[0].splitlines()
    assert len(first) == 1, seen[0]  # nothing but the announcement before the build
    assert re.search(r"building 1 reference region.*arm3 ~\d+ s.*estimated", first[0]), first
    assert "reference arm3 built in" in stream.getvalue()
    # cached now: loaded silently
    again = io.StringIO()
    refs.reference_regions([qpcom.scenario("arm3")], cache_dir=tmp_path, stream=again, **_small())
    assert again.getvalue() == ""


def test_periodic_lines_when_not_a_terminal(tmp_path, monkeypatch):
    monkeypatch.setattr(refs, "TICK_SECONDS", 0.05)
    real = refs._build

    def slow(sc, kw):
        time.sleep(0.6)
        return real(sc, kw)

    monkeypatch.setattr(refs, "_build", slow)
    stream = io.StringIO()
    refs.reference_regions(
        [qpcom.scenario("arm3")], cache_dir=tmp_path, stream=stream, jobs=1, **_small()
    )
    lines = stream.getvalue().splitlines()
    ticks = [s for s in lines if s.startswith("references: 0/1 built")]
    assert len(ticks) >= 3, lines
    assert all("elapsed" in s and ("left" in s or "longer than estimated" in s) for s in ticks)
    assert "\r" not in stream.getvalue()


def test_terminal_status_has_a_fixed_total_and_a_time_estimate(tmp_path, monkeypatch):
    monkeypatch.setattr(refs, "_TTY_TICK", 0.05)
    stream = _Tty()
    scs = [qpcom.scenario("arm3"), qpcom.scenario("arm20")]
    refs.reference_regions(scs, cache_dir=tmp_path, stream=stream, jobs=1, **_small())
    text = stream.getvalue()
    counters = re.findall(r"references: (\d+)/(\d+) built", text)
    assert counters and {total for _, total in counters} == {"2"}
    assert re.search(r"about \d+ s left|longer than estimated", text)
    assert "\r" in text and text.endswith("\n")


def test_parallel_builds_give_the_same_regions(tmp_path, monkeypatch):
    scs = [qpcom.scenario("arm3"), qpcom.scenario("arm20")]
    monkeypatch.setattr(refs, "free_cores", lambda: 2)
    par_stream = io.StringIO()
    par = refs.reference_regions(scs, cache_dir=tmp_path / "par", stream=par_stream, **_small())
    assert "2 processes in parallel" in par_stream.getvalue()
    ser = refs.reference_regions(scs, cache_dir=tmp_path / "ser", jobs=1, **_small())
    for sc in scs:
        a, b = par[sc.name], ser[sc.name]
        assert not isinstance(a, str) and not isinstance(b, str)
        for name in ARRAYS:
            # exact equality, NaN where NaN
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.pixel == b.pixel and np.array_equal(a.extent, b.extent)
    # the workers saved into the cache: a new call loads both
    assert all(p.suffix in (".npz", ".json") for p in (tmp_path / "par").iterdir())
    assert len(list((tmp_path / "par").glob("*.npz"))) == 2


def test_one_core_builds_one_at_a_time(tmp_path, monkeypatch):
    monkeypatch.setattr(refs, "free_cores", lambda: 1)
    stream = io.StringIO()
    scs = [qpcom.scenario("arm3"), qpcom.scenario("arm20")]
    refs.reference_regions(scs, cache_dir=tmp_path, stream=stream, **_small())
    assert "one at a time" in stream.getvalue().splitlines()[0]


def test_compare_announces_before_building_and_counts_to_a_fixed_total(tmp_path):
    stream = _Tty()
    cmpmod.compare(
        ["arm3"],
        methods=["naive"],
        finishes=["raw"],
        goals=3,
        cache_dir=tmp_path,
        resolution=REFERENCE_TEST_RESOLUTION,
        reference_options=REFERENCE_TEST_OPTIONS,
        progress=stream,
    )
    text = stream.getvalue()
    assert text.startswith("qpcom compare: building 1 reference region"), text[:200]
    assert "raster" not in text  # no build-stage counter whose total changes
    totals = {t for _, t in re.findall(r"\] (\d+)/(\d+) ", text)}
    assert totals == {"1"}


def test_a_ctrl_c_held_while_workers_start_goes_to_the_previous_handler():
    """``_sigint_held`` blocks SIGINT, records one that arrives and sends it again once the
    previous handler and mask are back; an ignored SIGINT stays ignored."""
    seen: list[int] = []

    def handler(signum, frame):
        seen.append(signum)

    before = signal.signal(signal.SIGINT, handler)
    try:
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, set())
        with refs._sigint_held():
            os.kill(os.getpid(), signal.SIGINT)
            assert seen == []  # held
        assert seen == [signal.SIGINT]
        assert signal.getsignal(signal.SIGINT) is handler
        assert signal.pthread_sigmask(signal.SIG_BLOCK, set()) == mask
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with refs._sigint_held():
            os.kill(os.getpid(), signal.SIGINT)
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN and seen == [signal.SIGINT]
    finally:
        signal.signal(signal.SIGINT, before)
