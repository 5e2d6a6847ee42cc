"""The seam through which a result draws itself, without the core importing plotting.

:meth:`SimulationResult.plot <lumptrack.sim.simulate.SimulationResult.plot>` calls the
function registered here. The core (``sim`` and below) never imports :mod:`lumptrack.plot`
or matplotlib, not even inside a function: the package's ``__init__``, which sits above
every layer, registers a function that imports :mod:`lumptrack.plot` on its first call.
``import lumptrack`` therefore stays free of matplotlib, and ``result.plot()`` works in
any program, since importing any part of lumptrack runs the package's ``__init__`` first.
"""

from __future__ import annotations

from collections.abc import Callable

from lumptrack.errors import MissingDependencyError

__all__ = ["register_result_plotter", "result_plotter"]

_PLOTTER: list[Callable] = []


def register_result_plotter(plotter: Callable) -> None:
    """Set the function ``plotter(result, kind, *, ax, **options)`` that draws a result.

    Args:
        plotter: Called by ``SimulationResult.plot``; replaces any registered before.
    """
    if not callable(plotter):
        raise TypeError(f"a result plotter must be callable, got {plotter!r}")
    _PLOTTER[:] = [plotter]


def result_plotter() -> Callable:
    """The registered result plotter.

    Raises:
        MissingDependencyError: None is registered (lumptrack's ``__init__`` did not run
            to its end); ``import lumptrack`` registers it.
    """
    if not _PLOTTER:
        raise MissingDependencyError(
            "no plotter is registered for results: import lumptrack (its __init__ "
            "registers lumptrack.plot.plot), or call lumptrack.plot.plot(result, kind)"
        )
    return _PLOTTER[0]
