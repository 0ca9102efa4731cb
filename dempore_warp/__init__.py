"""dempore_warp: coupled DEM / pore-network two-phase flow in concrete, on NVIDIA Warp.

The public API (docs/api.md)::

    import dempore_warp as dw
    cfg = dw.load_config("configs/permeability_p05.yaml", set={"network.ch": [1, 20]})
    res = dw.run(cfg)            # a Result: .summary, .arrays, .plot_*(), .save(dir)
    spec = dw.specimen(cfg); net = dw.network(cfg, spec)
    res = dw.load("runs/permeability_p05")
"""

__version__ = "0.1.0"

import types as _types  # noqa: E402

from . import network as _network_module  # noqa: E402
from . import specimen as _specimen_module  # noqa: E402
from .api import (  # noqa: E402
    ConfigError,
    Result,
    describe_config,
    export_network,
    load,
    load_config,
    run,
    run_calibration,
    run_suite,
    run_sweep,
    save_image,
    specimen_image,
)
from .api import network as _network_fn  # noqa: E402
from .api import specimen as _specimen_fn  # noqa: E402


class _CallableModule(_types.ModuleType):
    """A submodule that is also the API function of its name: ``dw.specimen`` is the module
    ``dempore_warp.specimen`` (its classes and functions stay reachable) and
    ``dw.specimen(cfg)`` calls :func:`dempore_warp.api.specimen`."""

    def __call__(self, *args, **kwargs):
        return self.__dict__["_api_function"](*args, **kwargs)


for _module, _fn in ((_network_module, _network_fn), (_specimen_module, _specimen_fn)):
    _module._api_function = _fn
    _module.__class__ = _CallableModule
del _module, _fn

__all__ = [
    "__version__",
    "load_config",
    "run",
    "run_suite",
    "run_sweep",
    "run_calibration",
    "specimen",
    "network",
    "load",
    "describe_config",
    "export_network",
    "specimen_image",
    "save_image",
    "Result",
    "ConfigError",
]
