"""The terrain kinds every tool names (SPEC 6): the simulator builds them, the firmware's
software-in-the-loop plant and the digital twin simulate on them, tracked runs are filed under
them. One definition, standard library only, so the Pi and the tracker can name them too."""

from __future__ import annotations

__all__ = ["TERRAIN_KINDS"]

TERRAIN_KINDS = ("flat", "rugged")
