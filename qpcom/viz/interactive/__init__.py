"""Interactive identification of the reachable border (the paper's dragging)."""

from qpcom.viz.interactive.session import InteractiveSession, launch_interactive, make_figure

__all__ = ["InteractiveSession", "launch_interactive", "make_figure"]
