"""tvtools: Unix-style tools for computational videography.

The packages: ``tvtools.frames`` (the common frame format: data model and
every reader and writer), ``tvtools.cli`` (what every command shares), and
one package per tool as they land. See ``docs/FORMAT.md`` for the formats.
"""

__version__ = "0.1.0"
