"""costmap-data: raw driving logs + a surveyed track -> CNN cost-map training sets, networks and MPPI driving.

Reproduces and extends Drews et al., "Aggressive Deep Driving: Model Predictive Control with a CNN Cost Model"
(CoRL 2017). Stages live in subpackages (``bags``, ``sync``, ``label``, ``train``, ``evaluate``, ``control``,
``sim``); ``cli`` only parses arguments and maps errors to exit codes.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("costmap-data")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
