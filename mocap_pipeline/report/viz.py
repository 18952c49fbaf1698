"""matplotlib for the report, imported on demand (the ``viz`` extra), and the shared
colours. Figures are plain ``matplotlib.figure.Figure`` objects: no pyplot, so no global
backend is changed and nothing stays open after a figure is saved."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from ..errors import PipelineError
from .summaries import frames_by

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

VIZ_INSTALL = "pip install 'mocap-pipeline[viz]'"

#: bone and joint colours: the subject's left side, right side, and the middle
LEFT, RIGHT, MIDDLE = "#1f5fd6", "#e8301c", "#3c3c3c"


class VizMissing(PipelineError, ImportError):
    """matplotlib is not installed; the message names the install command."""


def new_figure(what: str, **kwargs: Any) -> Figure:
    """A new matplotlib Figure (kwargs: Figure's, e.g. figsize in inches).

    what: the thing that needs it, for the error message ("the report page").
    Raises VizMissing when matplotlib cannot be imported."""
    try:
        from matplotlib.figure import Figure
    except ImportError:
        raise VizMissing(f"{what} needs matplotlib (the viz extra): {VIZ_INSTALL}") from None
    return Figure(**kwargs)


def side_colours(names: list[str]) -> list[str]:
    """(J,) colour of each joint by name: ``left_*`` LEFT, ``right_*`` RIGHT, else MIDDLE."""
    return [LEFT if n.startswith("left_") else RIGHT if n.startswith("right_") else MIDDLE
            for n in names]


def panel_splits(ax: Axes, d: Any) -> None:
    """Frames per split as bars with their counts, of a view or world sample `d` (its
    ``split`` and ``frames`` per clip)."""
    counts = frames_by(d.split, d.frames)
    bars = ax.bar(list(counts), list(counts.values()), color="#c44e52")
    ax.bar_label(bars, labels=[f"{v:,}" for v in counts.values()], padding=2)
    ax.set_ylim(0, max(counts.values()) * 1.15)
    ax.set(title="frames per split", xlabel="split", ylabel="frames")
