"""Per-call time of the exported C functions: from C in a tight loop, and through Python.

    .venv/bin/python benchmarks/export_speed.py [ARTIFACT] [--calls 5000] [--batches 400]

Without ARTIFACT the robust default Talos problem is solved first (a few
seconds). The manifold is exported to a temporary folder; a small C harness
(written and compiled here, against the exported sources) calls q_of_s in a
tight loop with s varying, for several compiler settings, and reports the
minimum over ``--batches`` batches of ``--calls`` calls (the minimum filters
out preemption on a shared machine). The Python side times
``load_exported(DIR).q_of_s(s)`` (ctypes), ``casadi.external`` and, for
scale, ``Manifold.configuration(s)`` (numeric Pinocchio).

Target (issue 5): q_of_s <= 100 ns per call from C.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

import stsopt
from stsopt.export import export_manifold, find_compiler, load_exported

ROOT = Path(__file__).resolve().parent.parent

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "{base}.h"

int {raw}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
typedef int (*eval_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

static double now_ns(void) {{
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec * 1e9 + t.tv_nsec;
}}

/* minimum over batches of the mean time per call [ns]; s sweeps [0, 1] */
static double time_calls(eval_fn f, long calls, int batches, double* sink) {{
  casadi_real s, q[{macro}_NQ];
  const casadi_real* arg[{macro}_SZ_ARG];
  casadi_real* res[{macro}_SZ_RES];
  double best = 1e300;
  int b;
  long i;
  arg[0] = &s;
  res[0] = q;
  for (b = 0; b < batches; ++b) {{
    double t0 = now_ns(), t;
    for (i = 0; i < calls; ++i) {{
      s = (double) (i & 1023) * (1.0 / 1023.0);
      if (f(arg, res, 0, 0, 0)) return -1.0;
      *sink += q[3];
    }}
    t = (now_ns() - t0) / (double) calls;
    if (t < best) best = t;
  }}
  return best;
}}

int main(int argc, char** argv) {{
  long calls = argc > 1 ? atol(argv[1]) : 5000;
  int batches = argc > 2 ? atoi(argv[2]) : 400;
  double sink = 0.0;
  double checked = time_calls({name}, calls, batches, &sink);
  double unchecked = time_calls({raw}, calls, batches, &sink);
  printf("%.2f %.2f\n", checked, unchecked);
  fprintf(stderr, "checksum %g\n", sink);
  return 0;
}}
"""


def solve_default() -> stsopt.Manifold:
    problem = stsopt.load_problem(ROOT / "problems" / "talos_sts.toml").with_variant("robust")
    nlp, solution = stsopt.solve_problem(problem)
    return stsopt.Manifold.from_solution(nlp, solution)


def c_timings(folder: Path, meta: dict, cflag_sets: list[list[str]], calls: int, batches: int) -> list[tuple]:
    cc = find_compiler()
    base = meta["base"]
    spec = next(f for f in meta["functions"] if f["key"] == "q_of_s")
    (folder / "bench.c").write_text(HARNESS.format(base=base, macro=base.upper(), name=spec["c_name"],
                                                   raw=spec["raw_name"]))
    rows = []
    for flags in cflag_sets:
        exe = folder / "bench"
        # sources compiled into the harness (static); the shared library gives the same code
        subprocess.run([cc, *flags, "-I", str(folder), "-o", str(exe), str(folder / "bench.c"),
                        str(folder / f"{base}.c"), str(folder / f"{base}_casadi.c"), "-lm"],
                       check=True, capture_output=True, text=True)
        out = subprocess.run([str(exe), str(calls), str(batches)], check=True, capture_output=True, text=True)
        checked, unchecked = (float(v) for v in out.stdout.split())
        rows.append((" ".join(flags), checked, unchecked))
    # through the shared library, as a controller linking lib<base>.so calls it
    exe = folder / "bench_so"
    subprocess.run([cc, *meta["cflags"], "-I", str(folder), "-o", str(exe),
                    str(folder / "bench.c"), str(folder / f"{base}_casadi.c"), "-L", str(folder), f"-l{base}",
                    f"-Wl,-rpath,{folder}", "-lm"], check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe), str(calls), str(batches)], check=True, capture_output=True, text=True)
    checked, unchecked = (float(v) for v in out.stdout.split())
    rows.append((f"{' '.join(meta['cflags'])} via lib{base}.so", checked, unchecked))
    return rows


def python_timings(folder: Path, manifold: stsopt.Manifold, number: int) -> list[tuple[str, float]]:
    lib = load_exported(folder)
    ext = lib.casadi("q_of_s")
    q_of_s = lib.q_of_s
    rows = []
    for label, fn, n in [
        ("load_exported(DIR).q_of_s(s)  (ctypes)", lambda: q_of_s(0.37), number),
        ("load_exported(DIR).casadi('q_of_s')(s)  (casadi.external)", lambda: ext(0.37), number),
        ("Manifold.configuration(s)  (numeric Pinocchio, for scale)", lambda: manifold.configuration(0.37),
         max(number // 20, 100)),
    ]:
        best = min(timeit.repeat(fn, number=n, repeat=5)) / n
        rows.append((label, best * 1e9))
    batch = np.linspace(0.0, 1.0, 1000)
    best = min(timeit.repeat(lambda: q_of_s(batch), number=3, repeat=3)) / 3 / len(batch)
    rows.append(("load_exported(DIR).q_of_s(array of 1000 s), per value", best * 1e9))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("artifact", nargs="?", help="manifold artifact (default: solve the robust default problem)")
    parser.add_argument("--calls", type=int, default=5000, help="calls per batch (default 5000)")
    parser.add_argument("--batches", type=int, default=400, help="batches; the fastest counts (default 400)")
    parser.add_argument("--python-calls", type=int, default=20000, help="calls per Python timing (default 20000)")
    args = parser.parse_args()

    manifold = stsopt.load_manifold(args.artifact) if args.artifact else solve_default()
    with tempfile.TemporaryDirectory(prefix="stsopt-export-bench-") as tmp:
        folder = Path(tmp) / "c"
        result = export_manifold(manifold, folder, prefix="talos")
        meta = result.metadata
        print(f"stsopt export speed: {meta['robot']} {meta['variant']} manifold, basis "
              f"{meta['basis']['kind']} n = {meta['basis']['n']}, nq = {meta['nq']}")
        print(f"{platform.processor() or platform.machine()}, {meta['compiler_version']}, "
              f"Python {sys.version.split()[0]}; the library "
              f"compiled in {result.compile_time:.2f} s")
        print(f"\nq_of_s from C, tight loop, min over {args.batches} batches of {args.calls} calls [ns per call]")
        print(f"{'compiler flags':<36} {'checked':>9} {'unchecked':>10}  (target <= 100 ns)")
        for flags, checked, unchecked in c_timings(folder, meta, [["-O2"], ["-O3"], ["-O3", "-march=native"]],
                                                   args.calls, args.batches):
            mark = "ok" if checked <= 100 else "over"
            print(f"{flags:<36} {checked:9.1f} {unchecked:10.1f}  {mark}")
        print("\n'checked' is the exported talos_q_of_s (NaN/inf input and output checks, scratch copy);"
              "\n'unchecked' is CasADi's generated talos_q_of_s_unchecked it wraps (not exported by the library).")
        print(f"\nthrough Python [ns per call], best of 5 x {args.python_calls}")
        for label, ns in python_timings(folder, manifold, args.python_calls):
            print(f"{label:<62} {ns:10.0f}")


if __name__ == "__main__":
    main()
