"""Interactive identification of the reachable border (the paper's dragging).

Modules: :mod:`~qpcom.viz.interactive.session` (the interaction logic, driven by
matplotlib events), :mod:`~qpcom.viz.interactive.view` (the figure and its artists),
:mod:`~qpcom.viz.interactive.webagg` (the browser adapter) and
:mod:`~qpcom.viz.interactive.window` (:func:`launch_interactive`: Tk or WebAgg).
"""

from qpcom.viz.interactive.session import InteractiveSession
from qpcom.viz.interactive.view import make_figure
from qpcom.viz.interactive.window import launch_interactive

__all__ = ["InteractiveSession", "launch_interactive", "make_figure"]
