"""collision-sensing: find, isolate and localise collisions on robot arms from a base F/T sensor."""

__version__ = "0.1.0"
