"""The hardware-driver library: one Camera interface over synthetic,
replayed, ffmpeg-device and GenICam cameras, and the exposure programs
they honour. Drivers are imported only when opened."""

from .base import DRIVERS, Camera, Settings, driver_class, list_drivers, open_camera
from .programs import PROGRAMS, Alternate, Box, Coded, Continuous, Exposure, Point, Program, parse_codes

__all__ = [
    "DRIVERS", "PROGRAMS", "Alternate", "Box", "Camera", "Coded", "Continuous", "Exposure", "Point", "Program",
    "Settings", "driver_class", "list_drivers", "open_camera", "parse_codes",
]
