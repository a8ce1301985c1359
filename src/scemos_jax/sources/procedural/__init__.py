"""The procedural world: rooms with furniture (room.py) for the synthetic dataset (`scemos synth`)."""

from .room import Box, FreeSpaceGrid, Room, make_room

__all__ = ["Box", "FreeSpaceGrid", "Room", "make_room"]
