"""Build the reference regions shipped with qpcom (``qpcom/region/data/``).

Each scenario of :data:`qpcom.region.reference.SHIPPED` is built by
:func:`qpcom.region.reference.reference_region` with the settings ``qpcom compare`` uses
(its defaults plus :data:`qpcom.cli.REFERENCE_OPTIONS`) and written by
:func:`qpcom.region.cache.save` to :func:`qpcom.region.cache.shipped_path` (a ``.npz``
and a ``.json`` recording the key, the reference version and the content hash).

    python comparisons/build_references.py            # build all (minutes each)
    python comparisons/build_references.py arm3       # build some
    python comparisons/build_references.py --check    # which shipped files are current
    python comparisons/build_references.py --jobs 2   # in parallel processes

Rebuild after any change of REFERENCE_VERSION, of the builder's settings or of a
shipped scenario: ``tests/test_shipped_references.py`` fails until then.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

from qpcom.cli import REFERENCE_OPTIONS
from qpcom.region.cache import save, shipped_path
from qpcom.region.reference import SHIPPED, load_cached, reference_region, stderr_progress
from qpcom.scenarios import scenario


def build(name: str, quiet: bool) -> str:
    """Build the region of ``name`` and write it to its shipped path; return a summary."""
    sc = scenario(name)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        region = reference_region(
            sc,
            cache_dir=tmp,
            refresh=True,
            progress=None if quiet else stderr_progress,
            **REFERENCE_OPTIONS,
        )
    path = shipped_path(name)
    if not save(region, path):
        raise SystemExit(f"build_references: could not write {path}")
    size = path.stat().st_size + path.with_suffix(".json").stat().st_size
    return (
        f"{name}: key {region.key}, {time.perf_counter() - t0:.0f} s, "
        f"{size / 1024:.0f} KiB -> {path}"
    )


def check(names: list[str]) -> int:
    """Print whether each shipped region loads for the harness's settings; 1 if one does not."""
    bad = 0
    for name in names:
        with tempfile.TemporaryDirectory() as empty:  # no user cache: only the shipped file
            region = load_cached(scenario(name), cache_dir=empty, **REFERENCE_OPTIONS)
        ok = region is not None
        bad += not ok
        print(f"{name}: {'current' if ok else 'MISSING OR STALE'} ({shipped_path(name)})")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"scenarios (default all of {', '.join(SHIPPED)})")
    ap.add_argument("--check", action="store_true", help="only report which files are current")
    ap.add_argument("--jobs", type=int, default=1, help="parallel build processes (default 1)")
    args = ap.parse_args(argv)
    names = args.names or list(SHIPPED)
    unknown = [n for n in names if n not in SHIPPED]
    if unknown:
        ap.error(f"not a shipped scenario: {', '.join(unknown)} (shipped: {', '.join(SHIPPED)})")
    if args.check:
        return check(names)
    if args.jobs > 1:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for line in pool.map(build, names, [True] * len(names)):
                print(line, flush=True)
    else:
        for name in names:
            print(build(name, quiet=not sys.stderr.isatty()), flush=True)
    return check(names)


if __name__ == "__main__":
    raise SystemExit(main())
