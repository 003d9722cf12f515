"""tv-smear: image-based motion blur for stop-motion footage (paper 003, Brostow and Essa).

Track how each moving pixel travels between frames (background plate,
blobs, rotated-template NCC matching, rigid motion, TV-L1 flow correction),
then smear its colour along its locus for a virtual shutter (Eq. 5). The
Python API is :func:`smear` (whole arrays) and :class:`Smearer` (a stream,
frame by frame); ``tv-smear`` is the command.
"""

from .api import Smearer, SmearParams, smear

__all__ = ["Smearer", "SmearParams", "smear"]
