"""tv-capture: the command over the driver library (``tvtools.drivers``)."""
