"""Live operations: the dashboard, the industrial sources of ``watch``, a plant server.

- :mod:`faultwatch.live.server`  the ``faultwatch serve`` web application
  (Starlette + uvicorn): page, JSON API, server-sent events, acknowledgements,
  acceptances of new operating states;
- :mod:`faultwatch.live.store`   read access to the SQLite file that ``watch``
  writes (events, samples, checkpoint) and the ``acknowledgements`` and
  ``state_acceptances`` tables;
- :mod:`faultwatch.live.sources` OPC UA (asyncua) and MQTT (paho-mqtt) record
  sources that :class:`faultwatch.watch.Watcher` reads like a growing file;
- :mod:`faultwatch.live.plant`   a simulated plant (:mod:`faultwatch.plants`)
  served as an OPC UA server in real time or faster;
- ``static/``                    the page's HTML, CSS and JavaScript, with uPlot
  (MIT, shipped: no CDN; see ``docs/live.md``).

The third-party packages (starlette, uvicorn, asyncua, paho-mqtt, PyYAML) are
imported by the submodules only, so ``import faultwatch.live`` stays cheap.

May import: the standard library and :mod:`faultwatch.exceptions`; the submodules
import the rest. Never :mod:`faultwatch.cli` or :mod:`faultwatch.studies`.
"""

from __future__ import annotations

import importlib.util

from ..exceptions import DataError

__all__ = ["require"]


def require(*modules: str) -> None:
    """Check that the ``live`` extra's packages are installed.

    Parameters
    ----------
    *modules : str
        Top-level module names (``"starlette"``, ``"asyncua"``, ...).

    Raises
    ------
    DataError
        Naming the missing packages and the remedy, ``pip install
        'faultwatch[live]'``.
    """
    missing = [name for name in modules if importlib.util.find_spec(name) is None]
    if missing:
        raise DataError(
            f"live operations need {', '.join(missing)}; install them with "
            "pip install 'faultwatch[live]'."
        )
