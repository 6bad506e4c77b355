"""The file format and resolution of every figure the headless commands write (no matplotlib here:
the CLI reads the ranges for its --help without importing it)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from blindgrasp.control.errors import ConfigError

FIGURE_FORMATS = ("png", "pdf", "svg")
DPI_RANGE = (50, 600)  # dots per inch: below, the labels are unreadable; above, a PNG is tens of MB
DEFAULT_DPI = 110


@dataclass(frozen=True)
class FigureFormat:
    """How a figure is saved: `format` one of FIGURE_FORMATS, `dpi` in DPI_RANGE (a PDF or SVG is
    vector; its dpi only sets the size of the few raster parts)."""

    format: str = "png"
    dpi: float = DEFAULT_DPI

    def __post_init__(self) -> None:
        if self.format not in FIGURE_FORMATS:
            raise ConfigError(f"figure format {self.format!r}: expected one of {', '.join(FIGURE_FORMATS)}")
        if isinstance(self.dpi, bool) or not (
            isinstance(self.dpi, int | float) and math.isfinite(self.dpi) and DPI_RANGE[0] <= self.dpi <= DPI_RANGE[1]
        ):
            raise ConfigError(f"dpi {self.dpi!r}: expected a number in [{DPI_RANGE[0]}, {DPI_RANGE[1]}]")

    def name(self, stem: str) -> str:
        """The file name of a figure: stem and this format's suffix."""
        return f"{stem}.{self.format}"

    def save(self, fig, tmp) -> None:
        """Write the figure (a matplotlib.figure.Figure) to a path (atomic callers pass a temporary one)."""
        fig.savefig(tmp, dpi=self.dpi, format=self.format)
