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


FIGURE_FORMATS = ("png", "pdf", "svg")  #: the figure formats of ``--format`` (kneelab.report.figures.save writes them)


def figure_format_error(fmt) -> str | None:
    """None if ``fmt`` is one of :data:`FIGURE_FORMATS`, else the one-sentence error that names it
    (the caller raises it as a ConfigError: this module imports nothing of kneelab)."""
    if fmt in FIGURE_FORMATS:
        return None
    return f"figure format {str(fmt)[:40]!r} is not one of {', '.join(FIGURE_FORMATS)}; give --format png, pdf or svg"


def add_figure_format(parser) -> None:
    """``--format png|pdf|svg`` on a figure-writing command's parser (reproduce, compare, tune,
    stability-map): the file names keep their stem, the extension changes, report.md links follow.
    Here, not beside the figures, so that building the parser does not import matplotlib."""
    parser.add_argument("--format", default="png", choices=list(FIGURE_FORMATS),
                        help="the figures' file format (default png); the names keep their stem, report.md links follow")
