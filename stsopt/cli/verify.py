"""`stsopt verify`: check a manifold artifact densely in s with numeric Pinocchio."""

from __future__ import annotations

import argparse

from stsopt.checks import expect_finite_number
from stsopt.cli.common import EXIT_VERIFY_FAILED, check_samples


def add_verify_parser(subparsers) -> argparse.ArgumentParser:
    """Add the `verify` command to the `stsopt` sub-commands."""
    p = subparsers.add_parser("verify", help="check a manifold densely in s",
                              description="Evaluate a manifold at many values of s with numeric Pinocchio "
                                          "and report the worst constraint violations.")
    p.add_argument("artifact", metavar="ARTIFACT", help="manifold artifact (JSON)")
    p.add_argument("--samples", type=int, default=None,
                   help="number of s values (of s_h for a 2-D manifold; default 2001, 2-D: 201)")
    p.add_argument("--vertical-samples", type=int, default=41,
                   help="number of s_v values of a 2-D manifold (default 41)")
    p.add_argument("--zmp-tol", type=float, default=1.0,
                   help="ZMP band excess tolerance [mm], finite and >= 0 (default 1)")
    p.add_argument("--hand-tol", type=float, default=1.0,
                   help="hand excess tolerance [mm], finite and >= 0 (default 1)")
    p.add_argument("--limit-tol", type=float, default=1e-12,
                   help="joint-limit violation tolerance [rad], finite and >= 0 (default 1e-12)")
    p.set_defaults(func=cmd_verify)
    return p


def cmd_verify(args) -> int:
    """Run `stsopt verify`: 0 verified, 1 a constraint is violated beyond its tolerance."""
    from stsopt.analysis.verify import verify
    from stsopt.manifold.manifold import load_manifold

    if args.samples is not None:
        check_samples(args.samples)
    check_samples(args.vertical_samples, "--vertical-samples", 41)
    tolerances = {"zmp": expect_finite_number(args.zmp_tol, "--zmp-tol", lower=0.0, unit="mm") * 1e-3,
                  "hand": expect_finite_number(args.hand_tol, "--hand-tol", lower=0.0, unit="mm") * 1e-3,
                  "limits": expect_finite_number(args.limit_tol, "--limit-tol", lower=0.0, unit="rad")}
    manifold = load_manifold(args.artifact)
    report = verify(manifold, samples=args.samples, tolerances=tolerances, vertical_samples=args.vertical_samples)
    where = "samples of s" if manifold.dims == 1 else \
        f"points (s_h, s_v), f_v in [{manifold.vertical_range[0]:+g}, {manifold.vertical_range[1]:+g}] N"
    print(f"{args.artifact}: {manifold.robot} {manifold.variant} manifold, "
          f"f_max {manifold.f_max:g} N, band [{manifold.band[0]:+g}, {manifold.band[1]:+g}] m, "
          f"{report.samples} {where}")
    print("\n".join(report.lines()))
    print("verified" if report.passed else "NOT verified: a constraint is violated beyond its tolerance")
    return 0 if report.passed else EXIT_VERIFY_FAILED
