"""etasmc_sitl: event-triggered adaptive sliding-mode consensus of quadrotors, numerically and in SITL."""

__version__ = "0.1.0"
