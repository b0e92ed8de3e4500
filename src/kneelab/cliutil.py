"""Argument types shared by the command line's modules (kneelab.cli and kneelab.tuning.cli), so that
neither imports the other."""

from __future__ import annotations

import argparse


def number_flag(flag: str, kind=float):
    """An argparse ``type=`` for a number flag (``kind`` int or float) whose error names the flag."""
    what = "a whole number" if kind is int else "a number"

    def conv(text):
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag} {text[:80]!r} is not {what}") from None

    return conv
