"""``robocosim study`` (under construction: replaced by the study engine)."""

from __future__ import annotations

import argparse


def add_study_parser(sub) -> None:
    p = sub.add_parser("study", help="step-size sensitivity study (under construction)")
    p.set_defaults(func=run_study)


def run_study(args: argparse.Namespace) -> int:
    from ..cli import UsageError

    raise UsageError("robocosim study is not available yet")
